"""Benchmark: what keeping one robot configuration buys on a flip-prone cell (issue 15).

Trains the cell's measurement program and measures new work objects three ways, the same
world (seeded) each time:

* ``per point from home`` (the baseline, the behaviour before configurations): every point
  trained in the branch its IK from home reaches, the run walking the path; no
  configuration reported, nothing flagged;
* ``flagged``: the same training, the configurations reported: points trained in another
  configuration than the run used are flagged ``config-changed`` and filled from their
  neighbours;
* ``same configuration``: training in the run's configuration at every point.

Prints the points trained in another branch, the flagged points per run, the RMS errors of
eq. 8 (points with a feature) and the joint estimate against the simulator's truth, the
joint estimate's predicted RMS and observed / predicted, the ratios to the baseline, and how
often the run-level consistency check flags a model mismatch (with its mean residual scale):
in the baseline that is the check's detection rate of a flip nobody flagged.
Run: ``python -m benchmarks.config_flips [--runs N] [--cell FILE]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pathcorr.cell.loader import load_cell
from pathcorr.cell.model import Cell
from pathcorr.correction.configuration_check import CONFIG_CHANGED
from pathcorr.correction.station import Station
from pathcorr.correction.training import training_offsets
from pathcorr.simulation.montecarlo import to_training, trained_variance
from pathcorr.simulation.runs import home_configurations, run_truth, training_measure
from pathcorr.simulation.sensor_source import SimulatedSensor
from pathcorr.simulation.truth import draw_truth
from pathcorr.stats import rms
from pathcorr.texttables import table

UPRIGHT = Path(__file__).resolve().parent.parent / "tests" / "data" / "upright-irb2400.toml"


class HomeTrainedSensor(SimulatedSensor):
    """The simulator, with every point trained in the configuration its IK from home reaches."""

    def __init__(self, cell: Cell, seed: int) -> None:
        super().__init__(cell, seed)
        self.home = home_configurations(cell)

    def training_profile(self, point: int, offset: np.ndarray) -> np.ndarray:
        if point not in self._measure:
            c, q = self.home[point]
            self._measure[point] = training_measure(self.cell, self.truth, point, self.rng, c, q)
        return self._measure[point](offset)


def run_mode(cell: Cell, mode: str, runs: int, seed: int) -> dict[str, float]:
    """Errors of one way of training over ``runs`` work objects (see the module docstring)."""
    sensor = SimulatedSensor(cell, seed) if mode == "same" else HomeTrainedSensor(cell, seed)
    report = mode != "baseline"
    station = Station(cell, sensor)
    trained = sensor.plan.configurations if mode == "same" else [c for c, _ in sensor.home]
    for i, p in enumerate(cell.measurement.points):
        station.train_begin(i, trained[i] if report else None)
        for offset in training_offsets(p.dofs, dict(zip(p.dofs, p.steps, strict=True))):
            station.measure_at(offset)
        station.train_end()
    other = sum(t.flags != c.flags for t, c in zip(trained, sensor.plan.configurations, strict=True))
    e8, joint, pred, flagged, mismatch, scale = [], [], [], [], [], []
    for r in range(runs):
        if r:
            sensor.truth = draw_truth(cell, sensor.rng, robots=sensor.truth.robots)
        station.run_begin(f"wo-{r}")
        for i, T in enumerate(sensor.plan.reported):
            station.measure_point(i, T, i + 1, sensor.plan.configurations[i] if report else None)
        result = station.run_end()
        truth = run_truth(cell, sensor.truth)
        c = result.corrections
        ok = c.features.ok
        e8.append(np.linalg.norm((c.eq8 - truth.trained)[ok, :3], axis=1))
        joint.append(np.linalg.norm((to_training(cell, result.estimate.corrections) - truth.trained)[:, :3],
                                    axis=1))
        pred.append(trained_variance(cell, result.estimate.cov))
        flagged.append(sum(reason == CONFIG_CHANGED for reason in c.features.reason))
        mismatch.append(bool(result.consistency.flagged))
        scale.append(result.consistency.scale)
    j, p = rms(np.concatenate(joint)), float(np.sqrt(np.mean(np.concatenate(pred))))
    return {"other": other, "flagged": float(np.mean(flagged)), "eq8": rms(np.concatenate(e8)),
            "joint": j, "predicted": p, "ratio": j / p, "mismatch": float(np.mean(mismatch)),
            "scale": float(np.mean(scale))}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cell", type=Path, default=UPRIGHT)
    args = parser.parse_args(argv)
    cell = load_cell(args.cell)
    names = {"baseline": "per point from home", "flagged": "flagged", "same": "same configuration"}
    results = {m: run_mode(cell, m, args.runs, args.seed) for m in names}
    base = results["baseline"]
    rows = [[names[m], int(r["other"]), r["flagged"], r["eq8"] * 1e3, r["joint"] * 1e3, r["predicted"] * 1e3,
             r["ratio"], r["joint"] / base["joint"], 100 * r["mismatch"], r["scale"]]
            for m, r in results.items()]
    print(f"{cell.name}: {len(cell.measurement.points)} points, {args.runs} runs, seed {args.seed}")
    print(table(["training", "other branch", "flagged/run", "eq. 8 RMS [mm]", "joint RMS [mm]",
                 "predicted [mm]", "observed/predicted", "joint / baseline", "runs flagged mismatch [%]",
                 "residual scale"], rows))


if __name__ == "__main__":
    main()
