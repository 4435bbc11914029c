"""Training (paper sec. 3): S by line fits, J by SVD, against analytic and certified truths."""

import dataclasses

import numpy as np
import pytest

from pathcorr.correction.training import (
    ILL_POSED_CONDITION,
    pseudo_inverse,
    train_from_samples,
    train_point,
    training_offsets,
)
from pathcorr.errors import TrainingError
from pathcorr.geometry import DOF_NAMES, dof_indices

STEPS = {"x": 4e-3, "y": 4e-3, "z": 4e-3, "rx": np.radians(1.0), "ry": np.radians(1.0),
         "rz": np.radians(1.0)}


def linear_sensor(s0, S_full):
    """s = s0 + S_full @ offset: a linear sensor seeing the robot displaced by offset."""
    return lambda offset: s0 + S_full @ offset


def full_rank_S(rng, m, k):
    while True:
        S = rng.normal(size=(m, k))
        if np.linalg.cond(S) < 50.0:
            return S


# --- training recovers the truth -------------------------------------------------------------


@pytest.mark.parametrize("dofs", [("x", "y", "z"), ("y", "z", "rx"), DOF_NAMES, ("rz",)])
@pytest.mark.parametrize("pattern", [None, (-1.0, -0.5, 0.5, 1.0), (0.5, 1.0)])
def test_linear_sensor_recovers_S_true(dofs, pattern):
    rng = np.random.default_rng(1)
    m = 7
    s0 = rng.normal(scale=0.05, size=m)
    S_full = full_rank_S(rng, m, 6)
    calls = []

    def measure(offset):
        calls.append(offset.copy())
        return linear_sensor(s0, S_full)(offset)

    tr = train_point(measure, dofs, STEPS, pattern=pattern)
    cols = dof_indices(dofs)
    np.testing.assert_allclose(tr.S, S_full[:, cols], rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr.J, np.linalg.pinv(S_full[:, cols]), rtol=0, atol=1e-10)
    np.testing.assert_array_equal(tr.s0, s0)
    assert tr.rank == len(dofs) and tr.unobservable == () and np.isfinite(tr.condition)
    # rank and condition refer to S per elemental move (mixed m / rad steps)
    assert tr.condition == pytest.approx(np.linalg.cond(S_full[:, cols] * tr.steps), rel=1e-9)
    assert tr.linearity_residual.shape == (m,) and np.all(tr.linearity_residual < 1e-15)
    # the nominal is measured exactly once, first; then len(pattern) moves per DOF
    n_moves = len(pattern or (-1, 1))
    assert len(calls) == 1 + len(dofs) * n_moves
    assert not np.any(calls[0]) and all(np.count_nonzero(c) == 1 for c in calls[1:])
    np.testing.assert_array_equal(tr.steps, [STEPS[d] for d in dofs])
    assert tr.samples.offsets.shape == (len(calls), 6)
    assert tr.samples.values.shape == (len(calls), m)


def test_quadratic_term_gives_analytic_linearity_residual():
    # s = s0 + S x + c * y^2: samples at t = -d, 0, d leave residuals c d^2/3, -2 c d^2/3,
    # c d^2/3 about the fitted line (max 2|c| d^2 / 3); the symmetric slope is unaffected.
    rng = np.random.default_rng(2)
    s0, S_full = rng.normal(size=3), full_rank_S(rng, 3, 6)
    c = np.array([30.0, -5.0, 0.0])  # 1/m
    d = STEPS["y"]

    def measure(offset):
        return s0 + S_full @ offset + c * offset[1] ** 2

    tr = train_point(measure, ("x", "y", "z"), STEPS)
    np.testing.assert_allclose(tr.linearity_residual, 2 * np.abs(c) * d**2 / 3, rtol=1e-9,
                               atol=1e-16)
    np.testing.assert_allclose(tr.S, S_full[:, :3], rtol=0, atol=1e-12)
    # multipliers (-1, -1/2, 1/2, 1) with the nominal: mean t^2 = d^2/2, max residual |c| d^2/2
    tr4 = train_point(measure, ("x", "y", "z"), STEPS, pattern=(-1.0, -0.5, 0.5, 1.0))
    np.testing.assert_allclose(tr4.linearity_residual, np.abs(c) * d**2 / 2, rtol=1e-9,
                               atol=1e-16)


