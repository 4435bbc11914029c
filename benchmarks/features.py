"""Feature-extraction throughput and accuracy on 2048-point step profiles.

Run: ``.venv/bin/python benchmarks/features.py [--profiles N] [--seed S]``

Simulates N step profiles (0.02 mm range noise, 2 % outliers, 5 % dropouts, random poses:
offsets up to 3 mm, tilts up to 3 deg), then times on one core, best of ``--repeats`` runs
(wall clock; and the batch kernel's rate per CPU second of this process, best / median /
worst, which a loaded machine disturbs less):
the compiled batch kernel, the single-profile API in a Python loop, and a baseline
measured in the same run: a plain ``numpy.polyfit`` of one line per profile. Pivot errors
are against the simulator's ground truth; "silent" counts the profiles reported ok with the
pivot more than 0.1 mm wrong. The compiled kernel's first call (compile or
cache load) is timed separately.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from pathcorr.features import extract, extract_batch
from pathcorr.sensor import (
    SensorSpec,
    build_section,
    nominal_pose,
    perturbed_poses,
    simulate_profiles,
    true_features,
)


def _best_time(fn, repeats: int) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _cpu_times(fn, repeats: int) -> list[float]:
    """CPU seconds of this process per call (the kernel is single-threaded: CPU time is what
    one core spends on it, whatever else shares the machine)."""
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return times


def _polyfit_all(profiles: np.ndarray) -> None:
    for p in profiles:
        ok = ~np.isnan(p[:, 0])
        np.polyfit(p[ok, 0], p[ok, 1], 1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profiles", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    spec = SensorSpec(fov_width=0.04, n_points=2048, noise_sigma=2e-5, outlier_fraction=0.02,
                      dropout_fraction=0.05)
    section = build_section("step", {})
    T = perturbed_poses(nominal_pose(spec.standoff_mid), rng, args.profiles, 0.003,
                        math.radians(3.0))
    profiles = simulate_profiles(T, section, spec, rng)
    truth = np.array([true_features(t, section) for t in T])

    t0 = time.perf_counter()
    extract(profiles[0], "step")
    first_call = time.perf_counter() - t0

    n = len(profiles)
    rows = []
    batch = extract_batch(profiles, "step")
    t_batch = _best_time(lambda: extract_batch(profiles, "step"), args.repeats)
    cpu_batch = _cpu_times(lambda: extract_batch(profiles, "step"), args.repeats)
    cpu_poly = _cpu_times(lambda: _polyfit_all(profiles), max(2, args.repeats // 2))
    loop_n = min(n, 500)
    t_loop = _best_time(lambda: [extract(p, "step") for p in profiles[:loop_n]], 3) * n / loop_n
    t_poly = _best_time(lambda: _polyfit_all(profiles), 3)
    err = np.linalg.norm(batch.values[:, :2] - truth[:, :2], axis=1)
    ok = batch.ok
    silent = int(np.sum(ok & (err > 1e-4)))
    err_text = (f"rms {math.sqrt(np.mean(err[ok] ** 2)) * 1e3:.4f} mm, "
                f"p99 {np.percentile(err[ok], 99) * 1e3:.4f} mm, ok {ok.mean():.1%}, "
                f"silent (ok, > 0.1 mm) {silent / n:.2%}")
    rows.append(("extract_batch (numba kernel)", t_batch, err_text))
    rows.append(("extract per profile (Python loop)", t_loop, err_text))
    rows.append(("numpy.polyfit, 1 line (baseline)", t_poly, "- (no pivot)"))

    print(f"{n} step profiles x {spec.n_points} points, noise 0.02 mm, 2 % outliers, "
          "5 % dropouts; one core")
    print(f"first call (compile or cache load): {first_call:.2f} s")
    print(f"{'method':36s} {'profiles/s':>11s} {'ms/profile':>11s} {'x baseline':>11s}  "
          "pivot error")
    for name, t, text in rows:
        print(f"{name:36s} {n / t:11.0f} {t / n * 1e3:11.4f} {t_poly / t:11.2f}  {text}")
    rates = sorted(n / t for t in cpu_batch)
    print(f"extract_batch per CPU second (one core): best {rates[-1]:.0f}, median "
          f"{rates[len(rates) // 2]:.0f}, worst {rates[0]:.0f} profiles/s over {len(rates)} runs; "
          f"{min(cpu_poly) / min(cpu_batch):.2f}x the baseline's CPU time; silent {silent / n:.2%}")


if __name__ == "__main__":
    main()
