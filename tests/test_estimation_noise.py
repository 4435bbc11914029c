"""Measurement covariance against sampling the error sources; predicted sigma by hand."""

import numpy as np
import pytest

from estimation import measurement_covariance, predicted_sigma
from pathcorr.errors import EstimationError

DOFS = np.array([1, 2, 3])  # y, z, rx trained


def test_covariance_equals_sampled_error_sources():
    rng = np.random.default_rng(0)
    J = rng.normal(scale=1e-2, size=(3, 4))  # 4 sensor values -> (y, z, rx)
    sigma_s = np.array([2e-3, 1e-3, 3e-3, 5e-4])
    repeatability, speed, jitter = 3e-5, 0.5, 1e-4
    direction = np.array([0.8, 0.6, 0.0])  # mostly along the untrained x
    cov = measurement_covariance(J, sigma_s, repeatability, speed, jitter, direction, DOFS)

    n = 400_000
    sensor = rng.standard_normal((n, 4)) * sigma_s
    robot = rng.standard_normal((n, 3)) * repeatability
    timing = (speed * rng.standard_normal(n) * jitter)[:, None] * direction
    error = np.zeros((n, 6))
    error[:, DOFS] = sensor @ J.T
    error[:, 1:3] += (robot + timing)[:, 1:3]  # only the trained translations see the pose
    np.testing.assert_allclose(cov, np.cov(error.T), rtol=0.02, atol=1e-3 * np.abs(cov).max())
    assert np.all(cov[[0, 4, 5]] == 0.0) and np.all(cov[:, [0, 4, 5]] == 0.0)


def test_motion_along_an_untrained_axis_adds_nothing_and_matrix_sigma_is_accepted():
    J = np.eye(3)
    base = measurement_covariance(J, np.full(3, 1e-4), 0.0, 0.0, 0.0, np.array([1.0, 0, 0]), DOFS)
    moving = measurement_covariance(J, np.diag(np.full(3, 1e-8)), 0.0, 1.0, 1e-3,
                                    np.array([1.0, 0, 0]), DOFS)
    np.testing.assert_allclose(moving, base, atol=1e-20)
    along_y = measurement_covariance(J, np.full(3, 1e-4), 0.0, 1.0, 1e-3,
                                     np.array([0.0, 1.0, 0]), DOFS)
    assert along_y[1, 1] == pytest.approx(1e-8 + 1e-6)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"dof_idx": np.array([1, 1, 2])}, "dof_idx must be"),
    ({"sigma_s": np.ones(4)}, r"sigma_s must be \(3,\) 1-sigmas or an \(3, 3\) covariance"),
    ({"direction": np.array([1.0, 1.0, 0.0])}, "direction must be a"),
    ({"jitter": -1.0}, "jitter must be finite and >= 0"),
])
def test_bad_arguments_are_named(kwargs, match):
    args = {"J": np.eye(3), "sigma_s": np.ones(3), "repeatability": 0.0, "speed": 0.0,
            "jitter": 0.0, "direction": np.array([1.0, 0, 0]), "dof_idx": DOFS} | kwargs
    with pytest.raises(EstimationError, match=match):
        measurement_covariance(**args)


def test_predicted_sigma_is_rms_translation_plus_robot():
    cov = np.zeros((2, 6, 6))
    cov[0, :3, :3] = np.diag([1e-8, 4e-8, 9e-8])
    cov[0, 3:, 3:] = np.eye(3)  # rotations do not enter
    sigma = predicted_sigma(cov, 2e-4)
    np.testing.assert_allclose(sigma, [np.sqrt(14e-8 / 3 + 4e-8), 2e-4])
    with pytest.raises(EstimationError, match=r"cov must be \(\.\.\., 6, 6\)"):
        predicted_sigma(np.zeros((3, 3)), 0.0)
