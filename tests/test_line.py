"""Lines (issue 18): the line file, the carried shape, a downstream station's estimate."""

from __future__ import annotations

import numpy as np
import pytest

from estimation import estimate
from estimation.bound import dense_information
from estimation.line import LineSettings, RefindSet, estimate_station
from estimation.line_shape import carry_shape
from estimation.model import pose_correction_jacobian
from estimation.synthetic import make_layout, sample
from pathcorr.errors import CellError
from pathcorr.line.loader import default_line_path, load_line


@pytest.fixture(scope="module")
def measured():
    """A synthetic measurement estimate (30 points, three features) and its dense covariance."""
    problem, _ = sample(np.random.default_rng(3), make_layout(30))
    est = estimate(problem)
    info, _ = dense_information(problem, est.linearisation_point)
    return est, np.linalg.inv(info)


def _refinds(est, idx, axes, noise=1e-4) -> RefindSet:
    p = est.problem
    axes = np.asarray(axes, dtype=float)
    full = np.zeros((len(idx), 3, 3))
    n_rows = np.array([a.shape[0] for a in axes]) if axes.ndim == 3 else np.ones(len(idx), int)
    for j, a in enumerate(axes):
        a = np.atleast_2d(a)
        full[j, :a.shape[0]] = a
        n_rows[j] = a.shape[0]
    return RefindSet(tuple(f"R{j}" for j in range(len(idx))), p.feature[idx], p.arclength[idx],
                     p.p_wobj[idx], full, n_rows, np.full(len(idx), noise))


def test_default_line_loads():
    line = load_line()
    assert [s.name for s in line.stations] == ["framing", "respot", "sealing"]
    assert line.stations[0].measures and not line.stations[0].refinds
    assert [r.kind for r in line.station("respot").refinds] == ["touch"] * 6
    assert line.station("respot").refinds[0].noise == pytest.approx(1e-4)
    assert line.accumulated_deformation(2)[0] == pytest.approx(np.hypot(5e-5, 5e-5))


def test_line_errors_name_file_and_field(tmp_path):
    text = default_line_path().read_text().replace('robot = "inspect1"', 'robot = "weld1"', 1)
    bad = tmp_path / "bad.toml"
    bad.write_text(text)
    with pytest.raises(CellError, match=r"bad.toml: stations\[2\].refind\[0\].robot: expected one of"):
        load_line(bad)
    bad.write_text(default_line_path().read_text().replace("noise_mm = 0.1", "noise = 0.1", 1))
    with pytest.raises(CellError, match=r"stations\[1\].refind\[0\].noise: unknown key"):
        load_line(bad)


def test_carried_columns_equal_the_dense_covariance(measured):
    est, full = measured
    shape = carry_shape(est, np.zeros(6), 0.1)
    cols = np.array([0, 7, 16, 29])
    got = shape.columns(cols)
    for b_i, b in enumerate(cols):
        ref = np.stack([full[6 + 6 * k:12 + 6 * k, 6 + 6 * b:12 + 6 * b]
                        for k in range(est.problem.n_points)])
        assert np.abs(got[:, b_i] - ref).max() < 1e-4 * np.abs(ref).max()
    q = shape.points(est.problem.feature, est.problem.arclength)
    both = shape.cross(q, q)
    assert np.allclose(np.stack([both[i, i] for i in range(len(cols))]), shape.marginal(q)[:len(cols)],
                       rtol=1e-10, atol=1e-18)


def test_station_pose_equals_a_dense_solve(measured):
    """The station's pose and its covariance against a dense Gaussian solve built from the
    measurement's dense covariance (re-finds at correction points, no deformation)."""
    est, full = measured
    shape = carry_shape(est, np.zeros(6), 0.1)
    idx = np.array([0, 9, 12, 21, 25, 29])
    axes = [np.eye(3)[:2]] * 6
    rs = _refinds(est, idx, axes)
    rng = np.random.default_rng(1)
    sigma = np.array([1e-3] * 3 + [3e-3] * 3)
    from estimation.model import pose_correction
    theta_true = sigma * rng.standard_normal(6)
    true = pose_correction(theta_true, est.problem.p_wobj[idx])[:, :3] + est.deviations[idx, :3]
    z = np.full((6, 3), np.nan)
    z[:, :2] = true[:, :2] + 1e-4 * rng.standard_normal((6, 2))
    st = estimate_station(shape, rs, z, sigma)
    assert st.status == ("ok",) * 6
    # dense: x = [theta, u (translations at idx)]
    mu = est.deviations[idx, :3].reshape(-1)
    S = np.block([[full[6 + 6 * a:9 + 6 * a, 6 + 6 * b:9 + 6 * b] for b in idx] for a in idx])
    C = pose_correction_jacobian(st.theta, est.problem.p_wobj[idx])[:, :3, :]
    H = np.zeros((12, 6 + 18))
    for j in range(6):
        H[2 * j:2 * j + 2, :6] = axes[j] @ C[j]
        H[2 * j:2 * j + 2, 6 + 3 * j:9 + 3 * j] = axes[j]
    c = pose_correction(st.theta, est.problem.p_wobj[idx])[:, :3]
    offset = np.concatenate([axes[j] @ (c[j] - C[j] @ st.theta) for j in range(6)])
    info = np.zeros((24, 24))
    info[:6, :6] = np.diag(sigma**-2)
    info[6:, 6:] = np.linalg.inv(S)
    eta = np.zeros(24)
    eta[6:] = np.linalg.solve(S, mu)
    info += H.T @ H / 1e-8
    eta += H.T @ (z[:, :2].reshape(-1) - offset) / 1e-8
    cov = np.linalg.inv(info)
    assert np.allclose(st.T_cov, cov[:6, :6], rtol=1e-3, atol=1e-3 * np.abs(cov[:6, :6]).max())
    assert np.allclose(st.theta, np.linalg.solve(info, eta)[:6], atol=1e-3 * np.sqrt(cov[0, 0]))
    assert st.status == ("ok",) * 6 and st.unobservable == ("z",)  # x, y rows only: z from the prior


