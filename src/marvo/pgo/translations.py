"""Translations of a planar pose graph by linear least squares, given the rotations.

With the angles fixed, every edge says ``t_j - t_i = R_i t_ij``: linear in the translations. We weight
each edge by its translation information rotated into the world frame (``R_i Omega_tt R_i^T``), hold
the first pose's translation where it is (the gauge), and solve the sparse normal equations. This is
the second stage of LAGO; MARVO uses it after the agent has refined the rotations.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from marvo.pgo.se2 import rotation_matrices


def translations_given_rotations(poses: np.ndarray, edges: np.ndarray, measurements: np.ndarray,
                                 information: np.ndarray, anchor: int = 0) -> np.ndarray:
    """(N, 3) poses with the angles of ``poses`` and the least-squares translations."""
    n, m = len(poses), len(edges)
    theta = poses[:, 2]
    R_i = rotation_matrices(theta[edges[:, 0]])  # (M, 2, 2)
    predicted = np.einsum("mab,mb->ma", R_i, measurements[:, :2])  # world-frame t_j - t_i
    info_tt = information[:, :2, :2]
    W = R_i @ info_tt @ np.transpose(R_i, (0, 2, 1))
    # whitening with L^T where W = L L^T turns the weighted problem into an ordinary one
    L = np.linalg.cholesky(W)
    LT = np.transpose(L, (0, 2, 1))
    rows = np.arange(2 * m).reshape(m, 2)
    data, ri, ci = [], [], []
    for end, sign in ((1, 1.0), (0, -1.0)):
        cols = 2 * edges[:, end]
        for a in range(2):
            for b in range(2):
                ri.append(rows[:, a])
                ci.append(cols + b)
                data.append(sign * LT[:, a, b])
    A = sp.csr_matrix((np.concatenate(data), (np.concatenate(ri), np.concatenate(ci))), shape=(2 * m, 2 * n))
    rhs = np.einsum("mab,mb->ma", LT, predicted).reshape(-1)
    keep = np.ones(2 * n, bool)
    keep[2 * anchor: 2 * anchor + 2] = False
    anchor_xy = poses[anchor, :2]
    rhs = rhs - A[:, ~keep] @ anchor_xy
    A_free = A[:, keep]
    normal = (A_free.T @ A_free).tocsc()
    sol = spla.spsolve(normal, A_free.T @ rhs)
    xy = np.zeros(2 * n)
    xy[keep] = sol
    xy[~keep] = anchor_xy
    out = np.array(poses, float, copy=True)
    out[:, :2] = xy.reshape(n, 2)
    return out
