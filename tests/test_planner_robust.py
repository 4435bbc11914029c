"""The limits QP never fails silently: retries, the acceptance check and garbage input.

Truth: the whole problem solved independently (tests/test_planner_limits.py ``reference``,
mm and mrad, Clarabel's own API) and the limits themselves (every answer is checked
against them here, not by the planner's own check).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_planner_limits import random_instance, reference

from pathcorr.cell.model import Limits
from pathcorr.errors import PlanningError
from planner.limits import LimitsProblem, limit_metric, scale_of
from planner.segment_qp import BACKENDS, SOLVED, SegmentSolvers
from planner.segment_rescue import FEASIBILITY, excess, polish


def violation_lu(x: np.ndarray, limits: Limits, distance: np.ndarray, linked: np.ndarray) -> float:
    """Largest excess of ``x`` (n, 6) over any limit, in limit units (translation limit for
    translations and the rate, rotation limit for rotations)."""
    s = scale_of(limits)
    step = np.linalg.norm(np.diff(x[:, :3], axis=0), axis=1) - limits.rate * distance
    return max(float(np.max(np.linalg.norm(x[:, :3], axis=1) / s[0] - 1.0)),
               float(np.max(np.linalg.norm(x[:, 3:], axis=1) / s[3] - 1.0)),
               float(np.max((np.abs(x) - limits.dof) / s)),
               float(np.max(step[linked], initial=-1.0)) / s[0])


def objective(x: np.ndarray, c: np.ndarray, cov: np.ndarray, limits: Limits) -> float:
    d = (x - c) / scale_of(limits)
    return float(np.einsum("ni,nij,nj->", d, limit_metric(cov, limits), d))


@pytest.fixture(scope="module", params=BACKENDS)
def solvers(request) -> SegmentSolvers:
    return SegmentSolvers(request.param)


CLARABEL_NUMERICAL_ERROR = 1261
"""Seed of a feasible, well-scaled 4-point instance (``random_instance(rng, 4)``) on which
the compiled direct-Clarabel problem reports NumericalError (found by a seeded search)."""
TINY_RATE = 8
"""Seed of a 12-point instance which, with a rate limit of 1e-6 m/m, cvxpy answered only
"almost solved" with a violation of 5.9e-8 limit units (and direct Clarabel 8.8e-8)."""
ZERO_RADIUS = dict(seed=11, n=11, cov_kind="full", zero_steps=True, rate=1e-9, zero_dof=False)
"""The property test's instance (:func:`transformed`) that no solve answered within the
tolerance (found failing for both backends): rate bounds of 0 .. 1.4e-8 limit units along
a chain of 10 points, cones without interior (Clarabel NumericalError, InsufficientProgress,
"almost solved" 1.5e-8 beyond a bound) until they were solved as equalities
(:mod:`planner.segment_merge`)."""
COARSE_TIE = dict(seed=1558692552, n=14, cov_kind="full", zero_steps=True, rate=1e-9, zero_dof=False)
"""Instance 350 of benchmarks/limits_degenerate.py: rate bounds of 0 .. 1e-7 limit units,
answered within the tolerance only with the bounds below 1e-7 tied (a coarse level)."""

def transformed(seed: int, n: int, cov_kind: str, zero_steps: bool, rate: float | None, zero_dof: bool):
    """``random_instance(default_rng(seed), n)`` made degenerate as the property test draws it:
    a rate limit of ``rate`` m/m (``None``: as drawn), one DOF limited to 0, half the path
    steps of length 0, covariances rank-deficient ("rank": exact zeros) or near-singular
    ("near": 1e-20 of the rest) instead of "full"."""
    rng = np.random.default_rng(seed)
    limits, distance, c, cov, linked = random_instance(rng, n)
    if rate is not None:
        limits = dataclasses.replace(limits, rate=rate)
    if zero_dof:
        dof = limits.dof.copy()
        dof[int(rng.integers(0, 6))] = 0.0
        limits = dataclasses.replace(limits, dof=dof)
    if zero_steps:
        distance = np.where(rng.random(n - 1) < 0.5, 0.0, distance)
    if cov_kind != "full":
        lam, V = np.linalg.eigh(cov)
        lam[:, :int(rng.integers(1, 4))] = 0.0 if cov_kind == "rank" else 1e-20 * lam[:, -1:]
        cov = np.einsum("nij,nj,nkj->nik", V, lam, V)
    return limits, distance, c, cov, linked


def _first_status(backend: str, limits, distance, c, cov, linked) -> str:
    """Status of the first, compiled solve of each segment problem (no retries)."""
    fresh = SegmentSolvers(backend)
    seen = []
    original = fresh.answer

    def first(data):
        seen.append(fresh.get(data.m).solve(data)[1])
        return original(data)

    fresh.answer = first
    LimitsProblem(limits, distance, fresh).solve(c, cov, linked)
    return ",".join(seen)


def test_numerical_error_instance_is_solved_by_both_backends(solvers) -> None:
    limits, distance, c, cov, linked = random_instance(np.random.default_rng(CLARABEL_NUMERICAL_ERROR), 4)
    assert "NumericalError" in _first_status("clarabel", limits, distance, c, cov, linked)
    result = LimitsProblem(limits, distance, solvers).solve(c, cov, linked)
    assert not result.failed.any() and result.notes == ()
    assert violation_lu(result.correction, limits, distance, linked) <= FEASIBILITY
    np.testing.assert_allclose(result.correction, reference(limits, distance, c, cov, linked), atol=1e-6)


def test_tiny_rate_limit_is_solved_by_both_backends(solvers) -> None:
    limits, distance, c, cov, linked = random_instance(np.random.default_rng(TINY_RATE), 12)
    limits = dataclasses.replace(limits, rate=1e-6)
    assert SOLVED not in _first_status("cvxpy", limits, distance, c, cov, linked)
    result = LimitsProblem(limits, distance, solvers).solve(c, cov, linked)
    assert not result.failed.any() and result.retried >= 1
    assert violation_lu(result.correction, limits, distance, linked) <= FEASIBILITY
    expected = reference(limits, distance, c, cov, linked)
    assert objective(result.correction, c, cov, limits) <= objective(expected, c, cov, limits) * (1 + 1e-6)
    np.testing.assert_allclose(result.correction, expected, atol=1e-6)


def test_zero_radius_rate_cones_are_solved_by_both_backends(solvers) -> None:
    limits, distance, c, cov, linked = transformed(**ZERO_RADIUS)
    assert SOLVED not in _first_status(solvers.backend, limits, distance, c, cov, linked)
    result = LimitsProblem(limits, distance, solvers).solve(c, cov, linked)
    assert not result.failed.any() and result.notes == () and result.tied == 0
    assert violation_lu(result.correction, limits, distance, linked) <= FEASIBILITY
    expected = reference(limits, distance, c, cov, linked)
    assert objective(result.correction, c, cov, limits) <= objective(expected, c, cov, limits) * (1 + 1e-6)
    np.testing.assert_allclose(result.correction, expected, atol=1e-6)


def test_a_coarse_tie_is_counted_and_close_to_the_optimum(solvers) -> None:
    limits, distance, c, cov, linked = transformed(**COARSE_TIE)
    result = LimitsProblem(limits, distance, solvers).solve(c, cov, linked)
    assert not result.failed.any() and result.tied == 1
    assert violation_lu(result.correction, limits, distance, linked) <= FEASIBILITY
    expected = reference(limits, distance, c, cov, linked)
    assert objective(result.correction, c, cov, limits) <= objective(expected, c, cov, limits) * (1 + 1e-6)
    np.testing.assert_allclose(result.correction, expected, atol=1e-6)


def test_an_answer_beyond_the_tolerance_is_polished_or_refused() -> None:
    """polish() moves an answer just inside every limit, or refuses (never passes it on)."""
    rng = np.random.default_rng(5)
    limits, distance, c, cov, linked = random_instance(rng, 6)
    problem = LimitsProblem(limits, distance, SegmentSolvers("clarabel"))
    captured = []
    original = problem.solvers.answer
    problem.solvers.answer = lambda data: captured.append(data) or original(data)
    problem.solve(c, cov, np.ones(5, dtype=bool))
    data = captured[0]
    u = problem.solvers.get(data.m).solve(data)[0]
    outward = u * (1 + 1e-8)  # beyond the balls it touches by ~1e-8
    assert excess(data, outward) > FEASIBILITY
    fixed = polish(data, outward)
    assert fixed is not None and excess(data, fixed) <= FEASIBILITY and np.abs(fixed - outward).max() < 1e-7
    assert polish(data, u * 1.01) is None  # 1 % out: too far to move without re-solving


# --- garbage in -------------------------------------------------------------------------

def _problem(n: int = 8):
    limits, distance, c, cov, linked = random_instance(np.random.default_rng(2), n)
    return limits, distance, c, cov, np.ones(n - 1, dtype=bool)


@pytest.mark.parametrize(("change", "field"), [
    (dict(translation=0.0), "limits.translation"), (dict(translation=float("nan")), "limits.translation"),
    (dict(rotation=-0.01), "limits.rotation"), (dict(rate=-0.03), "limits.rate"),
    (dict(rate=float("nan")), "limits.rate"), (dict(dof=np.full(6, np.nan)), "limits.dof"),
    (dict(dof=np.r_[-1e-3, np.full(5, 1e9)]), "limits.dof")])
def test_bad_limits_are_planning_errors(change, field) -> None:
    limits, distance, *_ = _problem()
    with pytest.raises(PlanningError, match=field.replace(".", r"\.")):
        LimitsProblem(dataclasses.replace(limits, **change), distance, SegmentSolvers("clarabel"))


def test_bad_distances_and_shapes_are_planning_errors() -> None:
    limits, distance, c, cov, linked = _problem()
    for bad in (np.r_[distance[:3], -1e-3, distance[4:]], np.r_[distance[:3], np.nan, distance[4:]]):
        with pytest.raises(PlanningError, match="between points 3 and 4"):
            LimitsProblem(limits, bad, SegmentSolvers("clarabel"))
    problem = LimitsProblem(limits, distance, SegmentSolvers("clarabel"))
    with pytest.raises(PlanningError, match=r"covariances must have shape \(8, 6, 6\)"):
        problem.solve(c, cov[:, :3, :3], linked)
    with pytest.raises(PlanningError, match=r"corrections must have shape \(8, 6\)"):
        problem.solve(c[:-1], cov, linked)


@pytest.mark.parametrize(("garbage", "why"), [
    (lambda C: np.full((6, 6), np.nan), "covariance not finite"),
    (lambda C: -C, "negative variance"),
    (lambda C: C + 0.9 * np.sqrt(np.outer(np.diag(C), np.diag(C))) * (1 - np.eye(6)), "not positive semi"),
    (lambda C: C + np.triu(np.full((6, 6), 1e-3 * np.abs(C).max()), 1), "not symmetric")])
def test_a_garbage_covariance_fails_its_point_only(solvers, garbage, why) -> None:
    limits, distance, c, cov, linked = _problem()
    c = c.copy()
    c[:, 1] += 2 * limits.translation  # every point beyond the limit: one segment
    cov = cov.copy()
    cov[3] = garbage(cov[3])
    result = LimitsProblem(limits, distance, solvers).solve(c, cov, linked)
    np.testing.assert_array_equal(result.failed, np.arange(8) == 3)
    np.testing.assert_array_equal(result.invalid, np.arange(8) == 3)
    assert len(result.notes) == 1 and result.notes[0].startswith("point 3:") and why in result.notes[0]
    for part in (slice(0, 3), slice(4, 8)):  # the two chains either side, each within the limits
        x = result.correction[part]
        linked_part = np.ones(len(x) - 1, bool)
        assert violation_lu(x, limits, distance[part.start:part.stop - 1], linked_part) <= FEASIBILITY


def test_a_nan_correction_fails_its_point_only(solvers) -> None:
    limits, distance, c, cov, linked = _problem()
    c = c.copy()
    c[5, 2] = np.nan
    result = LimitsProblem(limits, distance, solvers).solve(c, cov, linked)
    np.testing.assert_array_equal(result.failed, np.arange(8) == 5)
    assert result.notes == ("point 5: correction not finite",)


# --- property: no feasible instance rejected, no violation beyond the tolerance ---------

@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31), n=st.integers(2, 14), cov_kind=st.sampled_from(["full", "rank", "near"]),
       zero_steps=st.booleans(), rate=st.sampled_from([None, 1e-6, 1e-9, 0.0]), zero_dof=st.booleans())
def test_random_instances_are_solved_within_the_tolerance(solvers, seed, n, cov_kind, zero_steps, rate,
                                                         zero_dof) -> None:
    limits, distance, c, cov, linked = transformed(seed, n, cov_kind, zero_steps, rate, zero_dof)
    result = LimitsProblem(limits, distance, solvers).solve(c, cov, linked)
    assert not result.failed.any(), result.notes
    assert violation_lu(result.correction, limits, distance, linked) <= FEASIBILITY
