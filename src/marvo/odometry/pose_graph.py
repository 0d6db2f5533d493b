"""The keyframe pose graph: SE(3) g2o export, its SE(2) projection for RL-PGO, and its optimisation.

Vertices are keyframe camera poses in the world; edges are the smoother's consecutive relative poses and
the verified loops. The SE(2) projection keeps x, y, yaw; roll, pitch and z are written aside
(``pose_graph_se2_aside.txt``) so a refined SE(2) graph can be lifted back to SE(3).
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import gtsam
import numpy as np
from scipy.spatial.transform import Rotation

from marvo.io.atomic import atomic_open
from marvo.io.posegraph import PoseGraph2D, PoseGraph3D, write_g2o
from marvo.io.rotations import poses_to_matrices, xyzw_to_wxyz

log = logging.getLogger("marvo.odometry")

@dataclass
class PoseGraphConfig:
    """Odometry edges of the keyframe pose graph (loop edges carry their own information)."""

    odom_sigma_rot_deg: float = 0.3  # rotation of one keyframe-to-keyframe edge, vision only (--no-imu)
    # ... and with an IMU, whose gyro gives it: on the 60 s 7C loop the estimate's yaw drifted 0.68 deg over
    # 150 edges, and with 0.3 deg a edge the loops' yaw (0.1-0.2 deg off) bent the middle of the dive by 1.8 deg
    # to absorb a 0.5 m position drift (docs/odometry.md, "Loops that measure yaw")
    odom_sigma_rot_imu_deg: float = 0.02
    odom_sigma_trans_base_m: float = 0.01  # translation sigma of an edge: base ...
    odom_sigma_trans_frac: float = 0.02  # ... plus this share of the edge's length
    # loops that the odometry and the other loops cannot explain are dropped before the optimisation: GNC with
    # a truncated least-squares loss (``pgo.solvers.gnc_weights_3d``), each loop an inlier while its chi2
    # stays below the chi-square quantile at this probability; None keeps every verified loop
    loop_inlier_probability: float | None = 0.99


def _to7(T: np.ndarray) -> np.ndarray:
    return np.r_[T[:3, 3], Rotation.from_matrix(T[:3, :3]).as_quat()]


def _from7(v: np.ndarray) -> np.ndarray:
    """(..., 4, 4) transforms of g2o's ``x y z qx qy qz qw`` rows (..., 7)."""
    v = np.asarray(v, dtype=np.float64)
    flat = v.reshape(-1, 7)
    return poses_to_matrices(flat[:, :3], xyzw_to_wxyz(flat[:, 3:7])).reshape(v.shape[:-1] + (4, 4))


def build_pose_graph(kf_ids: list[int], kf_T_cam: np.ndarray, loops: list, cfg: PoseGraphConfig | None = None,
                     imu: bool = False) -> PoseGraph3D:
    """Keyframe graph: odometry edges between consecutive keyframes plus loop edges (``imu``: the odometry's
    rotations came from a gyro)."""
    cfg = cfg or PoseGraphConfig()
    sigma_rot = np.radians(cfg.odom_sigma_rot_imu_deg if imu else cfg.odom_sigma_rot_deg)
    n = len(kf_ids)
    edges, meas, info = [], [], []
    for a in range(n - 1):
        rel = np.linalg.inv(kf_T_cam[a]) @ kf_T_cam[a + 1]
        st = cfg.odom_sigma_trans_base_m + cfg.odom_sigma_trans_frac * float(np.linalg.norm(rel[:3, 3]))
        edges.append((a, a + 1))
        meas.append(_to7(rel))
        info.append(np.diag(np.r_[np.full(3, 1 / st**2), np.full(3, 1 / sigma_rot**2)]))
    for lc in loops:
        if abs(lc.j - lc.i) == 1:
            continue  # already an odometry edge
        edges.append((lc.i, lc.j))
        meas.append(_to7(lc.T_ij))
        info.append(lc.information)
    return PoseGraph3D(ids=np.asarray(kf_ids, np.int64), poses=np.array([_to7(T) for T in kf_T_cam]),
                       edges=np.asarray(edges, np.int64).reshape(-1, 2), measurements=np.asarray(meas).reshape(-1, 7),
                       information=np.asarray(info).reshape(-1, 6, 6))