def test_one_sided_pattern_quadratic_bias_and_residual():
    # one-sided moves t = 0, d/2, d of s = c t^2: the line through them has slope c d and
    # residuals (1/12, -1/6, 1/12) c d^2
    c, d = np.array([20.0, -3.0]), STEPS["z"]

    def measure(offset):
        return np.array([offset[2], -offset[2]]) + c * offset[2] ** 2

    tr = train_point(measure, ("z",), STEPS, pattern=(0.5, 1.0))
    np.testing.assert_allclose(tr.S[:, 0], [1.0, -1.0] + c * d, rtol=1e-10)
    np.testing.assert_allclose(tr.linearity_residual, np.abs(c) * d**2 / 6, rtol=1e-9)


def test_paper_fig3_three_point_slope():
    # Fig. 3 / eq. 2: a three-point line fit in x of +-4 mm; slope -0.58, +0.38, +0.01.
    slopes = np.array([-0.58, 0.38, 0.01])
    offsets = np.array([[0, 0, 0, 0, 0, 0], [-4e-3, 0, 0, 0, 0, 0], [4e-3, 0, 0, 0, 0, 0]])
    values = np.array([10e-3, 20e-3, 0.1]) + offsets[:, :1] * slopes
    tr = train_from_samples(offsets, values, ("x",))
    np.testing.assert_allclose(tr.S[:, 0], slopes, rtol=1e-12)


def test_sample_order_does_not_matter():
    rng = np.random.default_rng(3)
    s0, S_full = rng.normal(size=4), full_rank_S(rng, 4, 6)
    offsets = training_offsets(("x", "rz"), STEPS, (-1.0, -0.3, 0.6, 1.0))
    values = np.array([s0 + S_full @ o + 0.5 * o**2 @ np.ones(6) for o in offsets])
    a = train_from_samples(offsets, values, ("x", "rz"))
    perm = rng.permutation(len(offsets))
    b = train_from_samples(offsets[perm], values[perm], ("x", "rz"))
    np.testing.assert_allclose(a.S, b.S, rtol=1e-13)
    np.testing.assert_allclose(a.linearity_residual, b.linearity_residual, rtol=1e-9)


# --- rank deficiency: DOFs the sensor cannot see ---------------------------------------------


def test_zero_column_is_unobservable_by_name():
    # straight edge along x: moving along x changes nothing
    rng = np.random.default_rng(4)
    S_full = full_rank_S(rng, 3, 6)
    S_full[:, 0] = 0.0
    tr = train_point(linear_sensor(rng.normal(size=3), S_full), ("x", "y", "z"), STEPS)
    assert tr.rank == 2 and tr.condition == np.inf and tr.unobservable == ("x",)
    assert tr.is_ill_posed
    np.testing.assert_allclose(np.abs(tr.null_space[:, 0]), [1, 0, 0], atol=1e-12)
    assert tr.summary("P07") == "P07: rank 2/3, cond inf, unobservable: x, ILL-POSED"
    # the observable part is still inverted: J S is the projector onto y, z
    np.testing.assert_allclose(tr.J @ tr.S, np.diag([0.0, 1.0, 1.0]), atol=1e-12)


