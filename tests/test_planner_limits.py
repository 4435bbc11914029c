"""The limits QP against an independent solve of the whole problem with Clarabel's own API.

The reference below is written from the problem statement in planner/limits.py alone: all
points at once (no segments), in mm and mrad (not the planner's limit units), built as
scipy.sparse matrices for ``clarabel.DefaultSolver``.
"""

from __future__ import annotations

import clarabel
import numpy as np
import pytest
import scipy.sparse as sp

from pathcorr.cell.model import Limits
from planner.limits import CAP, FLOOR, LimitsProblem
from planner.segment_qp import SegmentSolvers, bucket_size

SEEDS = range(8)


def random_instance(rng: np.random.Generator, n: int):
    """Limits, path distances (m), corrections (n, 6), covariances and links of one run."""
    dof = np.full(6, 1e9)
    dof[rng.choice(6, size=2, replace=False)] = rng.uniform([2e-3, 0.01], [4e-3, 0.03])
    limits = Limits(translation=rng.uniform(3e-3, 6e-3), rotation=np.radians(rng.uniform(1.0, 3.0)),
                    dof=dof, rate=rng.uniform(0.02, 0.08))
    distance = rng.uniform(5e-3, 0.05, n - 1)
    step = rng.normal(size=(n, 6)) * np.r_[[0.4e-3] * 3, [2e-3] * 3]
    c = np.cumsum(step, axis=0) + rng.normal(size=6) * np.r_[[2e-3] * 3, [0.01] * 3]
    bump = rng.integers(0, n)
    c[bump:bump + 3, :3] += rng.normal(size=3) * 5e-3  # a jump beyond the limits
    sigma = np.r_[rng.uniform(5e-5, 1e-3, 3), rng.uniform(1e-4, 3e-3, 3)]
    sigma[rng.integers(0, 6)] = 1.0  # an untrained DOF: effectively unknown
    A = rng.normal(size=(n, 6, 6)) * 0.3 + np.eye(6)
    cov = np.einsum("i,nij,nkj,k->nik", sigma, A, A, sigma)
    linked = rng.random(n - 1) > 0.1
    return limits, distance, c, cov, linked


def reference(limits: Limits, distance: np.ndarray, c: np.ndarray, cov: np.ndarray,
              linked: np.ndarray, tol: float = 1e-10) -> np.ndarray:
    """The whole QP in mm / mrad with clarabel directly; returns x (n, 6) in m, rad.

    Solved for ``d = x - c`` (the optimum is then the clipping cost, not a large offset,
    so the solver's relative tolerance ``tol`` bounds the error of ``x``).
    """
    n = c.shape[0]
    scale = np.r_[[limits.translation] * 3, [limits.rotation] * 3]
    lam, V = np.linalg.eigh(cov / np.outer(scale, scale))
    W_limit = V @ (np.clip(lam, FLOOR**2, CAP**2)[..., None] ** -1 * np.swapaxes(V, 1, 2))
    to_mm = 1e3
    W = W_limit / np.outer(scale * to_mm, scale * to_mm)  # metric for x in mm, mrad
    c_mm = c * to_mm
    rows, b, cones = [], [], []
    finite = np.flatnonzero(limits.dof < 1e8)
    for i in range(n):  # |x_j| <= dof_j:  d_j <= dof_j - c_j,  -d_j <= dof_j + c_j
        for j in finite:
            e = sp.csr_matrix(([1.0], ([0], [6 * i + j])), shape=(1, 6 * n))
            rows += [e, -e]
            b += [limits.dof[j] * to_mm - c_mm[i, j], limits.dof[j] * to_mm + c_mm[i, j]]
    if b:
        cones.append(clarabel.NonnegativeConeT(len(b)))

    def soc(radius: float, terms: list[tuple[int, float]]) -> None:
        # (radius, sum coef * x[point, k:k+3]) in the cone, x = d + c
        M = sp.lil_matrix((4, 6 * n))
        offset = np.zeros(3)
        for col, coef in terms:
            for k in range(3):
                M[1 + k, col + k] = -coef
            offset += coef * c_mm.ravel()[col:col + 3]
        rows.append(M.tocsr())
        b.extend([radius, *offset])
        cones.append(clarabel.SecondOrderConeT(4))

    for i in range(n):
        soc(limits.translation * to_mm, [(6 * i, 1.0)])
        soc(limits.rotation * to_mm, [(6 * i + 3, 1.0)])
    for i in np.flatnonzero(linked):
        soc(limits.rate * distance[i] * to_mm, [(6 * i + 6, 1.0), (6 * i, -1.0)])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = tol
    P = sp.triu(sp.block_diag(list(2.0 * W), format="csc"), format="csc")
    solver = clarabel.DefaultSolver(P, np.zeros(6 * n), sp.vstack(rows, format="csc"), np.array(b),
                                    cones, settings)
    solution = solver.solve()
    assert str(solution.status) in ("Solved", "AlmostSolved"), solution.status
    return (np.array(solution.x).reshape(n, 6) + c_mm) / to_mm