def test_parallel_searches_name_the_unseen_dofs(measured):
    est, _ = measured
    shape = carry_shape(est, np.zeros(6), 0.1)
    p = est.problem.p_wobj
    # three searches along one direction at points spread over the work object
    idx = np.array([0, 12, 25])
    n = np.cross(p[12] - p[0], p[25] - p[0])
    n /= np.linalg.norm(n)
    rs = _refinds(est, idx, [n[None, :]] * 3)
    z = np.full((3, 3), np.nan)
    z[:, 0] = 0.0
    sigma = np.array([1e-3] * 3 + [3e-3] * 3)
    st = estimate_station(shape, rs, z, sigma)
    assert len(st.unobservable) >= 3 and st.reason and not st.stopped
    assert np.sum(st.information < 1.0) == 3  # exactly the three unseen directions
    stop = estimate_station(shape, rs, z, sigma, LineSettings(stop_on_unobservable=True))
    assert stop.stopped and "cannot see" in stop.reason
    # the unseen DOFs keep the fixture prior's sigma: no information, no false confidence
    V = np.linalg.eigh(np.diag(sigma) @ np.linalg.inv(st.T_cov) @ np.diag(sigma))[0]
    assert np.sum(V < 1.1) == 3


def test_failed_and_outlying_refinds_are_flagged(measured):
    est, _ = measured
    shape = carry_shape(est, np.zeros(6), 0.1)
    idx = np.array([0, 5, 9, 12, 18, 21, 25, 29])
    rs = _refinds(est, idx, [np.eye(3)] * 8, noise=5e-5)
    truth = np.zeros(6)
    z = np.tile(est.deviations[idx, :3], 1) + 5e-5 * np.random.default_rng(0).standard_normal((8, 3))
    z[2] = np.nan
    z[5, 1] += 4e-3
    sigma = np.array([1e-3] * 3 + [3e-3] * 3)
    st = estimate_station(shape, rs, z, sigma)
    assert st.status[2] == "failed" and st.status[5] == "outlier"
    assert [s for s in st.status if s != "ok"] == ["failed", "outlier"]
    assert np.all(np.abs(st.theta - truth) < 4 * np.sqrt(np.diag(st.T_cov)))
    assert np.isnan(st.predictive_norm[[2, 5]]).all() and np.all(st.detectable[[0, 1, 3]] < 4e-3)


def test_every_refind_failed_leaves_the_fixture_prior(measured):
    est, _ = measured
    shape = carry_shape(est, np.zeros(6), 0.1)
    rs = _refinds(est, np.array([0, 12]), [np.eye(3)[:1], np.eye(3)[2:3]])
    sigma = np.array([1e-3] * 3 + [3e-3] * 3)
    st = estimate_station(shape, rs, np.full((2, 3), np.nan), sigma)
    assert st.status == ("failed", "failed") and st.unobservable == ("x", "y", "z", "rx", "ry", "rz")
    assert np.allclose(st.T_cov, np.diag(sigma**2)) and np.allclose(st.theta, 0.0)
    # the corrections fall back to the carried shape with the whole fixture uncertainty
    assert np.all(np.sqrt(st.cov[:, 0, 0]) >= 0.99 * sigma[0])


def test_line_file_names_its_cell_by_path(tmp_path):
    from pathcorr.cell.loader import default_cell_path

    text = default_line_path().read_text().replace('cell = "default"', f'cell = "{default_cell_path()}"')
    (tmp_path / "l.toml").write_text(text)
    assert load_line(tmp_path / "l.toml").cell.name == "biw-side-panel"
    (tmp_path / "m.toml").write_text(text.replace(str(default_cell_path()), "nowhere.toml"))
    with pytest.raises(CellError, match=r"m.toml: line.cell: expected a cell file"):
        load_line(tmp_path / "m.toml")
