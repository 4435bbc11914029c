"""Distribution of one run's estimate to the default cell's application robots.

The estimate is either the real joint estimate of a simulated run
(:func:`pathcorr.simulation.job.run_job`) or :class:`FieldEstimate`, an estimate with the interface
of :class:`estimation.Estimate` whose corrections are a known field: a rigid work-object
correction plus optional local deviations along the features, so every expected table
value can be computed here from the geometry.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pytest

from pathcorr.cell.model import Cell, PathPoint, nominal_tcp_on_feature
from pathcorr.geometry import (
    apply_correction,
    correction_between,
    correction_pose,
    inverse,
    make_pose,
    pose_from_abb,
    pose_from_kuka,
)
from planner.distribute import distribute, plan_cell
from planner.table import APPLIED, STATUSES

Deviation = Callable[[np.ndarray, np.ndarray], np.ndarray]  # (feature (Q,), arclength (Q,)) -> (Q, 6)


@dataclass(frozen=True)
class Measured:
    """The part of an estimation problem the planner reads: which points were measured."""

    valid: np.ndarray


@dataclass(frozen=True)
class FieldEstimate:
    """An estimate whose mean is ``correction_between(T_p, T T_p) + deviation(feature, s)``.

    ``sigma`` (6,) 1-sigma of every correction (diagonal covariance), or a callable of
    (feature, arclength) giving (Q, 6); ``nan_features`` have no estimate at all.
    """

    cell: Cell
    theta: np.ndarray
    sigma: np.ndarray | Callable = field(default_factory=lambda: np.r_[[1e-4] * 3, [2e-4] * 3])
    deviation: Deviation | None = None
    valid: np.ndarray | None = None
    nan_features: tuple[int, ...] = ()

    def _field(self, feature: np.ndarray, arclength: np.ndarray,
               p_wobj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        T = correction_pose(self.theta)
        mean = np.array([correction_between(make_pose(t=p), T @ make_pose(t=p)) for p in p_wobj])
        if self.deviation is not None:
            mean = mean + self.deviation(feature, arclength)
        sigma = self.sigma(feature, arclength) if callable(self.sigma) \
            else np.broadcast_to(self.sigma, mean.shape)
        cov = np.einsum("ni,ij->nij", sigma**2, np.eye(6))
        bad = np.isin(feature, self.nan_features)
        mean[bad], cov[bad] = np.nan, np.nan
        return mean, cov

    def _points(self):
        pts = self.cell.measurement.points
        return (np.array([self.cell.workobject.feature_index(p.feature) for p in pts]),
                np.array([p.at for p in pts]), np.array([p.T_wobj_feature[:3, 3] for p in pts]))

    @property
    def corrections(self) -> np.ndarray:
        return self._field(*self._points())[0]

    @property
    def cov(self) -> np.ndarray:
        return self._field(*self._points())[1]

    @property
    def outlier(self) -> np.ndarray:
        return np.zeros(len(self.cell.measurement.points), dtype=bool)

    @property
    def problem(self) -> Measured:
        n = len(self.cell.measurement.points)
        return Measured(np.ones(n, dtype=bool) if self.valid is None else self.valid)

    def predict(self, feature, arclength, p_wobj):
        return self._field(np.asarray(feature), np.asarray(arclength), np.asarray(p_wobj))


SMALL = np.r_[0.8e-3, -0.5e-3, 0.3e-3, 1e-3, -0.5e-3, 1.5e-3]  # a placement well inside the limits


def expected_correction(cell: Cell, program: str, theta: np.ndarray) -> np.ndarray:
    """The rigid correction (n, 6) at each TCP of ``program``, in its table's frame axes."""
    prog = next(p for p in cell.applications if p.name == program)
    robot = cell.robot(prog.robot)
    T = correction_pose(theta)
    c = np.array([correction_between(make_pose(t=p.T_wobj_tcp[:3, 3]), T @ make_pose(t=p.T_wobj_tcp[:3, 3]))
                  for p in prog.points])
    if robot.frame == "base":
        R = (inverse(robot.T_world_base) @ cell.workobject.T_world_wobj)[:3, :3]
        c = np.concatenate([c[:, :3] @ R.T, c[:, 3:] @ R.T], axis=1)
    return c


