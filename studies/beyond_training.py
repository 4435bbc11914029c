"""Study ``beyond_training``: the joint estimate's observed / predicted error beyond the trained range.

Run from the repository root (a few minutes on one core)::

    python -m studies.beyond_training [--runs 24] [--deviation 3] [--step 0.5] [--seed 1]

The default cell with its production deviations times ``--deviation`` and its elemental
steps times ``--step`` (3 and 0.5: corrections up to ~3x the step), trained once, then
``--runs`` measurement runs of new work objects. Per feature kind it prints the joint
estimate's RMS translation error (trained DOFs, against the simulator's truth) over its
predicted RMS: over all points, over those inside their trained range and over those
flagged ``beyond-training`` (docs/estimation.md, "Beyond the trained range"), and the share
of points flagged.
"""

from __future__ import annotations

import argparse
import re

import numpy as np

from pathcorr.cell.loader import default_cell_path, parse_cell
from pathcorr.simulation.controller import measure, train_station
from pathcorr.simulation.montecarlo import to_training, trained_variance
from pathcorr.simulation.runs import run_truth
from pathcorr.simulation.sensor_source import SimulatedSensor
from pathcorr.simulation.truth import draw_truth


def scaled_cell(deviation: float, step: float):
    """The default cell with production deviations x ``deviation`` and elemental steps x ``step``."""
    import tomllib

    text = default_cell_path().read_text()

    def times(m: re.Match, k: float) -> str:
        values = ", ".join(f"{float(v) * k:g}" for v in m.group(2).split(","))
        return f"{m.group(1)}[{values}]"

    text = re.sub(r"(production_sigma_(?:mm|deg) = )\[([^\]]*)\]", lambda m: times(m, deviation), text)
    text = re.sub(r"(step_(?:mm|deg) = )([0-9.]+)",
                  lambda m: f"{m.group(1)}{float(m.group(2)) * step:g}", text)
    return parse_cell(tomllib.loads(text), f"default x{deviation:g} deviations, x{step:g} steps")


def run(cell, runs: int, seed: int) -> dict[str, np.ndarray]:
    """Per run and point (runs, N): squared joint errors, predicted variances, the flag."""
    sensor = SimulatedSensor(cell, seed)
    station = train_station(cell, sensor)
    err2, var, flagged = [], [], []
    for r in range(runs):
        if r:
            sensor.truth = draw_truth(cell, sensor.rng, robots=sensor.truth.robots)
        result = measure(station, sensor, f"wo-{r}")
        e = to_training(cell, result.estimate.corrections) - run_truth(cell, sensor.truth).trained
        err2.append(np.sum(e[:, :3] ** 2, axis=1))
        var.append(trained_variance(cell, result.estimate.cov))
        flagged.append(result.corrections.beyond_training)
    return {"err2": np.array(err2), "var": np.array(var), "flagged": np.array(flagged)}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=24)
    parser.add_argument("--deviation", type=float, default=3.0)
    parser.add_argument("--step", type=float, default=0.5)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    cell = scaled_cell(args.deviation, args.step)
    r = run(cell, args.runs, args.seed)
    kinds = np.array([cell.workobject.feature(p.feature).section.kind for p in cell.measurement.points])
    print(f"{cell.source}: {args.runs} runs, seed {args.seed}; observed / predicted RMS of the joint "
          f"estimate (trained translations)")
    print(f"{'kind':8s} {'all':>6s} {'unflagged':>10s} {'flagged':>8s} {'flagged beyond-training':>24s}")
    for kind in dict.fromkeys(kinds):
        w = np.broadcast_to(kinds == kind, r["err2"].shape)
        f = r["flagged"]
        cols = [np.sqrt(np.mean(r["err2"][m]) / np.mean(r["var"][m])) if m.any() else np.nan
                for m in (w, w & ~f, w & f)]
        print(f"{kind:8s} {cols[0]:6.2f} {cols[1]:10.2f} {cols[2]:8.2f} {100 * f[w].mean():23.1f}%")


if __name__ == "__main__":
    main()