def test_noisy_null_column_names_that_dof_alone():
    # a step edge trained in x, y, z, rx: 3 values, 4 DOFs (rank 3); x along the edge is seen
    # only through noise. Every DOF has a tiny component in the null direction, x alone a share.
    rng = np.random.default_rng(8)
    S = np.zeros((3, 6))
    S[:, 1:4] = full_rank_S(rng, 3, 3)
    S[:, 0] = 1e-3 * rng.normal(size=3)  # the slope a 4 mm move along x shows in noise
    tr = train_point(linear_sensor(np.zeros(3), S), ("x", "y", "z", "rx"), STEPS)
    assert tr.rank == 3 and np.all(np.abs(tr.null_space[:, 0]) > 1e-6)  # the old rule named all
    assert tr.unobservable == ("x",) and tr.ill_posed_dofs == ("x",)
    assert tr.summary("S01") == "S01: rank 3/4, cond inf, unobservable: x, ILL-POSED"


def test_ill_conditioned_dof_is_the_weak_direction():
    # full rank, but x seen 1e4 times weaker per step than y and z: x is named, not y, z
    rng = np.random.default_rng(9)
    S = np.zeros((3, 6))
    S[:, 1:3] = full_rank_S(rng, 3, 2)
    S[:, 0] = 1e-4 * rng.normal(size=3)
    tr = train_point(linear_sensor(np.zeros(3), S), ("x", "y", "z"), STEPS)
    assert tr.rank == 3 and tr.unobservable == () and tr.condition > ILL_POSED_CONDITION
    assert tr.ill_conditioned == ("x",) and tr.ill_posed_dofs == ("x",)
    assert "ill-conditioned: x, ILL-POSED" in tr.summary("P")
    # a weak combination names both of its DOFs
    S[:, 0] = S[:, 1] + 1e-4 * rng.normal(size=3)  # x and y seen almost alike
    tr = train_point(linear_sensor(np.zeros(3), S), ("x", "y", "z"), STEPS)
    assert tr.ill_conditioned == ("x", "y")


def test_coupled_null_direction_in_dof_space():
    # x and rz seen only through x + L rz (a lever L): null direction (L, -1) in (x, rz), m, rad
    L = 0.05
    rng = np.random.default_rng(5)
    S_full = full_rank_S(rng, 4, 6)
    S_full[:, 5] = L * S_full[:, 0]
    tr = train_point(linear_sensor(np.zeros(4), S_full), ("x", "y", "rz"), STEPS)
    assert tr.rank == 2 and tr.unobservable == ("x", "rz")
    n = np.array([L, 0.0, -1.0]) / np.hypot(L, 1.0)
    np.testing.assert_allclose(abs(tr.null_space[:, 0] @ n), 1.0, rtol=1e-12)
    np.testing.assert_allclose(tr.S @ tr.null_space, 0.0, atol=1e-12)


def test_well_posed_summary_and_threshold():
    rng = np.random.default_rng(6)
    tr = train_point(linear_sensor(np.zeros(3), full_rank_S(rng, 3, 6)), ("y", "z"), STEPS)
    assert not tr.is_ill_posed and tr.condition < ILL_POSED_CONDITION
    assert tr.summary("P01") == f"P01: rank 2/2, cond {tr.condition:.1e}"
    # same columns, one 1e4 times weaker per step: ill-conditioned, not rank-deficient
    S = np.array([[1.0, 0.0], [0.0, 1e-4], [0.0, 0.0]])
    tr = train_point(linear_sensor(np.zeros(3), np.column_stack([np.zeros((3, 1)), S,
                                                                 np.zeros((3, 3))])),
                     ("y", "z"), STEPS)
    assert tr.rank == 2 and tr.is_ill_posed and tr.condition == pytest.approx(1e4, rel=1e-9)


