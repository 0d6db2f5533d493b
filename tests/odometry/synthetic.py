"""An analytic AUV motion with exact IMU samples, camera poses and depths, for back-end tests."""
from __future__ import annotations

import gtsam
import numpy as np

GRAVITY = 9.81
#: a downward-looking camera: camera z = body -z, camera x = body x
T_BS_DOWN = np.array([[1.0, 0, 0, 0.1], [0, -1.0, 0, 0.0], [0, 0, -1.0, -0.05], [0, 0, 0, 1.0]])


def position(t):
    return np.stack([0.5 * t + 0.3 * np.sin(0.8 * t), 0.4 * np.sin(0.5 * t), -5.0 - 0.2 * np.sin(0.3 * t)], -1)


def acceleration(t):
    return np.stack([-0.3 * 0.64 * np.sin(0.8 * t), -0.4 * 0.25 * np.sin(0.5 * t), 0.2 * 0.09 * np.sin(0.3 * t)], -1)


def velocity(t):
    return np.stack([0.5 + 0.3 * 0.8 * np.cos(0.8 * t), 0.4 * 0.5 * np.cos(0.5 * t), -0.2 * 0.3 * np.cos(0.3 * t)], -1)


def yaw(t):
    return 0.3 * np.sin(0.4 * t)


def yaw_rate(t):
    return 0.3 * 0.4 * np.cos(0.4 * t)


def body_pose(t: float) -> gtsam.Pose3:
    return gtsam.Pose3(gtsam.Rot3.Yaw(float(yaw(t))), position(t))


def imu_samples(t0: float, t1: float, rate: float = 200.0) -> np.ndarray:
    """(N, 7) rows t_ns, gyro, accel of a noise-free IMU at the body origin."""
    t = np.arange(t0, t1 + 1e-9, 1.0 / rate)
    rows = []
    for ti in t:
        R = gtsam.Rot3.Yaw(float(yaw(ti))).matrix()
        f = R.T @ (acceleration(ti) + np.array([0, 0, GRAVITY]))
        rows.append(np.r_[ti * 1e9, 0.0, 0.0, yaw_rate(ti), f])
    return np.array(rows)


def camera_relative(t_i: float, t_j: float, T_bs: np.ndarray = T_BS_DOWN) -> tuple[np.ndarray, np.ndarray]:
    """(R_ij, u_ij) of camera j in camera i, exactly."""
    Tbs = gtsam.Pose3(T_bs)
    rel = body_pose(t_i).compose(Tbs).between(body_pose(t_j).compose(Tbs))
    t = np.asarray(rel.translation())
    return rel.rotation().matrix(), t / np.linalg.norm(t)
