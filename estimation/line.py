"""A downstream station's estimate: its pose from a few re-finds against the carried shape (GTSAM).

The work object was measured at the measurement station (its joint estimate, carried as
:class:`estimation.line_shape.CarriedShape`); at a downstream station it is clamped again
with an unknown pose correction ``theta`` (prior: the fixture's ``placement_sigma``,
independent of the measurement station's pose). A re-find ``j`` measures the translation of
the correction at its feature point ``p_j`` along its rows ``a`` (work-object axes):

    z_j = A_j [ R p_j + t - p_j + u_j ] + n_j,   n_j ~ N(0, noise_j^2 I)

(a touch search along its direction: 1 row; a laser feature across the seam and along the
surface normal: 2; a 3-D point: 3), with ``u_j`` the translation of the carried shape ``g``
at ``p_j``: ``u ~ N(mu, S_uu)`` jointly over the re-finds (the carried marginal, the shape
change included). GTSAM eliminates the linear graph on ``(theta, u)``: the fixture prior,
the carried prior on ``u`` (one dense factor) and the re-find rows linearised at the
iterate (Gauss-Newton until the linearisation error at the new iterate is below ``tol``
whitened sigmas); the joint
covariance of ``(theta, u)`` is ``R^-1 R^-T`` of the Bayes net. Every other point ``q`` is
the Gaussian conditional of the carried shape given ``u``:

    y_q = c(theta, p_q) + mu_q + A_q (u - mu) + w_q,   A_q = S_qu S_uu^-1,
    cov(w_q) = S_qq - A_q S_uq,   cov(y_q) = [C_q, A_q] P [C_q, A_q]^T + cov(w_q)

**Failures and outliers.** A re-find without a value (NaN) has no rows. Each used re-find's
leave-one-out norm ``sqrt(r^T (I - M)^-1 r)`` (``M = H P H^T`` its whitened hat block) is
chi-distributed with its rows; the worst one beyond ``outlier_threshold`` is dropped and
the station solved again, one at a time. ``detectable`` is the smallest gross error (m,
along the re-find's first row) that this test flags: with no redundancy it is of the order of
the fixture's sigma, and the station says so.

**Observability.** The re-finds' information on ``theta`` (rows whitened by their noise and
the carried shape's uncertainty, ``u`` integrated out), in units of the fixture prior
(``D I D``, ``D = diag(placement_sigma)``): directions with an eigenvalue below
``unseen_information`` (1: the re-finds know less than the fixture) are unseen, and the DOFs
with a share in them (:func:`pathcorr.correction.observability.named`) are named in
``unobservable``. They are taken from the fixture prior with its sigma (they are in the
estimate as the prior left them), or the station stops (``stopped``), per the line file.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from pathcorr.correction.observability import named
from pathcorr.errors import EstimationError
from pathcorr.geometry import DOF_NAMES

from .line_shape import CarriedShape, ShapePoints
from .model import pose_correction, pose_correction_jacobian

X, U = 0, 1
"""GTSAM keys: the station's pose correction ``theta`` (6), the carried translations ``u`` (3m)."""


@dataclass(frozen=True)
class RefindSet:
    """A station's re-find measurements (m of them), work-object frame and axes, SI.

    Attributes:
        names: (m,) names.
        feature, arclength: (m,) feature index (the measurement problem's) and position (m).
        p_wobj: (m, 3) m, nominal feature points.
        axes: (m, 3, 3) measurement directions as rows; rows beyond ``n_rows[j]`` are unused.
        n_rows: (m,) rows of each (touch 1, laser 2, point 3).
        noise: (m,) m, 1-sigma of each row.
    """

    names: tuple[str, ...]
    feature: np.ndarray
    arclength: np.ndarray
    p_wobj: np.ndarray
    axes: np.ndarray
    n_rows: np.ndarray
    noise: np.ndarray

    def __post_init__(self) -> None:
        m = len(self.names)
        shapes = {"feature": (m,), "arclength": (m,), "p_wobj": (m, 3), "axes": (m, 3, 3),
                  "n_rows": (m,), "noise": (m,)}
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                got = np.shape(getattr(self, name))
                raise EstimationError(f"RefindSet.{name}: expected shape {shape}, got {got}")
        if np.any((self.n_rows < 1) | (self.n_rows > 3)) or np.any(self.noise <= 0):
            raise EstimationError("RefindSet: every re-find needs 1..3 rows and a positive noise")


