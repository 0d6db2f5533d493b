"""The MARVO custom factors for GTSAM, with analytic Jacobians.

- ``visual_factor``: relative pose of two keyframes from an essential matrix, on (X_i, X_j, lambda_ij)
  where the metric baseline is ``s_ij = exp(lambda_ij)`` (so it stays positive). Residual
  ``[Log(R_meas^T R_ij); t_ij / s_ij - u_ij]`` on the *camera* poses ``X * T_BS``: the translation part is
  dimensionless (about the direction error in radians): at the best s_ij its cost does not depend on the
  baseline's length.
  (``t_ij - s_ij u_ij`` in metres, as this factor first had it, leaves ``|t_ij| sin(error)``: every noisy
  direction then pulls the baseline towards zero, and the IMU's bias estimate absorbs the deceleration;
  docs/odometry.md.) Unlike GTSAM's ``EssentialMatrixConstraint`` the sign of the translation is kept: t
  and -t give different errors.
- ``rotation_factor``: the same without the direction part, for pairs with too little parallax.
- ``depth_factor``: 1-D factor on the world z of the pressure sensor (world z up, 0 at the surface).
- ``body_velocity_factor``: the change of the velocity in the body frame between two keyframes (a vehicle
  model: surge, sway and heave change slowly).
- ``scale_ratio_factor``: ties the log-baselines of consecutive visual factors, from points
  triangulated in both pairs (monocular scale propagation).

Pose tangent order is GTSAM's ``[omega; v]``, perturbations on the right.
"""
from __future__ import annotations

import gtsam
import numpy as np

from marvo.geometry.pose import skew
from marvo.odometry.lie import right_jacobian_inverse, so3_log


def _camera_rotation_translation(T_wb: gtsam.Pose3, T_bs: gtsam.Pose3) -> tuple[np.ndarray, np.ndarray]:
    T_wc = T_wb.compose(T_bs)
    return T_wc.rotation().matrix(), np.asarray(T_wc.translation())


def visual_residual(
    T_wbi: gtsam.Pose3, T_wbj: gtsam.Pose3, log_scale: float, R_meas: np.ndarray, u_meas: np.ndarray,
    T_bs: gtsam.Pose3, jacobians: bool = False,
):
    """Residual (6,) and, with ``jacobians``, its Jacobians (6,6), (6,6), (6,1) w.r.t. X_i, X_j, lambda.

    ``R_meas`` is the rotation of camera j in camera i, ``u_meas`` the unit direction from camera i to
    camera j in camera i's frame.
    """
    Ri, pi = _camera_rotation_translation(T_wbi, T_bs)
    Rj, pj = _camera_rotation_translation(T_wbj, T_bs)
    R_ij = Ri.T @ Rj
    t_ij = Ri.T @ (pj - pi)
    e_rot = so3_log(R_meas.T @ R_ij)
    inv_s = float(np.exp(-log_scale))
    e_trans = inv_s * t_ij - u_meas
    residual = np.concatenate([e_rot, e_trans])
    if not jacobians:
        return residual
    Jr_inv = right_jacobian_inverse(e_rot)
    H_ci = np.zeros((6, 6))
    H_ci[:3, :3] = -Jr_inv @ R_ij.T
    H_ci[3:, :3] = inv_s * skew(t_ij)
    H_ci[3:, 3:] = -inv_s * np.eye(3)
    H_cj = np.zeros((6, 6))
    H_cj[:3, :3] = Jr_inv
    H_cj[3:, 3:] = inv_s * R_ij
    # the camera pose is X * T_BS, so a body perturbation xi moves the camera by Ad(T_BS^-1) xi
    Ad = T_bs.inverse().AdjointMap()
    H_s = np.zeros((6, 1))
    H_s[3:, 0] = -inv_s * t_ij
    return residual, H_ci @ Ad, H_cj @ Ad, H_s