def test_condition_does_not_depend_on_dof_units():
    # rotation columns per step: a rad -> deg change of unit (step and slope rescaled) leaves
    # the per-step condition unchanged, while the raw cond(S) changes
    rng = np.random.default_rng(7)
    S = full_rank_S(rng, 4, 3)
    steps = np.array([4e-3, 4e-3, np.radians(1.0)])
    c = np.pi / 180.0
    J1, r1 = pseudo_inverse(S, column_scale=steps)
    J2, r2 = pseudo_inverse(S * [1, 1, c], column_scale=steps * [1, 1, 1 / c])
    assert r1.condition == pytest.approx(r2.condition, rel=1e-12)
    np.testing.assert_allclose(J2, J1 / np.array([1, 1, c])[:, None], rtol=1e-12)
    assert np.linalg.cond(S) != pytest.approx(np.linalg.cond(S * [1, 1, c]), rel=1e-3)


# --- pseudo-inverse ---------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(6, 3), (3, 3), (2, 4), (1, 6), (9, 6)])
def test_pseudo_inverse_matches_numpy_pinv(shape):
    rng = np.random.default_rng(sum(shape))
    S = full_rank_S(rng, *shape)
    J, rep = pseudo_inverse(S)
    np.testing.assert_allclose(J, np.linalg.pinv(S), rtol=0, atol=1e-13 * np.abs(J).max())
    m, k = shape
    np.testing.assert_allclose(rep.singular_values, np.linalg.svd(S, compute_uv=False),
                               rtol=1e-13)
    assert rep.rank == min(m, k) == np.linalg.matrix_rank(S)
    assert rep.null_space.shape == (k, k - rep.rank)
    np.testing.assert_allclose(rep.null_space.T @ rep.null_space, np.eye(k - rep.rank),
                               atol=1e-13)
    np.testing.assert_allclose(S @ rep.null_space, 0.0, atol=1e-13)
    if m >= k:
        assert rep.condition == pytest.approx(np.linalg.cond(S), rel=1e-12)
    else:
        assert rep.condition == np.inf


def test_column_scale_keeps_moore_penrose_at_full_rank():
    rng = np.random.default_rng(8)
    S = full_rank_S(rng, 5, 3)
    d = np.array([1e-3, 2.0, 0.03])
    J, rep = pseudo_inverse(S, column_scale=d)
    np.testing.assert_allclose(J, np.linalg.pinv(S), rtol=1e-12)
    assert rep.condition == pytest.approx(np.linalg.cond(S * d), rel=1e-12)
    np.testing.assert_array_equal(rep.column_scale, d)


def test_truncation_by_rcond():
    U = np.linalg.qr(np.random.default_rng(9).normal(size=(4, 2)))[0]
    S = U @ np.diag([1.0, 1e-8])
    J, rep = pseudo_inverse(S, rcond=1e-6)
    assert rep.rank == 1 and rep.condition == np.inf
    np.testing.assert_allclose(J, np.linalg.pinv(S, rtol=1e-6), atol=1e-14)
    J, rep = pseudo_inverse(S, rcond=0)
    assert rep.rank == 2 and rep.condition == pytest.approx(1e8, rel=1e-6)
    np.testing.assert_allclose(J, np.linalg.pinv(S, rtol=0), rtol=1e-6)
    assert pseudo_inverse(np.zeros((3, 2)), rcond=0)[1].rank == 0


# NIST StRD Longley (1967): y = TOTAL employment; x1..x6 = GNP deflator, GNP, unemployed,
# armed forces, population, year. Certified values from NIST's Statistical Reference Datasets.
LONGLEY = np.array([
    [60323, 83.0, 234289, 2356, 1590, 107608, 1947],
    [61122, 88.5, 259426, 2325, 1456, 108632, 1948],
    [60171, 88.2, 258054, 3682, 1616, 109773, 1949],
    [61187, 89.5, 284599, 3351, 1650, 110929, 1950],
    [63221, 96.2, 328975, 2099, 3099, 112075, 1951],
    [63639, 98.1, 346999, 1932, 3594, 113270, 1952],
    [64989, 99.0, 365385, 1870, 3547, 115094, 1953],
    [63761, 100.0, 363112, 3578, 3350, 116219, 1954],
    [66019, 101.2, 397469, 2904, 3048, 117388, 1955],
    [67857, 104.6, 419180, 2822, 2857, 118734, 1956],
    [68169, 108.4, 442769, 2936, 2798, 120445, 1957],
    [66513, 110.8, 444546, 4681, 2637, 121950, 1958],
    [68655, 112.6, 482704, 3813, 2552, 123366, 1959],
    [69564, 114.2, 502601, 3931, 2514, 125368, 1960],
    [69331, 115.7, 518173, 4806, 2572, 127852, 1961],
    [70551, 116.9, 554894, 4007, 2827, 130081, 1962],
])
LONGLEY_CERTIFIED = np.array([
    -3482258.63459582, 15.0618722713733, -0.358191792925910e-01, -2.02022980381683,
    -1.03322686717359, -0.511041056535807e-01, 1829.15146461355,
])