def applied_within_limits(cell: Cell, tables: dict) -> None:
    """Every applied row within its robot's limits; rate between applied neighbours."""
    for prog in cell.applications:
        if prog.name not in tables:
            continue
        limits = cell.robot(prog.robot).limits
        rows = tables[prog.name].rows
        for row in rows:
            if row.status in APPLIED:
                assert np.linalg.norm(row.correction[:3]) <= limits.translation + 1e-9
                assert np.linalg.norm(row.correction[3:]) <= limits.rotation + 1e-9
                assert np.all(np.abs(row.correction) <= limits.dof + 1e-9)
        p = np.array([pt.T_wobj_tcp[:3, 3] for pt in prog.points])
        bound = limits.rate * np.linalg.norm(np.diff(p, axis=0), axis=1)
        for i, (a, b) in enumerate(zip(rows[:-1], rows[1:], strict=True)):
            if a.status in APPLIED and b.status in APPLIED:  # held rows too
                assert np.linalg.norm(b.correction[:3] - a.correction[:3]) <= bound[i] + 1e-9


@pytest.fixture(scope="module")
def plan(default_cell):
    return plan_cell(default_cell)


def test_real_estimate_gives_every_robot_a_table(default_cell, plan, default_job):
    tables = distribute(plan, default_job.run.estimate)
    assert set(tables) == {p.name for p in default_cell.applications}
    for prog in default_cell.applications:
        robot = default_cell.robot(prog.robot)
        t = tables[prog.name]
        assert (t.robot, t.program, t.frame, t.vendor) == (robot.name, prog.name, robot.frame, robot.vendor)
        assert [r.name for r in t.rows] == [p.name for p in prog.points]
        assert [r.index for r in t.rows] == list(range(len(prog.points)))
        assert all(r.status in STATUSES for r in t.rows)
        assert len(t.vendor_rows()) == len(prog.points)
    applied_within_limits(default_cell, tables)


def test_corrections_inside_the_limits_are_the_estimate(default_cell, plan):
    tables = distribute(plan, FieldEstimate(default_cell, SMALL))
    for prog in default_cell.applications:
        t = tables[prog.name]
        assert set(t.statuses) == {"ok"}
        np.testing.assert_allclose(t.corrections, expected_correction(default_cell, prog.name, SMALL),
                                   rtol=0.0, atol=1e-15)


def test_sigma_includes_the_robot_accuracy(default_cell):
    """Absolute accuracy for application robots, repeatability for the measurement robot."""
    meas = default_cell.measurement_robot
    weld = next(p for p in default_cell.applications if p.name == "weld")
    cell = dataclasses.replace(default_cell, applications=(weld, dataclasses.replace(weld, name="on_meas",
                                                                                   robot=meas.name)))
    sigma = np.r_[2e-4, 1e-4, 5e-5, 1e-4, 1e-4, 1e-4]
    tables = distribute(plan_cell(cell, compile_sizes=()), FieldEstimate(cell, SMALL, sigma=sigma))
    for name, a in (("weld", default_cell.robot("weld1").accuracy.absolute),
                    ("on_meas", meas.accuracy.repeatability)):
        expected = np.sqrt(sigma[0] ** 2 + a**2 / 3.0)  # largest axis: x, plus a / sqrt(3) per axis
        np.testing.assert_allclose([r.sigma for r in tables[name].rows], expected, rtol=1e-12)


def test_lever_arm_of_an_offset_tcp(default_cell):
    """A TCP 30 mm off its feature point gets t + r x l (the estimate's rotation about p)."""
    weld = next(p for p in default_cell.applications if p.name == "weld")
    offset = np.array([0.0, 0.02, 0.0])  # in the feature frame
    points = tuple(PathPoint(p.name, p.feature, p.at,
                             nominal_tcp_on_feature(p.T_wobj_feature, np.zeros(3), offset), p.T_wobj_feature)
                   for p in weld.points)
    cell = dataclasses.replace(default_cell, applications=(dataclasses.replace(weld, points=points),))
    theta = np.r_[0.0, 0.0, 0.0, 2e-3, -1e-3, 3e-3]
    table = distribute(plan_cell(cell, compile_sizes=()), FieldEstimate(cell, theta))["weld"]
    T = correction_pose(theta)
    for row, p in zip(table.rows, points, strict=True):
        p_feature = make_pose(t=p.T_wobj_feature[:3, 3])
        at_feature = correction_between(p_feature, T @ p_feature)
        lever = p.T_wobj_tcp[:3, 3] - p.T_wobj_feature[:3, 3]
        expected = at_feature[:3] + np.cross(at_feature[3:], lever)
        np.testing.assert_allclose(row.correction[:3], expected, atol=1e-15)
        np.testing.assert_allclose(row.correction[3:], at_feature[3:], atol=1e-15)