def _yaw(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


def project_se2(graph: PoseGraph3D) -> tuple[PoseGraph2D, np.ndarray]:
    """(SE(2) graph of x, y, yaw; aside (N, 3) of z, roll, pitch) of an SE(3) pose graph.

    An edge's planar measurement is the planar offset from vertex i's current pose to where the SE(3)
    measurement puts vertex j; its information is the (x, y, yaw) block of the SE(3) information.
    """
    T = _from7(graph.poses)
    poses2 = np.array([[Ti[0, 3], Ti[1, 3], _yaw(Ti[:3, :3])] for Ti in T])
    eul = Rotation.from_matrix(T[:, :3, :3]).as_euler("ZYX")  # yaw, pitch, roll
    aside = np.column_stack([T[:, 2, 3], eul[:, 2], eul[:, 1]])
    meas2, info2 = [], []
    for (i, j), m, I6 in zip(graph.edges, graph.measurements, graph.information):
        Tj = T[i] @ _from7(m)
        yi = poses2[i, 2]
        c, s = np.cos(yi), np.sin(yi)
        d = Tj[:2, 3] - T[i][:2, 3]
        dth = np.arctan2(np.sin(_yaw(Tj[:3, :3]) - yi), np.cos(_yaw(Tj[:3, :3]) - yi))
        meas2.append([c * d[0] + s * d[1], -s * d[0] + c * d[1], dth])
        sel = [0, 1, 5]
        info2.append(I6[np.ix_(sel, sel)])
    g2 = PoseGraph2D(ids=graph.ids.copy(), poses=poses2, edges=graph.edges.copy(),
                     measurements=np.asarray(meas2).reshape(-1, 3), information=np.asarray(info2).reshape(-1, 3, 3))
    return g2, aside


def write_pose_graphs(out: Path, graph: PoseGraph3D) -> None:
    """pose_graph.g2o (SE(3)), pose_graph_se2.g2o and pose_graph_se2_aside.txt (id z roll pitch)."""
    write_g2o(out / "pose_graph.g2o", graph)
    g2, aside = project_se2(graph)
    write_g2o(out / "pose_graph_se2.g2o", g2)
    with atomic_open(out / "pose_graph_se2_aside.txt", "w") as f:
        f.write("# id z roll pitch (rad): the parts of each SE(3) vertex the SE(2) graph leaves out\n")
        for vid, (z, r, p) in zip(graph.ids, aside):
            f.write(f"{int(vid)} {z:.9g} {r:.9g} {p:.9g}\n")


def close_loops(kf_ids: list[int], kf_T_cam: np.ndarray, loops: list, cfg: PoseGraphConfig, imu: bool,
                kf_z: list | None, T_bs: np.ndarray, depth) -> tuple[np.ndarray, dict, list]:
    """The keyframe graph with its loops optimised (``build_pose_graph``, ``optimise_pose_graph``): the poses
    (N,4,4), what was done, and the loops kept (those the consistency check did not drop)."""
    graph = build_pose_graph(kf_ids, kf_T_cam, loops, cfg, imu=imu)
    T, info = optimise_pose_graph(graph, kf_z, T_bs, depth, inlier_probability=cfg.loop_inlier_probability)
    dropped = {tuple(e) for e in info["rejected_loops"]}
    return T, info, [lc for lc in loops if (lc.i, lc.j) not in dropped]


def optimise_pose_graph(graph: PoseGraph3D, kf_z: list | None, T_bs: np.ndarray, depth, method: str = "default",
                        inlier_probability: float | None = PoseGraphConfig.loop_inlier_probability) -> tuple[np.ndarray, dict]:
    """Optimised keyframe camera poses (N,4,4) and what was done, for a graph of ``build_pose_graph`` (its
    first N-1 edges the odometry, the rest loops).

    The pgo room's ``optimize_3d`` (RL-PGO and its candidates) with the pressure readings as
    depth factors in its SE(3) refinement, so closing a loop cannot bend the depth profile the pressure
    sensor measured (without them a loop on the 60 s 7C survey took its vertical RMSE from 3 mm to 47 mm).
    First the loops that the odometry and the other loops cannot explain are dropped
    (``PoseGraphConfig.loop_inlier_probability``; ``inlier_probability`` None keeps them all); the info's
    ``rejected_loops`` lists them as keyframe position pairs.
    """
    from marvo.odometry.factors import depth_factor
    from marvo.pgo.optimize import optimize_3d
    from marvo.pgo.se2 import wrap_angle
    from marvo.pgo.solvers import chi2_3d, gnc_weights_3d

    extra = None
    if kf_z is not None and depth is not None:
        extra = gtsam.NonlinearFactorGraph()
        # the pressure sensor seen from the camera: T_CB applied to its body position
        lever_cam = (np.linalg.inv(T_bs) @ np.r_[depth.lever_arm, 1.0])[:3]
        for a, z in enumerate(kf_z):
            if z is not None:
                # Gaussian, not Huber: the readings are spike-filtered means, and a Huber depth factor
                # yields to a firm loop edge (a 0.5 m wrong loop in z moved a keyframe 0.46 m with Huber)
                extra.add(depth_factor(a, z, lever_cam, gtsam.noiseModel.Isotropic.Sigma(1, depth.sigma)))
    rejected = []
    loop = np.arange(graph.num_edges) >= graph.num_poses - 1
    if inlier_probability is not None and loop.any():
        # without the depth factors, Python factors that GNC cannot copy: they join the optimisation below
        keep = ~loop | (gnc_weights_3d(graph, loop, probability=inlier_probability) >= 0.5)
        rejected = graph.edges[~keep].tolist()
        if rejected:
            log.info("loop closures: %d of %d dropped as inconsistent with the odometry and the other loops",
                     len(rejected), int(loop.sum()))
        graph = dataclasses.replace(graph, edges=graph.edges[keep], measurements=graph.measurements[keep],
                                    information=graph.information[keep])
    result = optimize_3d(graph, method, extra=extra)
    after = graph.with_poses(np.asarray(result.poses))
    T0, T1 = _from7(graph.poses), _from7(after.poses)
    dyaw = np.degrees(np.abs(wrap_angle(np.arctan2(T1[:, 1, 0], T1[:, 0, 0]) - np.arctan2(T0[:, 1, 0], T0[:, 0, 0]))))
    return T1, {
        "method": f"marvo.pgo {method}", "depth_factors": 0 if extra is None else extra.size(),
        # F: g2o chi2 of the SE(3) graph with the depth factors; OC_log: Eq. 10-11 on its SE(2) projection
        "F_before": chi2_3d(graph, None, extra), "F_after": float(result.cost),
        "oc_log_before": se2_oc_log(graph), "oc_log_after": se2_oc_log(after),
        "rl": result.rl, "candidates": result.candidates, "planar_candidates": result.planar_candidates,
        "stages": result.stages, "winner": result.winner, "rejected_loops": rejected,
        "max_yaw_change_deg": float(dyaw.max()), "max_shift_m": float(np.linalg.norm(T1[:, :3, 3] - T0[:, :3, 3], axis=1).max())}


def se2_oc_log(graph: PoseGraph3D, beta: float = 0.5) -> float:
    """OC_log (Eq. 10 with Eq. 11's weights at ``beta``, the shipped policy's) of the SE(2) projection."""
    from marvo.pgo.se2 import log_weights, orientation_cost

    g2, _ = project_se2(graph)
    return orientation_cost(g2.poses[:, 2], g2.edges, g2.measurements[:, 2], log_weights(g2.measurements, beta))
