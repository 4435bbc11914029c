"""The main job on a simulated cell: train, run once, correct, and score against the truth.

``pathcorr run`` is this job plus its report. The pipeline parts it calls are the same
ones a live cell or an archived run uses; only the source of profiles (the simulator) and
the scoring (against :class:`pathcorr.simulation.runs.RunTruth`) are simulation-specific.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pathcorr.cell import Cell
from pathcorr.correction import CorrectionModel
from pathcorr.pipeline import PointCorrections, correct_run, train_cell
from pathcorr.simulation.runs import RawRun, RunTruth, simulate_measurement_run, training_measure
from pathcorr.simulation.truth import Truth, draw_truth
from pathcorr.training import PointTraining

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
    rms = lambda v: float(np.sqrt(np.mean(v**2))) if len(v) else float("nan")  # noqa: E731
    mx = lambda v: float(np.max(v)) if len(v) else float("nan")  # noqa: E731
    return Score(rms(t), mx(t), rms(r), mx(r), len(e))


@dataclass(frozen=True)
class JobResult:
    """Everything one simulated job produced; ``truth`` is used for scoring only."""

    cell: Cell
    seed: int
    mode: str
    trainings: tuple[PointTraining, ...]
    raw: RawRun
    corrections: PointCorrections
    truth: RunTruth

    def flags(self, i: int) -> list[str]:
        """Flags of correction point ``i``: no feature, ill-posed, nonlinear."""
        out = []
        if not self.corrections.features.ok[i]:
            out.append(f"no feature ({self.corrections.features.reason[i]})")
        t = self.trainings[i]
        if t.is_ill_posed:
            out.append("ill-posed" + (f" ({','.join(t.unobservable)})" if t.unobservable else ""))
        lin = t.linearity_residual
        if np.any(lin[:2] > NONLINEAR_POSITION) or (len(lin) > 2 and lin[2] > NONLINEAR_ANGLE):
            out.append("nonlinear")
        return out

    def scores(self) -> dict[str, Score]:
        """Scores of no correction, paper eq. 7 and eq. 8 against the truth (trained DOFs)."""
        c = self.corrections
        return {
            "none": score(-self.truth.trained),
            "eq7": score(c.eq7 - self.truth.trained),
            "eq8": score(c.eq8 - self.truth.trained),
        }


def train_simulated(cell: Cell, truth: Truth, rng: np.random.Generator) -> tuple[PointTraining, ...]:
    """Training run of every correction point on the simulator (work object at nominal)."""
    sources = [training_measure(cell, truth, i, rng) for i in range(len(cell.measurement.points))]
    return train_cell(cell, sources)


def run_job(cell: Cell, seed: int | None = None, mode: str = "flyby") -> JobResult:
    """Train the cell, perform one measurement run, correct it; seeded (cell seed by default)."""
    seed = cell.simulation.seed if seed is None else seed
    rng = np.random.default_rng(seed)
    truth = draw_truth(cell, rng)
    trainings = train_simulated(cell, truth, rng)
    raw, run_truth = simulate_measurement_run(cell, truth, rng, mode=mode)
    model = CorrectionModel.from_trainings(trainings)
    corrections = correct_run(cell, model, raw.profiles, raw.T_wobj_tcp)
    return JobResult(cell, seed, mode, trainings, raw, corrections, run_truth)
