"""SO(3) helpers the custom factors need for their analytic Jacobians (numpy, no allocation-heavy code).

Conventions follow GTSAM: tangent vectors of Pose3 are ``[omega; v]`` (rotation first), perturbations are
on the right, ``T * Exp(xi)``.
"""
from __future__ import annotations

import numpy as np

from marvo.geometry.pose import skew


def so3_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector of a rotation matrix (the inverse of Rodrigues' formula)."""
    c = np.clip((np.trace(R) - 1.0) * 0.5, -1.0, 1.0)
    theta = np.arccos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if theta < 1e-6:
        return 0.5 * w
    if np.pi - theta < 1e-4:
        # near pi the antisymmetric part vanishes; recover the axis from the symmetric part
        M = (R + np.eye(3)) * 0.5
        axis = np.sqrt(np.clip(np.diag(M), 0.0, None))
        k = int(np.argmax(axis))
        axis = M[k] / max(axis[k], 1e-12)
        axis /= np.linalg.norm(axis)
        if np.dot(axis, w) < 0:
            axis = -axis
        return theta * axis
    return theta / (2.0 * np.sin(theta)) * w


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues' formula)."""
    theta = float(np.linalg.norm(w))
    W = skew(w)
    if theta < 1e-8:
        return np.eye(3) + W
    return np.eye(3) + np.sin(theta) / theta * W + (1.0 - np.cos(theta)) / theta**2 * (W @ W)


def right_jacobian_inverse(w: np.ndarray) -> np.ndarray:
    """Inverse right Jacobian of SO(3): Log(Exp(w) Exp(d)) ~= w + Jr^-1(w) d for small d."""
    theta = float(np.linalg.norm(w))
    W = skew(w)
    if theta < 1e-6:
        return np.eye(3) + 0.5 * W
    coef = 1.0 / theta**2 - (1.0 + np.cos(theta)) / (2.0 * theta * np.sin(theta))
    return np.eye(3) + 0.5 * W + coef * (W @ W)


def axis_information(axis: np.ndarray, sigma_axis: float, sigma_other: float) -> np.ndarray:
    """(3, 3) information of a rotation error with sigma ``sigma_axis`` (rad) about ``axis`` and ``sigma_other``
    about the two axes across it (the yaw the images measure about the world's up, the rest held weakly)."""
    a = np.outer(axis, axis) / float(axis @ axis)
    return a / sigma_axis**2 + (np.eye(3) - a) / sigma_other**2
