"""The main job on a simulated cell: train, run once, correct, and score against the truth.

``pathcorr run`` is this job plus its report. The pipeline parts it calls are the same
ones a live cell or an archived run uses; only the source of profiles (the simulator) and
the scoring (against :class:`pathcorr.simulation.runs.RunTruth`) are simulation-specific.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pathcorr.cell.model import Cell
from pathcorr.correction.configuration_check import CONFIG_CHANGED
from pathcorr.correction.pipeline import RunResult
from pathcorr.correction.training import PointTraining
from pathcorr.geometry import dof_indices
from pathcorr.simulation.apply import applied_errors
from pathcorr.simulation.controller import measure, train_station
from pathcorr.simulation.runs import RawRun, RunTruth, run_truth
from pathcorr.simulation.sensor_source import SimulatedSensor
from pathcorr.stats import rms

NONLINEAR_POSITION = 1e-4
"""Linearity residual (m) of a position feature above which a training is flagged nonlinear."""
NONLINEAR_ANGLE = np.radians(0.2)
"""Linearity residual (rad) of an angle feature above which a training is flagged nonlinear."""


@dataclass(frozen=True)
class Score:
    """RMS and max of an error over the trained DOFs of all points with a correction.

    Translation in m (norm per point over its trained translational DOFs), rotation in rad.
    """

    rms_translation: float
    max_translation: float
    rms_rotation: float
    max_rotation: float
    points: int


def score(error: np.ndarray) -> Score:
    """Score an error (N, 6) (zeros in untrained DOFs); rows with NaN are left out."""
    e = error[np.all(np.isfinite(error), axis=1)]
    t = np.linalg.norm(e[:, :3], axis=1)
    r = np.linalg.norm(e[:, 3:], axis=1)
    mx = lambda v: float(np.max(v)) if len(v) else float("nan")  # noqa: E731
    return Score(rms(t), mx(t), rms(r), mx(r), len(e))


@dataclass(frozen=True)
class JobResult:
    """Everything one simulated job produced; ``truth`` is used for scoring only."""

    cell: Cell
    seed: int
    mode: str
    trainings: tuple[PointTraining | None, ...]
    """Per correction point its training, None where it failed (reason in :meth:`failures`)."""
    raw: RawRun
    run: RunResult
    truth: RunTruth
    applied: dict[str, np.ndarray]
    """Per application program the translation error (M, 3) m of the applied corrections."""

    @property
    def corrections(self):
        """The per-point corrections (paper eq. 7/8) of the run."""
        return self.run.corrections

    @property
    def dof_mask(self) -> np.ndarray:
        """Trained DOFs (N, 6) of the correction points."""
        mask = np.zeros((len(self.trainings), 6), dtype=bool)
        for i, p in enumerate(self.cell.measurement.points):
            mask[i, dof_indices(p.dofs)] = True
        return mask

    @property
    def joint(self) -> np.ndarray:
        """The joint estimate at the correction points (N, 6): training frames, trained DOFs."""
        R = self.corrections.R_wobj_train
        c = self.run.estimate.corrections.reshape(-1, 2, 3)
        return np.where(self.dof_mask, np.einsum("nji,nkj->nki", R, c).reshape(-1, 6), 0.0)

    @property
    def joint_variance(self) -> np.ndarray:
        """Predicted variance (N,) of the joint estimate summed over the trained translations."""
        R = self.corrections.R_wobj_train
        C = self.run.estimate.cov[:, :3, :3]
        C_train = np.einsum("nji,njk,nkl->nil", R, C, R)
        return np.sum(np.where(self.dof_mask[:, :3], np.diagonal(C_train, axis1=1, axis2=2), 0.0), axis=1)

    def failures(self) -> list[tuple[str, str]]:
        """(point name, reason) of every correction point without a measurement in the run."""
        f = self.corrections.features
        return [(p.name, f.reason[i] or "feature not found")
                for i, p in enumerate(self.cell.measurement.points) if not f.ok[i]]

    def flags(self, i: int) -> list[str]:
        """Flags of correction point ``i``: untrained, no feature, config-changed, ill-posed,
        nonlinear, beyond-training, outlier."""
        t = self.trainings[i]
        if t is None:  # the reason is in the features' reason (:meth:`failures`)
            return ["untrained"] + (["outlier"] if self.run.estimate.outlier[i] else [])
        out = []
        if not self.corrections.features.ok[i]:
            reason = self.corrections.features.reason[i]
            out.append(reason if reason == CONFIG_CHANGED else f"no feature ({reason})")
        if t.is_ill_posed:
            out.append("ill-posed" + (f" ({','.join(t.ill_posed_dofs)})" if t.ill_posed_dofs else ""))
        lin = t.linearity_residual
        if np.any(lin[:2] > NONLINEAR_POSITION) or (len(lin) > 2 and lin[2] > NONLINEAR_ANGLE):
            out.append("nonlinear")
        if self.corrections.beyond_training[i]:
            out.append(f"beyond-training ({self.corrections.range_ratio[i]:.1f} steps)")
        if self.run.estimate.outlier[i]:
            out.append("outlier")
        return out

    def scores(self) -> dict[str, Score]:
        """Scores of no correction, paper eq. 7, eq. 8 and the joint estimate (trained DOFs)."""
        c = self.corrections
        return {
            "none": score(-self.truth.trained),
            "eq7": score(c.eq7 - self.truth.trained),
            "eq8": score(c.eq8 - self.truth.trained),
            "joint": score(self.joint - self.truth.trained),
        }

    @property
    def joint_predicted_rms(self) -> float:
        """Predicted RMS translation error (m) of the joint estimate over the points."""
        return float(np.sqrt(np.mean(self.joint_variance)))


def run_job(cell: Cell, seed: int | None = None, mode: str = "flyby") -> JobResult:
    """Train the cell, perform one measurement run, correct it; seeded (cell seed by default).

    The simulated robot drives the same :class:`pathcorr.correction.station.Station` the robot
    interface serves: training every point with the elemental moves, then one run.
    """
    seed = cell.simulation.seed if seed is None else seed
    sensor = SimulatedSensor(cell, seed, mode=mode)
    station = train_station(cell, sensor)
    result = measure(station, sensor, "simulated")
    plan = sensor.plan
    raw = RawRun(result.profiles, result.T_wobj_tcp_reported, plan.trigger_time, plan.motion_time)
    trainings = tuple(station.trainings)
    truth = run_truth(cell, sensor.truth)
    applied = applied_errors(cell, sensor.truth, truth.applications, result.tables,
                             np.random.default_rng([seed, 2]))
    return JobResult(cell, seed, mode, trainings, raw, result, truth, applied)
