"""SE(3) <-> SE(2) for roll/pitch-stabilised vehicles (the paper's Sec. 6.2 and 6.5).

Each rotation is split as ``R = Rz(yaw) R_rp`` (ZYX Euler angles: R_rp holds roll and pitch). The
planar graph keeps ``(x, y, yaw)`` of every pose; an edge's planar measurement is what the SE(3)
measurement says once the roll and pitch of its two end poses are taken out:
``yaw_ij = yaw(R_rp,i Z_R R_rp,j^T)`` and ``t_ij = (R_rp,i t_Z)_xy``. Its information is the inverse of
the (x, y, yaw) block of the SE(3) covariance (the marginal, not the conditional). Lifting back
reattaches each pose's own roll, pitch and z.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from marvo.io.posegraph import PoseGraph2D, PoseGraph3D

_PLANAR = [0, 1, 5]  # x, y, rz in g2o's (x, y, z, rx, ry, rz) tangent order


def _split(quats_xyzw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(yaw (N,), R_rp (N, 3, 3)) with R = Rz(yaw) R_rp."""
    R = Rotation.from_quat(quats_xyzw).as_matrix()
    yaw = np.arctan2(R[:, 1, 0], R[:, 0, 0])
    R_rp = Rotation.from_euler("z", -yaw[:, None]).as_matrix() @ R
    return yaw, R_rp


def project_to_se2(graph: PoseGraph3D) -> PoseGraph2D:
    """The planar graph of an SE(3) graph, using the roll and pitch of its current poses."""
    yaw, R_rp = _split(graph.poses[:, 3:7])
    poses = np.stack([graph.poses[:, 0], graph.poses[:, 1], yaw], 1)
    i, j = graph.edges[:, 0], graph.edges[:, 1]
    Z_R = Rotation.from_quat(graph.measurements[:, 3:7]).as_matrix()
    M = R_rp[i] @ Z_R @ np.transpose(R_rp[j], (0, 2, 1))
    t = np.einsum("mab,mb->ma", R_rp[i], graph.measurements[:, :3])
    meas = np.stack([t[:, 0], t[:, 1], np.arctan2(M[:, 1, 0], M[:, 0, 0])], 1)
    cov = np.linalg.inv(graph.information)[:, _PLANAR][:, :, _PLANAR]
    info = np.linalg.inv(cov)
    info = 0.5 * (info + np.transpose(info, (0, 2, 1)))
    return PoseGraph2D(graph.ids, poses, graph.edges, meas, info, source=f"{graph.source} (SE(2) projection)")


def lift_to_se3(graph: PoseGraph3D, planar_poses: np.ndarray) -> np.ndarray:
    """(N, 7) SE(3) poses: planar x, y, yaw with each pose's own roll, pitch and z from ``graph.poses``."""
    _, R_rp = _split(graph.poses[:, 3:7])
    R = Rotation.from_euler("z", planar_poses[:, 2:3]).as_matrix() @ R_rp
    q = Rotation.from_matrix(R).as_quat()
    return np.concatenate([planar_poses[:, :2], graph.poses[:, 2:3], q], 1)