def test_rate_limit_smooths_a_step(default_cell, plan):
    """A 2 mm step across the sill: the weld rows ramp at 30 mm/m, the rest keep the estimate."""
    def step(feature, s):
        d = np.zeros((feature.size, 6))
        d[:, 1] = np.where((feature == 0) & (s > 0.6), 2e-3, 0.0)
        return d

    est = FieldEstimate(default_cell, SMALL, deviation=step)
    table = distribute(plan, est)["weld"]
    prog = plan.programs[0]
    c = expected_correction(default_cell, "weld", SMALL)
    sill = np.array([p.feature == "sill" for p in prog.program.points])
    ats = np.array([p.at for p in prog.program.points])
    c[sill & (ats > 0.6), 1] += 2e-3
    x = table.corrections
    steps = np.linalg.norm(np.diff(x[:, :3], axis=0), axis=1)
    raw = np.linalg.norm(np.diff(c[:, :3], axis=0), axis=1)
    jump = int(np.argmax(raw * sill[1:]))
    assert raw[jump] > prog.limits.rate_bound[jump] + 1e-4  # the estimate jumps beyond the rate
    assert steps[jump] <= prog.limits.rate_bound[jump] + 1e-9  # the table does not
    statuses = table.statuses
    assert statuses[jump] == statuses[jump + 1] == "clipped"
    assert table.rows[jump].limit == table.rows[jump + 1].limit == "rate"
    far = np.abs(np.arange(len(x)) - jump) > 4
    assert all(statuses[i] == "ok" for i in np.flatnonzero(far))
    np.testing.assert_array_equal(x[far], c[far])
    applied_within_limits(default_cell, {"weld": table})


def test_predicted_and_unavailable(default_cell, plan):
    """Rows relying on an unmeasured correction point are predicted; without estimate unavailable."""
    valid = np.ones(len(default_cell.measurement.points), dtype=bool)
    valid[default_cell.measurement.index("S10")] = False
    pillar = default_cell.workobject.feature_index("pillar")
    tables = distribute(plan, FieldEstimate(default_cell, SMALL, valid=valid, nan_features=(pillar,)))
    s09, s10, s11 = (default_cell.measurement.points[default_cell.measurement.index(n)].at
                     for n in ("S09", "S10", "S11"))
    for name in ("weld", "clean"):
        prog = next(p for p in default_cell.applications if p.name == name)
        for p, row in zip(prog.points, tables[name].rows, strict=True):
            near = p.feature == "sill" and s09 < p.at < s11
            assert row.status == ("predicted" if near else "ok"), (name, p.name, p.at, s10)
    inspect = next(p for p in default_cell.applications if p.name == "inspect")
    for p, row in zip(inspect.points, tables["inspect"].rows, strict=True):
        assert row.status == ("unavailable" if p.feature == "pillar" else "ok")
        if row.status == "unavailable":
            assert not row.correction.any() and row.sigma == 0.0


def test_vendor_rows_hold_the_corrected_pose(default_cell, plan):
    tables = distribute(plan, FieldEstimate(default_cell, SMALL))
    for prog in default_cell.applications:
        robot = default_cell.robot(prog.robot)
        T_frame_wobj = inverse(robot.T_world_base) @ default_cell.workobject.T_world_wobj \
            if robot.frame == "base" else np.eye(4)
        for row, vendor, p in zip(tables[prog.name].rows, tables[prog.name].vendor_rows(), prog.points,
                                  strict=True):
            wanted = apply_correction(T_frame_wobj @ p.T_wobj_tcp, row.correction)
            pose = (pose_from_kuka(vendor["pose_kuka"]) if robot.vendor == "kuka"
                    else pose_from_abb(vendor["pose_abb"]))
            np.testing.assert_allclose(pose, wanted, atol=1e-9)
            np.testing.assert_allclose(vendor["correction_mm_deg"][:3], row.correction[:3] * 1e3)
