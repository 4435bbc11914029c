"""Where a seam crosses the measuring plane: the second-order term of a point's measurement.

A correction point whose training-frame ``x`` (the direction along its seam) is not
measured stays at ``x = 0`` of its training frame: the robot keeps its nominal position
along the seam, and the sensor sees where the *displaced and turned* seam crosses the plane
``x = 0``. With the full correction ``[t, r]`` at the point in training axes (the seam
point moved by ``t``, its direction ``e_x`` turned to ``e_x + r x e_x = (1, r_z, -r_y)``
to first order), the seam meets the plane at ``t - t_x (1, r_z, -r_y)``: the measured
``y, z`` are

    y = t_y - t_x r_z,        z = t_z + t_x r_y,

not ``t_y, t_z``. The product of the along-seam displacement with the seam's rotation is
second order in the placement, but not small on a turned work object: 0.5 deg about the
normal with 7.6 mm of along-seam displacement moves every lap point of a random cell by
65 um, against a 1-sigma of 40 um (``tests/test_estimation_seam.py``). The joint estimate
(which carries ``t_x`` from the pose) takes it into its measurement model
(:func:`estimation.estimate`); eq. 8's per-point correction is the in-plane one and already
right for a robot that does not correct along the seam.

Pure functions over arrays; m and rad.
"""

from __future__ import annotations

import numpy as np


def crossing_shift(corrections: np.ndarray, R_wobj_train: np.ndarray, seam: np.ndarray) -> np.ndarray:
    """The crossing term (N, 6) of each point's measurement, training axes (module doc).

    Args:
        corrections: (N, 6) full corrections ``[t, r]`` (m, rad), work-object axes.
        R_wobj_train: (N, 3, 3) training-frame axes in work-object axes.
        seam: (N,) bool, the points that measure a seam crossing (``x`` not measured).

    Returns:
        ``q`` with ``q[:, 1] = -t_x r_z``, ``q[:, 2] = t_x r_y`` (training axes) at the
        ``seam`` points and zero elsewhere: the measured correction is ``P (R^T y + q)``.
    """
    t = np.einsum("nji,nj->ni", R_wobj_train, corrections[:, :3])
    r = np.einsum("nji,nj->ni", R_wobj_train, corrections[:, 3:])
    q = np.zeros((len(corrections), 6))
    q[:, 1] = -t[:, 0] * r[:, 2]
    q[:, 2] = t[:, 0] * r[:, 1]
    q[~np.asarray(seam, dtype=bool)] = 0.0
    return q