def violation(x: np.ndarray, limits: Limits, distance: np.ndarray, linked: np.ndarray) -> float:
    """Largest excess (m or rad) of ``x`` over any limit."""
    step = np.linalg.norm(np.diff(x[:, :3], axis=0), axis=1) - limits.rate * distance
    return max(float(np.max(np.linalg.norm(x[:, :3], axis=1) - limits.translation)),
               float(np.max(np.linalg.norm(x[:, 3:], axis=1) - limits.rotation)),
               float(np.max(np.abs(x) - limits.dof)),
               float(np.max(step[linked], initial=-1.0)))


@pytest.fixture(scope="module", params=["cvxpy", "clarabel"])
def solvers(request) -> SegmentSolvers:
    return SegmentSolvers(request.param)


@pytest.mark.parametrize("seed", SEEDS)
def test_matches_whole_problem_solved_directly(solvers, seed):
    rng = np.random.default_rng(seed)
    limits, distance, c, cov, linked = random_instance(rng, int(rng.integers(6, 30)))
    result = LimitsProblem(limits, distance, solvers).solve(c, cov, linked)
    assert result.segments and not result.failed.any()
    expected = reference(limits, distance, c, cov, linked)
    np.testing.assert_allclose(result.correction, expected, rtol=0.0, atol=1e-6)  # m, rad
    assert violation(result.correction, limits, distance, linked) <= 1e-9
    outside = np.ones(c.shape[0], dtype=bool)
    for a, b in result.segments:
        outside[a:b] = False
    assert np.array_equal(result.correction[outside], c[outside])  # exactly the estimate


def test_inside_the_limits_nothing_is_solved(solvers):
    rng = np.random.default_rng(3)
    limits, distance, c, cov, linked = random_instance(rng, 40)
    c = c * 1e-3  # far inside every limit
    result = LimitsProblem(limits, distance, solvers).solve(c, cov, linked)
    assert result.solves == 0 and result.segments == ()
    assert np.array_equal(result.correction, c)


def test_rate_limit_smooths_a_jump(solvers):
    """A 3 mm step between neighbours 10 mm apart becomes a symmetric ramp at the rate."""
    n = 40
    limits = Limits(translation=5e-3, rotation=0.05, dof=np.full(6, 1e9), rate=0.03)
    distance = np.full(n - 1, 0.01)
    c = np.zeros((n, 6))
    c[n // 2:, 1] = 3e-3
    cov = np.broadcast_to(np.eye(6) * 1e-8, (n, 6, 6))
    result = LimitsProblem(limits, distance, solvers).solve(c, cov, np.ones(n - 1, dtype=bool))
    x = result.correction
    steps = np.diff(x[:, 1])
    assert np.all(steps >= -1e-12) and np.max(steps) <= 3e-4 + 1e-9  # monotone, within the rate
    np.testing.assert_allclose(x[:, 1] + x[::-1, 1], 3e-3, atol=1e-9)  # symmetric about the jump
    np.testing.assert_allclose(x[:, [0, 2, 3, 4, 5]], 0.0, atol=1e-9)
    ramp = np.flatnonzero(np.abs(x[:, 1] - c[:, 1]) > 1e-9)
    assert 9 <= ramp.size <= 11  # spread over ~ 3 mm / 0.3 mm points, no more
    (a, b), = result.segments
    assert a <= ramp[0] and ramp[-1] < b and b - a < n
    np.testing.assert_array_equal(x[:a], c[:a])
    np.testing.assert_array_equal(x[b:], c[b:])


def test_bucket_sizes():
    sizes = [bucket_size(n) for n in range(1, 200)]
    assert all(s >= n and s < 2 * n for n, s in zip(range(1, 200), sizes, strict=True) if n > 1)
    assert len(set(sizes)) <= 16