def visual_factor(key_i: int, key_j: int, key_scale: int, R_meas: np.ndarray, u_meas: np.ndarray,
                  T_bs: gtsam.Pose3, noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """The MARVO visual factor on (X_i, X_j, lambda_ij); ``noise`` is 6-D (rotation rad, direction rad)."""
    R_meas = np.asarray(R_meas, dtype=float)
    u_meas = np.asarray(u_meas, dtype=float) / max(np.linalg.norm(u_meas), 1e-12)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H):
        Ti, Tj = values.atPose3(this.keys()[0]), values.atPose3(this.keys()[1])
        lam = float(values.atVector(this.keys()[2])[0])
        if H is None:
            return visual_residual(Ti, Tj, lam, R_meas, u_meas, T_bs)
        r, H[0], H[1], H[2] = visual_residual(Ti, Tj, lam, R_meas, u_meas, T_bs, jacobians=True)
        return r

    return gtsam.CustomFactor(noise, [key_i, key_j, key_scale], error)


def rotation_residual(T_wbi: gtsam.Pose3, T_wbj: gtsam.Pose3, R_meas: np.ndarray, T_bs: gtsam.Pose3,
                      jacobians: bool = False):
    """Rotation part of :func:`visual_residual` alone: (3,) and Jacobians (3,6), (3,6)."""
    Ri, _ = _camera_rotation_translation(T_wbi, T_bs)
    Rj, _ = _camera_rotation_translation(T_wbj, T_bs)
    R_ij = Ri.T @ Rj
    e_rot = so3_log(R_meas.T @ R_ij)
    if not jacobians:
        return e_rot
    Jr_inv = right_jacobian_inverse(e_rot)
    Ad = T_bs.inverse().AdjointMap()
    H_i = np.zeros((3, 6))
    H_i[:, :3] = -Jr_inv @ R_ij.T
    H_j = np.zeros((3, 6))
    H_j[:, :3] = Jr_inv
    return e_rot, H_i @ Ad, H_j @ Ad


def rotation_factor(key_i: int, key_j: int, R_meas: np.ndarray, T_bs: gtsam.Pose3,
                    noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """Relative-rotation factor for low-parallax pairs, where the translation direction is noise."""
    R_meas = np.asarray(R_meas, dtype=float)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H):
        Ti, Tj = values.atPose3(this.keys()[0]), values.atPose3(this.keys()[1])
        if H is None:
            return rotation_residual(Ti, Tj, R_meas, T_bs)
        r, H[0], H[1] = rotation_residual(Ti, Tj, R_meas, T_bs, jacobians=True)
        return r

    return gtsam.CustomFactor(noise, [key_i, key_j], error)


def stationary_factor(key_i: int, key_j: int, R_meas: np.ndarray, T_bs: gtsam.Pose3,
                      noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """Relative rotation plus zero translation: the camera did not move (no parallax left after rotation).

    Residual ``[Log(R_meas^T R_ij); t_ij]`` (metres): the visual residual with a zero direction at unit scale.
    """
    R_meas = np.asarray(R_meas, dtype=float)
    no_direction = np.zeros(3)
    unit_scale = 0.0  # log-scale: t_ij / 1 m - 0 is t_ij itself

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H):
        Ti, Tj = values.atPose3(this.keys()[0]), values.atPose3(this.keys()[1])
        if H is None:
            return visual_residual(Ti, Tj, unit_scale, R_meas, no_direction, T_bs)
        r, H[0], H[1], _ = visual_residual(Ti, Tj, unit_scale, R_meas, no_direction, T_bs, jacobians=True)
        return r

    return gtsam.CustomFactor(noise, [key_i, key_j], error)


def depth_residual(T_wb: gtsam.Pose3, z_meas: float, t_b_sensor: np.ndarray, jacobians: bool = False):
    """World z of the pressure sensor minus the measured z (= -depth); Jacobian (1,6) w.r.t. X."""
    R = T_wb.rotation().matrix()
    z = float(np.asarray(T_wb.translation())[2] + (R @ t_b_sensor)[2])
    r = np.array([z - z_meas])
    if not jacobians:
        return r
    H = np.zeros((1, 6))
    H[0, :3] = -(R @ skew(t_b_sensor))[2]
    H[0, 3:] = R[2]
    return r, H


