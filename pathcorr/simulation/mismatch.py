"""Worlds that differ from the model on purpose: to test that a run notices (consistency check).

* :class:`NoisierFeatures`: a sensor source whose features carry ``factor`` times the
  feature noise the station characterises (training and runs): each profile is moved
  rigidly in the laser plane about its own feature point by a draw of
  ``(factor^2 - 1) Sigma_s`` (feature point y, z and surface angle), so the extracted
  features see exactly that extra noise while the profile's shape (and the extractor's
  quality gates) stay as they were. Making the range noise larger instead trips the
  extractor's ``max_rms`` gate at 5x in the default cell (its features are then not found).
* :func:`tcp_moved`: the cell with the measurement robot's true TCP moved (a bumped sensor
  mount, a configuration change the model does not know), for ``monte_carlo(run_world=...)``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pathcorr.cell.model import Cell
from pathcorr.correction.extraction import extraction_params, section_kind
from pathcorr.correction.point_noise import cell_feature_noise
from pathcorr.features import extract_batch
from pathcorr.geometry import make_pose

ANGLE_SIGN = 1.0
"""Sign of the surface-angle change of a profile turned by +phi in the (y, z) plane
(checked by tests/test_consistency_cell.py against the extractor)."""


def move_profiles(profiles: np.ndarray, centre: np.ndarray, delta: np.ndarray) -> np.ndarray:
    """Profiles (P, n, 2) [y, z] m turned by ``delta[:, 2]`` rad about ``centre`` (P, 2) m and
    moved by ``delta[:, :2]`` m (P, 3): the feature (y, z, angle) moves by ``delta``."""
    phi = ANGLE_SIGN * delta[:, 2]
    c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
    y, z = profiles[..., 0] - centre[:, :1], profiles[..., 1] - centre[:, 1:]
    out = np.empty_like(profiles)
    out[..., 0] = c * y - s * z + centre[:, :1] + delta[:, :1]
    out[..., 1] = s * y + c * z + centre[:, 1:] + delta[:, 1:2]
    return out


class NoisierFeatures:
    """The sensor source ``sensor`` with ``factor`` times the cell's characterised feature noise.

    ``cell`` is the modelled cell (its :func:`cell_feature_noise` is what the station uses);
    profiles whose feature is not found pass unchanged.
    """

    def __init__(self, sensor: object, cell: Cell, factor: float, rng: np.random.Generator) -> None:
        self.sensor, self.rng = sensor, rng
        extra = cell_feature_noise(cell) * (factor**2 - 1.0)
        self._chol = np.linalg.cholesky(extra + 1e-30 * np.eye(3))
        self._keys = [(section_kind(cell, i)[0], tuple(sorted(extraction_params(cell, i).items())))
                      for i in range(len(cell.measurement.points))]

    def _noisier(self, points: np.ndarray, profiles: np.ndarray) -> np.ndarray:
        out = profiles.copy()
        for key in set(self._keys[i] for i in points):
            sel = np.flatnonzero([self._keys[i] == key for i in points])
            batch = extract_batch(profiles[sel], key[0], **dict(key[1]))
            ok = sel[batch.ok]
            delta = np.einsum("pij,pj->pi", self._chol[points[ok]], self.rng.standard_normal((ok.size, 3)))
            out[ok] = move_profiles(profiles[ok], batch.values[batch.ok, :2], delta)
        return out

    def __getattr__(self, name: str):
        # everything else (the motion plan, the truth) is the wrapped sensor's
        return getattr(self.sensor, name)

    def training_profile(self, point: int, offset: np.ndarray) -> np.ndarray:
        profile = self.sensor.training_profile(point, offset)
        return self._noisier(np.array([point]), profile[None])[0]

    def run_profiles(self, triggers: np.ndarray) -> np.ndarray:
        profiles = self.sensor.run_profiles(triggers)
        return self._noisier(np.arange(len(profiles)), profiles)


def tcp_moved(cell: Cell, offset: np.ndarray) -> Cell:
    """``cell`` with the measurement robot's true TCP moved by ``offset`` (3,) m in TCP axes."""
    shift = make_pose(t=np.asarray(offset, dtype=float))
    robots = tuple(replace(r, T_flange_tcp=r.T_flange_tcp @ shift) if r.name == cell.sensor.robot else r
                   for r in cell.robots)
    return replace(cell, robots=robots)
