"""The run-level consistency check on the simulator: flag rate and residual scale per case.

    PYTHONPATH=. python -m benchmarks.consistency [--runs 200] [--seed 0] [--cell PATH]

Cases (one training each, then ``--runs`` work objects; the station always models the
nominal cell):

* ``nominal``: the world is the modelled one (flags are false alarms);
* ``feature noise 5x``: the simulated sensor's features carry 5x the feature noise the
  station characterises, in training and runs (:class:`pathcorr.simulation.mismatch.NoisierFeatures`);
* ``TCP offset 0.3 mm``: after training, the measurement robot's TCP moves 0.3 mm (along
  the TCP's y axis, across the seam; ``--axis`` to choose) in the world, not in the model.

Prints per case the flag rate, the mean residual scale and the mean scale per feature
kind, and the ratio of each case's mean scale to the nominal one (the baseline).
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from pathcorr.cell.loader import load_cell
from pathcorr.cell.model import Cell
from pathcorr.simulation.mismatch import NoisierFeatures, tcp_moved
from pathcorr.simulation.montecarlo import monte_carlo


def run_case(cell: Cell, runs: int, seed: int, **world: object) -> list:
    """The :class:`estimation.consistency.Consistency` of every run of one case."""
    mc = monte_carlo(cell, runs, seed=seed, with_bound=False, keep=lambda r, t: r.consistency, **world)
    return mc.results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cell", default=None)
    parser.add_argument("--axis", type=int, default=1, help="TCP axis of the offset (0, 1, 2)")
    parser.add_argument("--p", type=float, default=None, help="consistency_p instead of the cell's")
    args = parser.parse_args(argv)
    cell = load_cell(args.cell)
    if args.p is not None:
        cell = replace(cell, estimation=replace(cell.estimation, consistency_p=args.p))
    offset = np.zeros(3)
    offset[args.axis] = 3e-4
    cases = {
        "nominal": {},
        "feature noise 5x": {"wrap": lambda sensor: NoisierFeatures(
            sensor, cell, 5.0, np.random.default_rng([args.seed, 5]))},
        f"TCP offset 0.3 mm (axis {args.axis})": {"run_world": tcp_moved(cell, offset)},
    }
    print(f"cell {cell.name}, {args.runs} runs per case, seed {args.seed}, "
          f"consistency_p {cell.estimation.consistency_p}")
    header = (f"{'case':<28} {'flagged':>8} {'mean scale':>10} {'vs nominal':>10}  "
              "per kind (mean scale, flagged)")
    print(header)
    print("-" * len(header))
    base = None
    for name, world in cases.items():
        results = run_case(cell, args.runs, args.seed, **world)
        scale = float(np.mean([c.scale for c in results]))
        base = scale if base is None else base
        kinds = sorted({k.kind for c in results for k in c.per_kind})
        per_kind = ", ".join(
            f"{kind} {np.mean([k.scale for c in results for k in c.per_kind if k.kind == kind]):.2f} "
            f"{np.mean([k.flagged for c in results for k in c.per_kind if k.kind == kind]):.0%}"
            for kind in kinds)
        flagged = float(np.mean([c.flagged for c in results]))
        print(f"{name:<28} {flagged:>8.1%} {scale:>10.3f} {scale / base:>10.2f}  {per_kind}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