@dataclass(frozen=True)
class LineSettings:
    """Settings of a station solve: GN tolerance (whitened sigmas), iterations, outlier test."""

    tol: float = 1e-3
    max_iterations: int = 10
    outlier_threshold: float = 5.0
    unseen_information: float = 1.0
    stop_on_unobservable: bool = False


@dataclass(frozen=True)
class StationEstimate:
    """A downstream station's estimate (work-object axes, m, rad).

    Attributes:
        theta: (6,) the station's pose correction ``[t, r]``; ``T_cov`` (6, 6) its covariance.
        status: (m,) per re-find ``"ok"``, ``"failed"`` (no value) or ``"outlier"`` (dropped).
        predictive_norm: (m,) leave-one-out norm of each re-find in the final solve (NaN when
            it was not used), ``detectable`` (m,) m the smallest gross error it would flag.
        unobservable: DOF names the used re-finds cannot see (taken from the fixture prior).
        information: (6,) eigenvalues of the re-finds' information, fixture-prior units.
        stopped: the station refuses (unobservable DOFs with ``stop_on_unobservable``);
            ``reason`` says why.
        corrections, cov: (N, 6), (N, 6, 6) at the measurement's correction points.
        outlier, problem: the measurement estimate's (what the planner reads as measured).
        iterations: GTSAM eliminations; ``solve_time`` s (all of :func:`estimate_station`).
    """

    theta: np.ndarray
    T_cov: np.ndarray
    status: tuple[str, ...]
    predictive_norm: np.ndarray
    detectable: np.ndarray
    unobservable: tuple[str, ...]
    information: np.ndarray
    stopped: bool
    reason: str
    corrections: np.ndarray
    cov: np.ndarray
    outlier: np.ndarray
    problem: object
    iterations: int
    solve_time: float
    _prior: StationPrior = field(repr=False)
    _used: np.ndarray = field(repr=False)
    _u: np.ndarray = field(repr=False)
    _mu: np.ndarray = field(repr=False)
    _S_uu_inv: np.ndarray = field(repr=False)
    _P: np.ndarray = field(repr=False)

    @property
    def shape(self) -> CarriedShape:
        """The carried shape this estimate was made from."""
        return self._prior.shape

    def predict(self, feature: np.ndarray, arclength: np.ndarray,
                p_wobj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Correction (Q, 6) and covariance (Q, 6, 6) at query points (feature (Q,) int,
        arclength (Q,) m, nominal ``p_wobj`` (Q, 3) m), as :meth:`estimation.Estimate.predict`."""
        prior = self._prior
        shape = prior.shape
        q = shape.points(feature, arclength)
        S_qJ = shape.cross(q, prior.points, prior.cache)[:, :, :, :3]
        return _conditional(shape.mean(q), shape.marginal(q), S_qJ, self._used,
                            np.atleast_2d(np.asarray(p_wobj, dtype=float)), self.theta, self._u, self._mu,
                            self._S_uu_inv, self._P)


def _conditional(m_q: np.ndarray, S_qq: np.ndarray, S_qJ: np.ndarray, used: np.ndarray,
                 p_wobj: np.ndarray, theta: np.ndarray, u: np.ndarray, mu: np.ndarray,
                 S_uu_inv: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and covariance of ``c(theta, p_q) + g_q`` given the station's posterior of (theta, u).

    ``m_q`` (Q, 6), ``S_qq`` (Q, 6, 6): the carried shape at the queries; ``S_qJ`` (Q, m, 6, 3)
    its cross covariance with the translations at all re-finds, of which ``used`` are in ``u``.
    """
    C = pose_correction_jacobian(theta, p_wobj)  # (Q, 6, 6)
    mean = pose_correction(theta, p_wobj) + m_q
    if u.size == 0:
        cov = C @ P[:6, :6] @ np.swapaxes(C, 1, 2) + S_qq
        return mean, 0.5 * (cov + np.swapaxes(cov, 1, 2))
    Q, k = len(m_q), 3 * used.size
    S_qu = np.swapaxes(S_qJ[:, used], 1, 2).reshape(Q * 6, k)  # rows (q, i), columns u
    A = S_qu @ S_uu_inv  # (6Q, 3m): each query row's gain on u
    mean = mean + (A @ (u - mu)).reshape(Q, 6)
    # [C, A] P [C, A]^T - A S_uq as one batched product [B P, -S_qu] [B, A]^T, B = [C, A]
    B = np.concatenate([C.reshape(Q * 6, 6), A], axis=1)  # (6Q, 6 + 3m)
    W = np.concatenate([B @ P, -S_qu], axis=1).reshape(Q, 6, -1)
    V = np.concatenate([B, A], axis=1).reshape(Q, 6, -1)
    cov = W @ np.swapaxes(V, 1, 2) + S_qq
    return mean, 0.5 * (cov + np.swapaxes(cov, 1, 2))


@dataclass(frozen=True)
class StationPrior:
    """What a station needs before its re-finds arrive (:func:`prepare_station`): the carried
    shape at the re-find points and at the measurement's correction points, their covariances."""

    shape: CarriedShape
    refinds: RefindSet
    points: ShapePoints
    cache: tuple
    mu: np.ndarray
    """(m, 3) m the carried translations at the re-finds."""
    S: np.ndarray
    """(m, m, 3, 3) their covariance."""
    m_q: np.ndarray
    S_qq: np.ndarray
    S_qJ: np.ndarray
    """At the correction points: mean (N, 6), cov (N, 6, 6), cross with the re-finds (N, m, 6, 3)."""
    prepare_time: float


def prepare_station(shape: CarriedShape, refinds: RefindSet) -> StationPrior:
    """Prepare a station's solve for one work object (once its measurement is done)."""
    start = time.perf_counter()
    points = shape.points(refinds.feature, refinds.arclength)
    cache = shape.neighbours(points)
    S = shape.cross(points, points, cache)[:, :, :3, :3]
    problem = shape.estimate.problem
    q = shape.points(problem.feature, problem.arclength)
    return StationPrior(shape, refinds, points, cache, shape.mean(points)[:, :3], S, shape.mean(q),
                        shape.marginal(q), shape.cross(q, points, cache)[:, :, :, :3],
                        time.perf_counter() - start)


def _points_of(refinds: RefindSet, used: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Re-finds at one feature point share its carried translation: the representative re-find
    (indices into ``refinds``) of each distinct point, and each used re-find's point (len(used),)."""
    keys = [(int(refinds.feature[j]), round(float(refinds.arclength[j]), 9)) for j in used]
    distinct = list(dict.fromkeys(keys))
    point_of = np.array([distinct.index(k) for k in keys], dtype=np.int64)
    reps = np.array([used[keys.index(k)] for k in distinct], dtype=np.int64)
    return reps, point_of


def _rows(refinds: RefindSet, used: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stacked rows of the used re-finds: owner (r,) (index into ``used``), its feature point
    (r,) (:func:`_points_of`), axis (r, 3), noise (r,)."""
    if used.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros(0)
    owner = np.concatenate([np.full(refinds.n_rows[j], k) for k, j in enumerate(used)])
    axis = np.concatenate([refinds.axes[j, :refinds.n_rows[j]] for j in used])
    noise = np.concatenate([np.full(refinds.n_rows[j], refinds.noise[j]) for j in used])
    return owner, _points_of(refinds, used)[1][owner], axis, noise


def _solve(refinds: RefindSet, z_rows: np.ndarray, used: np.ndarray, mu: np.ndarray, S_uu: np.ndarray,
           sigma: np.ndarray, settings: LineSettings) -> tuple:
    """Gauss-Newton with GTSAM on (theta, u): returns theta, u, P (joint cov), iterations, H (whitened)."""
    owner, point, axis, noise = _rows(refinds, used)
    m3 = mu.size
    theta = np.zeros(6)
    prior_model = gtsam.noiseModel.Unit.Create(6)
    if m3:
        L_inv = np.linalg.inv(np.linalg.cholesky(S_uu))
        carried = gtsam.JacobianFactor(U, L_inv, L_inv @ mu, gtsam.noiseModel.Unit.Create(m3))
    ordering = gtsam.Ordering()
    if m3:
        ordering.push_back(U)
    ordering.push_back(X)
    iterations = 0
    while True:
        iterations += 1
        p = refinds.p_wobj[used][owner] if owner.size else np.zeros((0, 3))
        C = pose_correction_jacobian(theta, p)[:, :3, :]  # (r, 3, 6)
        c = pose_correction(theta, p)[:, :3]
        H_x = np.einsum("ri,rij->rj", axis, C) / noise[:, None]  # (r, 6)
        H_u = np.zeros((owner.size, m3))
        for r in range(owner.size):
            H_u[r, 3 * point[r]:3 * point[r] + 3] = axis[r] / noise[r]
        b = (z_rows - np.einsum("ri,ri->r", axis, c) + np.einsum("ri,rij,j->r", axis, C, theta)) / noise
        graph = gtsam.GaussianFactorGraph()
        graph.add(gtsam.JacobianFactor(X, np.diag(1.0 / sigma), np.zeros(6), prior_model))
        if m3:
            graph.add(carried)
            graph.add(gtsam.JacobianFactor(X, H_x, U, H_u, b, gtsam.noiseModel.Unit.Create(owner.size)))
        bayes = graph.eliminateSequential(ordering)
        values = bayes.optimize()
        new_theta = values.at(X)
        u = values.at(U) if m3 else np.zeros(0)
        R, _ = bayes.matrix()  # columns in the ordering: u, then theta
        R_inv = np.linalg.inv(R)
        P_ordered = R_inv @ R_inv.T
        perm = np.r_[m3:m3 + 6, 0:m3]  # to (theta, u)
        P = P_ordered[np.ix_(perm, perm)]
        # linearisation error at the new iterate (whitened): below tol the linear model is exact
        # there to tol sigmas and the solve is done (covariances linearised at ``theta``)
        c_new = pose_correction(new_theta, p)[:, :3]
        mismatch = np.abs(np.einsum("ri,ri->r", axis, c_new - c)
                          - np.einsum("ri,rij,j->r", axis, C, new_theta - theta)) / noise
        if mismatch.max(initial=0.0) < settings.tol or iterations >= settings.max_iterations:
            H = np.hstack([H_x, H_u])
            return new_theta, u, P, iterations, (H, b, owner, axis, noise)
        theta = new_theta


def _loo(H: np.ndarray, b: np.ndarray, x: np.ndarray, P: np.ndarray, owner: np.ndarray,
         threshold: float, axis_noise: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Leave-one-out norm (count,) and smallest detectable error (count,) m of each used re-find."""
    norm, detect = np.full(count, np.nan), np.full(count, np.nan)
    r_all = b - H @ x
    for k in range(count):
        rows = np.flatnonzero(owner == k)
        Hk = H[rows]
        M = Hk @ P @ Hk.T
        I_M = np.eye(rows.size) - M
        norm[k] = float(np.sqrt(max(r_all[rows] @ np.linalg.solve(I_M, r_all[rows]), 0.0)))
        # an error e along the first row shows as e / noise in it: norm = |e| / noise * sqrt((I-M)_00)
        detect[k] = threshold * axis_noise[rows[0]] / np.sqrt(max(I_M[0, 0], 1e-30))
    return norm, detect


def _information(refinds: RefindSet, used: np.ndarray, theta: np.ndarray, S_uu: np.ndarray,
                 sigma: np.ndarray) -> np.ndarray:
    """The re-finds' information on theta (6, 6), u integrated out."""
    owner, point, axis, noise = _rows(refinds, used)
    if owner.size == 0:
        return np.zeros((6, 6))
    C = pose_correction_jacobian(theta, refinds.p_wobj[used][owner])[:, :3, :]
    H = np.einsum("ri,rij->rj", axis, C)
    E = np.zeros((owner.size, S_uu.shape[0]))
    for r in range(owner.size):
        E[r, 3 * point[r]:3 * point[r] + 3] = axis[r]
    R_eff = E @ S_uu @ E.T + np.diag(noise**2)
    return H.T @ np.linalg.solve(R_eff, H)


def pose_information(prior: StationPrior, used: np.ndarray, theta: np.ndarray | None = None) -> np.ndarray:
    """The information (6, 6) of the re-finds ``used`` (indices) on the station's pose, the
    carried shape integrated out, linearised at ``theta`` (default 0)."""
    used = np.asarray(used, dtype=np.int64)
    reps = _points_of(prior.refinds, used)[0]
    S = np.swapaxes(prior.S[np.ix_(reps, reps)], 1, 2).reshape(3 * reps.size, 3 * reps.size)
    return _information(prior.refinds, used, np.zeros(6) if theta is None else theta, 0.5 * (S + S.T), None)


def estimate_station(shape: CarriedShape | StationPrior, refinds: RefindSet | None, z: np.ndarray,
                     placement_sigma: np.ndarray, settings: LineSettings | None = None) -> StationEstimate:
    """The station's pose and the carried corrections from its re-finds.

    ``shape`` is the carried shape (with the station's ``refinds``) or its
    :func:`prepare_station` (``refinds`` None or the same); ``z`` (m, 3) m: each re-find's
    measured values along its rows (NaN in a used row: the re-find failed);
    ``placement_sigma`` (6,) the fixture prior [m, rad]. ``solve_time`` excludes the preparation.
    """
    settings = LineSettings() if settings is None else settings
    prior = shape if isinstance(shape, StationPrior) else prepare_station(shape, refinds)
    shape, refinds = prior.shape, prior.refinds
    start = time.perf_counter()
    m = len(refinds.names)
    z = np.asarray(z, dtype=float)
    if z.shape != (m, 3):
        raise EstimationError(f"estimate_station: z expected shape ({m}, 3), got {z.shape}")
    sigma = np.asarray(placement_sigma, dtype=float)
    status = ["ok"] * m
    for j in range(m):
        if not np.all(np.isfinite(z[j, :refinds.n_rows[j]])):
            status[j] = "failed"
    mu_all, S_all = prior.mu, prior.S
    total = 0
    while True:
        used = np.array([j for j in range(m) if status[j] == "ok"], dtype=np.int64)
        reps = _points_of(refinds, used)[0]
        mu = mu_all[reps].reshape(-1)
        S_uu = np.swapaxes(S_all[np.ix_(reps, reps)], 1, 2).reshape(3 * reps.size, 3 * reps.size)
        S_uu = 0.5 * (S_uu + S_uu.T)
        z_rows = np.concatenate([z[j, :refinds.n_rows[j]] for j in used]) if used.size else np.zeros(0)
        theta, u, P, its, (H, b, owner, _, noise) = _solve(refinds, z_rows, used, mu, S_uu, sigma,
                                                           settings)
        total += its
        x = np.concatenate([theta, u])
        norm_used, detect_used = _loo(H, b, x, P, owner, settings.outlier_threshold, noise, used.size)
        worst = int(np.argmax(norm_used)) if used.size else -1
        if used.size and norm_used[worst] > settings.outlier_threshold:
            status[used[worst]] = "outlier"
            continue
        break
    norm, detect = np.full(m, np.nan), np.full(m, np.nan)
    norm[used], detect[used] = norm_used, detect_used
    D = np.diag(sigma)
    lam, V = np.linalg.eigh(D @ _information(refinds, used, theta, S_uu, sigma) @ D)
    unseen = named(DOF_NAMES, V[:, lam < settings.unseen_information])
    stopped = bool(unseen) and settings.stop_on_unobservable
    reason = (f"the re-finds ({', '.join(refinds.names[j] for j in used) or 'none'}) cannot see "
              f"{', '.join(unseen)}" if unseen else "")
    est = shape.estimate
    S_uu_inv = np.linalg.inv(S_uu) if used.size else np.zeros((0, 0))
    corr, cov = _conditional(prior.m_q, prior.S_qq, prior.S_qJ, reps, est.problem.p_wobj, theta, u, mu,
                             S_uu_inv, P)
    return StationEstimate(
        theta=theta, T_cov=P[:6, :6], status=tuple(status), predictive_norm=norm, detectable=detect,
        unobservable=unseen, information=lam, stopped=stopped, reason=reason, corrections=corr, cov=cov,
        outlier=est.outlier, problem=est.problem, iterations=total, solve_time=time.perf_counter() - start,
        _prior=prior, _used=reps, _u=u, _mu=mu, _S_uu_inv=S_uu_inv, _P=P)