def depth_factor(key: int, z_meas: float, t_b_sensor: np.ndarray, noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """Unary depth factor from a pressure reading: z_world(sensor) = -depth."""
    t_b_sensor = np.asarray(t_b_sensor, dtype=float)

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H):
        T = values.atPose3(this.keys()[0])
        if H is None:
            return depth_residual(T, z_meas, t_b_sensor)
        r, H[0] = depth_residual(T, z_meas, t_b_sensor, jacobians=True)
        return r

    return gtsam.CustomFactor(noise, [key], error)


def body_velocity_residual(T_wbi: gtsam.Pose3, v_i: np.ndarray, T_wbj: gtsam.Pose3, v_j: np.ndarray,
                           jacobians: bool = False):
    """The change of the velocity seen in the body frame, ``R_j^T v_j - R_i^T v_i`` (m/s), and with
    ``jacobians`` its Jacobians (3,6), (3,3), (3,6), (3,3) w.r.t. X_i, V_i, X_j, V_j."""
    Ri, Rj = T_wbi.rotation().matrix(), T_wbj.rotation().matrix()
    bi, bj = Ri.T @ np.asarray(v_i, float), Rj.T @ np.asarray(v_j, float)
    r = bj - bi
    if not jacobians:
        return r
    # (R Exp(w))^T v = Exp(-w) R^T v ~ R^T v + [R^T v]x w
    H_xi, H_xj = np.zeros((3, 6)), np.zeros((3, 6))
    H_xi[:, :3] = -skew(bi)
    H_xj[:, :3] = skew(bj)
    return r, H_xi, -Ri.T, H_xj, Rj.T


def body_velocity_factor(key_xi: int, key_vi: int, key_xj: int, key_vj: int,
                         noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """A vehicle that flies like an AUV keeps its velocity in its own frame: surge changes slowly, sway and
    heave stay small, and a turn turns the velocity with the hull (model-aided inertial navigation)."""

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H):
        k = this.keys()
        Ti, vi, Tj, vj = values.atPose3(k[0]), values.atVector(k[1]), values.atPose3(k[2]), values.atVector(k[3])
        if H is None:
            return body_velocity_residual(Ti, vi, Tj, vj)
        r, H[0], H[1], H[2], H[3] = body_velocity_residual(Ti, vi, Tj, vj, jacobians=True)
        return r

    return gtsam.CustomFactor(noise, [key_xi, key_vi, key_xj, key_vj], error)


def scale_ratio_factor(key_a: int, key_b: int, log_ratio: float, noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """lambda_b - lambda_a = log(s_b / s_a): relative baseline of two visual factors sharing a keyframe."""

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H):
        la = float(values.atVector(this.keys()[0])[0])
        lb = float(values.atVector(this.keys()[1])[0])
        if H is not None:
            H[0] = np.array([[-1.0]])
            H[1] = np.array([[1.0]])
        return np.array([lb - la - log_ratio])

    return gtsam.CustomFactor(noise, [key_a, key_b], error)


def mean_log_baseline_factor(keys: list[int], target: float, noise: gtsam.noiseModel.Base) -> gtsam.CustomFactor:
    """mean(lambda_k) = target: the visual factors' log-baselines held on average, which holds the metric scale of
    the whole dive and leaves its shape free (``KeyframeSmoother.scale_profile``)."""
    n = len(keys)
    d = np.array([[1.0 / n]])

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H):
        if H is not None:
            for k in range(n):
                H[k] = d
        return np.array([np.mean([values.atVector(key)[0] for key in this.keys()]) - target])

    return gtsam.CustomFactor(noise, list(keys), error)


def huber(base: gtsam.noiseModel.Base, k: float = 1.345) -> gtsam.noiseModel.Base:
    """Huber-robust wrapper: residuals past k sigmas grow linearly (outlier matches, pressure spikes)."""
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(k), base)
