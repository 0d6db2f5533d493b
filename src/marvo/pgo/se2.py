"""SE(2) pose-graph math, vectorised over poses and edges (numpy).

Poses are ``(N, 3)`` arrays ``x, y, theta``; an edge (i, j) measures the pose of j in the frame of i.
The residual of an edge is GTSAM 4.3's: ``e = Log(Z^-1 (X_i^-1 X_j))`` with the SE(2) logarithm (g2o uses
the plain coordinates of the same relative pose; both agree to second order near the optimum, and the
reference F values of the data are GTSAM's). The cost ``F = sum e^T Omega e`` is g2o's chi2, twice GTSAM's
``error()``.
"""
from __future__ import annotations

import numpy as np

from marvo.errors import MarvoError


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(theta) + np.pi) % (2 * np.pi) - np.pi


def rotation_matrices(theta: np.ndarray) -> np.ndarray:
    """(..., 2, 2) rotation matrices of angles (...)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a * b for (..., 3) poses."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], -1)


def inverse(a: np.ndarray) -> np.ndarray:
    """a^-1 for (..., 3) poses."""
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = -(-s * a[..., 0] + c * a[..., 1])
    return np.stack([x, y, wrap_angle(-a[..., 2])], -1)


def between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a^-1 * b: the pose of b in the frame of a."""
    return compose(inverse(a), b)


def exp_map(v: np.ndarray) -> np.ndarray:
    """Exponential map of se(2) tangent vectors ``(..., 3) = (u_x, u_y, omega)`` to poses (..., 3)."""
    v = np.asarray(v, float)
    w = v[..., 2]
    small = np.abs(w) < 1e-9
    w_safe = np.where(small, 1.0, w)
    # V(w) = [[sin w, -(1 - cos w)], [1 - cos w, sin w]] / w, with its limit I at w = 0
    a = np.where(small, 1.0 - w * w / 6.0, np.sin(w_safe) / w_safe)
    b = np.where(small, w / 2.0, (1.0 - np.cos(w_safe)) / w_safe)
    x = a * v[..., 0] - b * v[..., 1]
    y = b * v[..., 0] + a * v[..., 1]
    return np.stack([x, y, wrap_angle(w)], -1)


def log_map(p: np.ndarray) -> np.ndarray:
    """Logarithm of (..., 3) poses to se(2) tangent vectors (the inverse of ``exp_map``)."""
    p = np.asarray(p, float)
    w = wrap_angle(p[..., 2])
    small = np.abs(w) < 1e-9
    w_safe = np.where(small, 1.0, w)
    # V(w)^-1 = (w / 2) [[cot(w/2), 1], [-1, cot(w/2)]], with its limit I at w = 0
    half_cot = np.where(small, 1.0 - w * w / 12.0, (w_safe / 2.0) / np.tan(w_safe / 2.0))
    half_w = w / 2.0
    ux = half_cot * p[..., 0] + half_w * p[..., 1]
    uy = -half_w * p[..., 0] + half_cot * p[..., 1]
    return np.stack([ux, uy, w], -1)


def retract(poses: np.ndarray, index: np.ndarray | int, v: np.ndarray) -> np.ndarray:
    """A copy of ``poses`` with pose ``index`` moved to ``X Exp(v)`` (right perturbation, theta wrapped)."""
    out = np.array(poses, float, copy=True)
    out[index] = compose(out[index], exp_map(v))
    return out


def edge_residuals(poses: np.ndarray, edges: np.ndarray, measurements: np.ndarray) -> np.ndarray:
    """(M, 3) residuals ``Log(Z^-1 X_i^-1 X_j)`` (angle wrapped)."""
    rel = between(poses[edges[:, 0]], poses[edges[:, 1]])
    return log_map(between(measurements, rel))


def chi2_cost(poses, edges, measurements, information) -> float:
    """F = sum over edges of e^T Omega e (g2o chi2 = 2 x GTSAM graph error)."""
    e = edge_residuals(poses, edges, measurements)
    return float(np.einsum("mi,mij,mj->", e, information, e))


def log_weights(measurements: np.ndarray, beta: float) -> np.ndarray:
    """Per-edge weights ``w_ij = 1 + beta log1p(|t_ij| / t_mean)`` of MARVO's OC_log (Eq. 11).

    The paper writes ``1 + beta log(|t_ij| / t_mean + eps)``, which goes negative on edges much shorter
    than the mean (16 % of M3500's edges at beta = 0.5) and would reward breaking them; ``log1p`` keeps
    the same monotone, sublinear growth and gives w >= 1 for every beta >= 0 (beta = 0: all ones).
    """
    if beta < 0 or not np.isfinite(beta):
        raise MarvoError(f"beta = {beta}: the log-weight strength must be a finite number >= 0")
    norms = np.linalg.norm(np.asarray(measurements)[:, :2], axis=1)
    t_mean = float(norms.mean())
    if t_mean <= 0:
        return np.ones(len(norms))
    return 1.0 + beta * np.log1p(norms / t_mean)


def orientation_terms(theta: np.ndarray, edges: np.ndarray, measured_theta: np.ndarray) -> np.ndarray:
    """Per-edge ``||R_i R_ij - R_j||_F^2 = 4 (1 - cos(theta_i + theta_ij - theta_j))``."""
    d = theta[edges[:, 0]] + measured_theta - theta[edges[:, 1]]
    return 4.0 * (1.0 - np.cos(d))


def orientation_cost(theta, edges, measured_theta, weights=None) -> float:
    """OC (Eq. 10 with w = 1), or OC_log when ``weights`` are given (Eq. 10 with Eq. 11 weights)."""
    terms = orientation_terms(theta, edges, measured_theta)
    if weights is not None:
        terms = terms * weights
    return float(np.sqrt(terms.sum()))