@pytest.mark.parametrize("equilibrate", [False, True])
def test_longley_certified_coefficients(equilibrate):
    y = LONGLEY[:, 0]
    X = np.column_stack([np.ones(16), LONGLEY[:, 1:]])
    scale = 1.0 / np.linalg.norm(X, axis=0) if equilibrate else None
    J, rep = pseudo_inverse(X, rcond=0, column_scale=scale)
    b = J @ y
    assert np.max(np.abs(b - LONGLEY_CERTIFIED) / np.abs(LONGLEY_CERTIFIED)) <= 1e-8
    assert rep.rank == 7
    # raw design cond ~4.9e9; with unit-norm columns only ~4.3e4 (the rest was units)
    expected = np.linalg.cond(X * (1.0 if scale is None else scale))
    assert rep.condition == pytest.approx(expected, rel=1e-6)
    assert (4e4 < rep.condition < 5e4) if equilibrate else (4e9 < rep.condition < 6e9)


# --- bad input --------------------------------------------------------------------------------


def _measure(offset):
    return np.array([offset[0], offset[1] + offset[2], offset[3]])


@pytest.mark.parametrize("dofs, match", [
    (("q",), "unknown DOF 'q'; valid choices: .*rx"),
    (("y", "x"), "order x, y, z, rx, ry, rz; expected \\('x', 'y'\\)"),
    (("x", "x"), "distinct"),
    ((), "no DOFs"),
])
def test_bad_dofs(dofs, match):
    with pytest.raises(TrainingError, match=match):
        train_point(_measure, dofs, STEPS)


@pytest.mark.parametrize("steps, match", [
    ({"x": 0.0}, "step for DOF 'x' must be finite and > 0"),
    ({"x": -1e-3}, "step for DOF 'x'"),
    ({"x": np.nan}, "step for DOF 'x'"),
    ({"y": 1e-3}, "no elemental step given for DOF 'x'"),
    ({"x": 1e-3, "X": 1e-3}, "unknown DOF in steps 'X'"),
])
def test_bad_steps(steps, match):
    with pytest.raises(TrainingError, match=match):
        train_point(_measure, ("x",), steps)


@pytest.mark.parametrize("pattern", [(), (0.0, 1.0), (1.0, 1.0), (np.inf,)])
def test_bad_pattern(pattern):
    with pytest.raises(TrainingError, match="pattern"):
        train_point(_measure, ("x",), STEPS, pattern=pattern)


def test_failed_move_is_dropped_when_the_rest_determine_the_dof():
    # the y+ move fails: y is fitted from the nominal and y- (a linear sensor: exactly)
    def measure(offset):
        return np.full(3, np.nan) if offset[1] > 0 else _measure(offset)

    tr = train_point(measure, ("x", "y"), STEPS)
    np.testing.assert_allclose(tr.S, [[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]], atol=1e-12)
    assert tr.dropped == (4,)  # nominal, x-, x+, y-, y+
    assert tr.dropped_reasons[0].startswith("feature not found at DOF 'y' offset [0, 0.004, 0, 0, 0, 0]")
    assert tr.steps[1] == STEPS["y"] and tr.summary("P1").endswith("1 sample(s) dropped")
    # the samples keep the failed one: retraining from them reproduces the training
    again = train_from_samples(tr.samples.offsets, tr.samples.values, tr.dofs)
    np.testing.assert_array_equal(again.J, tr.J)
    assert again.dropped == tr.dropped


