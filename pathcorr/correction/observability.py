"""Which trained DOFs a training cannot see: unobservable and ill-conditioned ones, by name.

Decided per DOF from the right singular vectors of the sensitivity per elemental move
(``W S D`` of :func:`pathcorr.correction.training.pseudo_inverse`: columns per step, rows
per feature-noise 1-sigma when weighted), so metres and radians do not compete. For a set
of orthonormal directions ``V`` (k, w) of that DOF space, the *share* of DOF ``j`` is
``||V^T e_j||^2`` in [0, 1]: the part of a one-step move along ``j`` that lies in those
directions (independent of which basis of the span is chosen). A DOF is named when its share
in the null space (rank-deficient S) or in the weak directions (singular values below
``max / condition_limit``) exceeds :data:`WEAK_SHARE`.

With noise every DOF has a tiny share in a null direction (1e-5 on a step edge trained in
x): a threshold of a component above 1e-6 of the largest names them all; the share does
not. A two-DOF combination that cannot be seen names both (0.5 each).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

WEAK_SHARE: float = 0.01
"""Share of a DOF in the unseen directions above which it is named (the leak of an unseen
move into a named DOF is ``sqrt(share)`` of it, 10 % at this threshold)."""


def dof_shares(V: np.ndarray) -> np.ndarray:
    """Share (k,) of each DOF in the span of the orthonormal columns of ``V`` (k, w)."""
    V = np.asarray(V, dtype=float)
    return np.sum(V**2, axis=1) if V.size else np.zeros(V.shape[0])


def named(names: Sequence[str], V: np.ndarray, share: float = WEAK_SHARE) -> tuple[str, ...]:
    """Names (in ``names`` order) of the DOFs whose share in the span of ``V`` exceeds ``share``."""
    return tuple(n for n, f in zip(names, dof_shares(V), strict=True) if f > share)


def weak_directions(singular_values: np.ndarray, right_vectors: np.ndarray, rank: int,
                    condition_limit: float) -> tuple[np.ndarray, np.ndarray]:
    """The null directions (k, k - rank) and the weak kept ones (k, w), per-step coordinates.

    ``singular_values`` (min(m, k),) descending and ``right_vectors`` (k, k) (columns, same
    order) of the scaled sensitivity; a kept direction is weak when its singular value is
    below ``singular_values[0] / condition_limit``.
    """
    sv = np.asarray(singular_values, dtype=float)
    V = np.asarray(right_vectors, dtype=float)
    kept = sv[:rank]
    weak = np.flatnonzero(kept * condition_limit < sv[0]) if rank else np.zeros(0, int)
    return V[:, rank:], V[:, weak]
