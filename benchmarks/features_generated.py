"""Silent errors, availability and accuracy of every feature kind on generated profiles.

Run: ``PYTHONPATH=. python -m benchmarks.features_generated [--count N] [--seed S]``

Profiles from ``tests/feature_profiles.py`` (independent of the simulator: tilted surfaces,
hidden flanks, occlusion, outliers and lost rays near the feature point) on the 2048-point /
40 mm and 640-point / 25 mm sensors; fillets get the base side the cell would give. A silent
error is an ``ok`` profile with the feature point more than 0.1 mm, or the angle more than
0.25 deg and 5 of its reported ``angle_sigma``, wrong.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from feature_profiles import KINDS, SENSORS, profiles  # noqa: E402

from pathcorr.features import extract_batch  # noqa: E402


def _extract(kind, prof, sides):
    if kind != "fillet":
        return extract_batch(prof, kind)
    rows = {}
    for side in (-1.0, 1.0):
        idx = np.flatnonzero(sides == side)
        rows[side] = (idx, extract_batch(prof[idx], kind, base_side=side))
    n = len(prof)
    values, ok, sigma = np.full((n, 3), np.nan), np.zeros(n, bool), np.full(n, np.nan)
    for idx, b in rows.values():
        values[idx], ok[idx], sigma[idx] = b.values, b.ok, b.angle_sigma
    return type("Rows", (), {"values": values, "ok": ok, "angle_sigma": sigma})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    print(f"{args.count} generated profiles per kind and sensor, seed {args.seed}")
    print(f"{'kind':8s} {'points':>6s} {'ok':>7s} {'silent':>7s} {'pivot rms mm':>13s} "
          f"{'angle rms deg':>14s}  worst silent errors mm")
    for kind in KINDS:
        for n_points in (2048, 640):
            prof, truth, sides = profiles(kind, args.count, SENSORS[n_points],
                                          np.random.default_rng(args.seed))
            b = _extract(kind, prof, sides)
            ok = b.ok
            pivot = np.linalg.norm(b.values[:, :2] - truth[:, :2], axis=1)
            angle = np.abs(b.values[:, 2] - truth[:, 2])
            bad_angle = (angle > math.radians(0.25)) & (angle > 5 * b.angle_sigma)
            silent = ok & ((pivot > 1e-4) | bad_angle)
            worst = np.sort(pivot[silent])[-3:] * 1e3
            print(f"{kind:8s} {n_points:6d} {ok.mean():7.1%} {int(silent.sum()):7d} "
                  f"{math.sqrt(np.mean(pivot[ok] ** 2)) * 1e3:13.4f} "
                  f"{math.degrees(math.sqrt(np.mean(angle[ok] ** 2))):14.4f}  {np.round(worst, 3)}")


if __name__ == "__main__":
    main()