def test_dof_left_without_samples_is_named_with_the_reasons():
    offsets = training_offsets(("x", "y", "z"), STEPS)
    values = np.array([_measure(o) for o in offsets])
    values[[3, 4]] = np.nan  # both y moves
    reasons = [""] * len(offsets)
    reasons[3] = "fit residual 0.12 mm above max_rms 0.1 mm"
    with pytest.raises(TrainingError, match=r"no usable sample left for DOF\(s\) 'y': feature not "
                       r"found at DOF 'y' offset \[0, -0\.004, 0, 0, 0, 0\] \(m, rad\): fit residual "
                       r"0\.12 mm above max_rms 0\.1 mm; .* offset \[0, 0\.004, .*non-finite values"):
        train_from_samples(offsets, values, ("x", "y", "z"), reasons=reasons)
    values[[3, 4]] = [_measure(o) for o in offsets[[3, 4]]]
    values[0] = np.nan
    with pytest.raises(TrainingError, match=r"feature not found at the nominal .*the nominal sample is "
                       r"needed"):
        train_from_samples(offsets, values, ("x", "y", "z"))


def test_measure_returning_wrong_shape():
    def measure(offset):
        return np.zeros(4 if offset[2] else 3)

    with pytest.raises(TrainingError, match=r"returned shape \(4,\); expected \(3,\)"):
        train_point(measure, ("x", "z"), STEPS)
    with pytest.raises(TrainingError, match="returned shape"):
        train_point(lambda o: 1.0, ("x",), STEPS)


def test_bad_samples():
    offsets = training_offsets(("x",), STEPS)
    values = np.zeros((3, 2))
    with pytest.raises(TrainingError, match=r"offsets must have shape \(n, 6\)"):
        train_from_samples(offsets[:, :5], values, ("x",))
    with pytest.raises(TrainingError, match=r"values must have shape \(3, m\)"):
        train_from_samples(offsets, values[:2], ("x",))
    two = offsets.copy()
    two[1, 2] = 1e-3
    with pytest.raises(TrainingError, match="sample 1 .* not a move along one trained DOF"):
        train_from_samples(two, values, ("x",))
    with pytest.raises(TrainingError, match="exactly one nominal"):
        train_from_samples(offsets[1:], values[1:], ("x",))
    with pytest.raises(TrainingError, match="no training sample moves DOF 'y'"):
        train_from_samples(offsets, values, ("x", "y"))
    with pytest.raises(TrainingError, match="feature not found at the nominal"):
        train_from_samples(offsets, np.array([[np.nan, 0], [0, 0], [0, 0]]), ("x",))


def test_bad_pseudo_inverse_input():
    with pytest.raises(TrainingError, match="2-D"):
        pseudo_inverse(np.ones(3))
    with pytest.raises(TrainingError, match="non-finite"):
        pseudo_inverse(np.array([[np.nan, 1.0]]))
    with pytest.raises(TrainingError, match="rcond"):
        pseudo_inverse(np.eye(2), rcond=-1.0)
    with pytest.raises(TrainingError, match="column_scale"):
        pseudo_inverse(np.eye(2), column_scale=[1.0, 0.0])
    with pytest.raises(TrainingError, match="2 DOF names for 3 columns"):
        pseudo_inverse(np.zeros((2, 3)))[1].null_dofs(("x", "y"))


def test_result_is_frozen():
    tr = train_point(_measure, ("x", "y"), STEPS)
    with pytest.raises(dataclasses.FrozenInstanceError):
        tr.rank = 0
    with pytest.raises(ValueError, match="read-only"):
        tr.S[0, 0] = 1.0
