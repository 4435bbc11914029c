"""Per-point corrections (paper eq. 6-8), against a linear sensor with a known feature shift."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pathcorr.correction.pointwise import CorrectionModel, apply, correct, correct_batch
from pathcorr.correction.training import train_point
from pathcorr.errors import EstimationError
from pathcorr.geometry import DOF_NAMES, dof_indices

STEPS = dict.fromkeys(("x", "y", "z"), 4e-3) | dict.fromkeys(("rx", "ry", "rz"), 0.0175)
DOFS = ("y", "z", "rx")


def sensor(rng, m, blind=()):
    """A linear sensor s(offset, delta) = s0 + S (offset - delta), blind to ``blind`` DOFs."""
    s0 = rng.normal(scale=0.05, size=m)
    S = rng.normal(size=(m, 6))
    S[:, dof_indices(blind)] = 0.0

    def measure(offset, delta=None):
        return s0 + S @ (offset if delta is None else offset - delta)

    return measure


def trained(rng, m=4, dofs=DOFS, blind=None):
    """(measure, training) with the sensor blind to every untrained DOF unless told."""
    blind = tuple(d for d in DOF_NAMES if d not in dofs) if blind is None else blind
    measure = sensor(rng, m, blind)
    return measure, train_point(measure, dofs, STEPS)


finite = st.floats(-5e-3, 5e-3)
six = st.lists(finite, min_size=6, max_size=6).map(np.array)


@settings(max_examples=40, deadline=None)
@given(delta=six, offset=six, seed=st.integers(0, 2**16))
def test_sign_check_returns_feature_shift(delta, offset, seed):
    # feature displaced by delta, robot at x0 + offset: dx = delta in the trained DOFs, 0 else
    measure, tr = trained(np.random.default_rng(seed))
    dx = correct(tr, measure(offset, delta), offset)
    mask = np.isin(DOF_NAMES, DOFS)
    np.testing.assert_allclose(dx[mask], delta[mask], rtol=0, atol=1e-12)
    assert np.all(dx[~mask] == 0.0)


def test_eq7_without_compensation():
    rng = np.random.default_rng(1)
    measure, tr = trained(rng)
    delta, offset = rng.normal(scale=1e-3, size=(2, 6))
    mask = np.isin(DOF_NAMES, DOFS)
    # robot exactly at the nominal pose: eq. 7 is exact
    np.testing.assert_allclose(correct(tr, measure(np.zeros(6), delta))[mask], delta[mask],
                               atol=1e-12)
    # approximate positioning left uncompensated: off by the robot's own trained displacement
    dx = correct(tr, measure(offset, delta))
    np.testing.assert_allclose(dx[mask], (delta - offset)[mask], atol=1e-12)


def test_untrained_offset_never_leaks():
    rng = np.random.default_rng(2)
    measure, tr = trained(rng)
    s = measure(np.zeros(6), rng.normal(scale=1e-3, size=6))
    base = rng.normal(scale=1e-3, size=6)
    dx = correct(tr, s, base)
    for d in ("x", "ry", "rz"):
        moved = base.copy()
        moved[DOF_NAMES.index(d)] += 0.2
        np.testing.assert_array_equal(correct(tr, s, moved), dx)
        inf = base.copy()
        inf[DOF_NAMES.index(d)] = np.inf
        np.testing.assert_array_equal(correct(tr, s, inf), dx)


def test_sensor_seeing_untrained_dof_is_blind_to_robot_offset_there():
    # a sensor that sees x (untrained): the robot's x displacement at the trigger changes s,
    # so it changes the correction, but only through J (s0 - s), never through P
    rng = np.random.default_rng(3)
    measure, tr = trained(rng, blind=())
    offset = np.zeros(6)
    offset[0] = 1e-3
    s = measure(offset)
    np.testing.assert_array_equal(correct(tr, s, offset), correct(tr, s, np.zeros(6)))


def test_unobservable_dof_gets_no_correction_and_no_leak():
    # straight edge along x: x trained but unseen; y, z still corrected
    rng = np.random.default_rng(4)
    dofs = ("x", "y", "z")
    measure, tr = trained(rng, dofs=dofs, blind=("x", "rx", "ry", "rz"))
    assert tr.unobservable == ("x",)
    delta, offset = rng.normal(scale=1e-3, size=(2, 6))
    dx = correct(tr, measure(offset, delta), offset)
    np.testing.assert_allclose(dx[1:3], delta[1:3], atol=1e-12)
    assert abs(dx[0]) < 1e-15  # the feature's x is unknown: no correction, no robot x leaked
    assert np.all(dx[3:] == 0.0)


def test_batch_equals_per_point_and_formula():
    rng = np.random.default_rng(5)
    kinds = [(4, DOFS), (2, ("y", "z")), (6, DOF_NAMES), (3, ("x", "rz"))]
    points = [trained(rng, m, dofs) for m, dofs in kinds * 3]
    trainings = [tr for _, tr in points]
    deltas, offsets = rng.normal(scale=1e-3, size=(2, len(points), 6))
    m_max = 6
    s_meas = np.full((len(points), m_max), np.nan)  # padding entries stay NaN: ignored
    for i, (measure, _) in enumerate(points):
        s = measure(offsets[i], deltas[i])
        s_meas[i, : len(s)] = s
    dx = correct_batch(trainings, s_meas, offsets)
    for i, tr in enumerate(trainings):
        m = len(tr.s0)
        np.testing.assert_allclose(dx[i], correct(tr, s_meas[i, :m], offsets[i]), rtol=1e-14,
                                   atol=1e-18)
        # independent: the paper's eq. 8 written out with the selection of trained DOFs
        E = np.eye(6)[:, dof_indices(tr.dofs)]
        expected = E @ (tr.J @ (tr.s0 - s_meas[i, :m]) + E.T @ offsets[i])
        np.testing.assert_allclose(dx[i], expected, atol=1e-15)
        np.testing.assert_allclose(dx[i], E @ E.T @ deltas[i], atol=1e-12)
    model = CorrectionModel.from_trainings(trainings)
    np.testing.assert_array_equal(apply(model, s_meas, offsets), dx)
    np.testing.assert_array_equal(correct_batch(model, s_meas, offsets), dx)
    assert model.n_points == len(points) and model.J.shape == (len(points), 6, m_max)


def test_non_finite_features_give_nan_rows_only_there():
    rng = np.random.default_rng(6)
    trainings = [trained(rng)[1] for _ in range(4)]
    s_meas = np.array([tr.s0 + 1e-4 for tr in trainings])
    offsets = rng.normal(scale=1e-3, size=(4, 6))
    good = correct_batch(trainings, s_meas, offsets)
    s_meas[1, 2] = np.nan
    s_meas[3, 0] = np.inf
    offsets[2, DOF_NAMES.index("z")] = np.nan  # a trained DOF's robot offset unknown
    dx = correct_batch(trainings, s_meas, offsets)
    assert np.all(np.isnan(dx[1:])) and np.all(np.isfinite(dx[0]))
    np.testing.assert_array_equal(dx[0], good[0])
    assert np.all(np.isnan(correct(trainings[0], np.full(4, np.nan))))


def test_bad_shapes():
    rng = np.random.default_rng(7)
    _, tr = trained(rng)
    with pytest.raises(EstimationError, match=r"s has shape \(3,\); expected \(4,\)"):
        correct(tr, np.zeros(3))
    with pytest.raises(EstimationError, match=r"robot_offset has shape \(3,\); expected \(6,\)"):
        correct(tr, tr.s0, np.zeros(3))
    with pytest.raises(EstimationError, match=r"s_meas has shape \(1, 4\); expected \(2, 4\)"):
        correct_batch([tr, tr], np.zeros((1, 4)))
    with pytest.raises(EstimationError, match=r"robot_offsets has shape \(2, 5\)"):
        correct_batch([tr, tr], np.zeros((2, 4)), np.zeros((2, 5)))
    with pytest.raises(EstimationError, match="at least one"):
        CorrectionModel.from_trainings([])
    with pytest.raises(EstimationError, match=r"J must have shape \(N, 6, m\)"):
        CorrectionModel(J=np.zeros((2, 5, 3)), P=np.zeros((2, 6, 6)), s0=np.zeros((2, 3)),
                        dof_mask=np.ones((2, 6)), value_mask=np.ones((2, 3)))
    with pytest.raises(EstimationError, match=r"s0 has shape \(2, 2\); expected \(2, 3\)"):
        CorrectionModel(J=np.zeros((2, 6, 3)), P=np.zeros((2, 6, 6)), s0=np.zeros((2, 2)),
                        dof_mask=np.ones((2, 6)), value_mask=np.ones((2, 3)))
