"""Classical pose-graph solvers through GTSAM: Gauss-Newton, Levenberg-Marquardt, LAGO and Shonan
averaging on SE(2), and Levenberg-Marquardt on SE(3).

Vertex k of a graph is GTSAM key k (the index, not the file id). The first pose is held by a prior at
its current value (the gauge); costs count only the edges, so ``chi2`` is g2o's F = 2 x GTSAM error.
The SE(3) functions take ``extra``, further factors on the same keys (the odometry's pressure-depth
factors), which join the graph being optimised and the cost.
"""
from __future__ import annotations

import gtsam
import numpy as np

from marvo.errors import MarvoError
from marvo.io.posegraph import PoseGraph2D, PoseGraph3D
from marvo.pgo.translations import translations_given_rotations

# g2o stores SE(3) information in (t, R) order; GTSAM's Pose3 tangent is (R, t)
_G2O_TO_GTSAM_6 = np.array([3, 4, 5, 0, 1, 2])
_PRIOR_SIGMA = 1e-6


def _between_graph_2d(graph: PoseGraph2D) -> gtsam.NonlinearFactorGraph:
    fg = gtsam.NonlinearFactorGraph()
    for (a, b), m, info in zip(graph.edges, graph.measurements, graph.information):
        noise = gtsam.noiseModel.Gaussian.Information(info)
        fg.add(gtsam.BetweenFactorPose2(int(a), int(b), gtsam.Pose2(*m), noise))
    return fg


def _values_2d(poses: np.ndarray) -> gtsam.Values:
    v = gtsam.Values()
    for k, p in enumerate(poses):
        v.insert(k, gtsam.Pose2(*p))
    return v


def _poses_2d(values: gtsam.Values, n: int) -> np.ndarray:
    out = np.zeros((n, 3))
    for k in range(n):
        p = values.atPose2(k)
        out[k] = (p.x(), p.y(), p.theta())
    return out


_OPTIMIZERS = {
    "lm": (gtsam.LevenbergMarquardtOptimizer, gtsam.LevenbergMarquardtParams),
    "gn": (gtsam.GaussNewtonOptimizer, gtsam.GaussNewtonParams),
}


def _optimize(kind: str, fg: gtsam.NonlinearFactorGraph, values: gtsam.Values, max_iterations: int) -> gtsam.Values:
    """GTSAM's LM (``"lm"``) or Gauss-Newton (``"gn"``) on ``fg`` from ``values``."""
    optimizer, params_type = _OPTIMIZERS[kind]
    params = params_type()
    params.setMaxIterations(max_iterations)
    return optimizer(fg, values, params).optimize()


def _with_prior_2d(fg: gtsam.NonlinearFactorGraph, pose0: np.ndarray) -> gtsam.NonlinearFactorGraph:
    g = gtsam.NonlinearFactorGraph(fg)
    g.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(*pose0), gtsam.noiseModel.Isotropic.Sigma(3, _PRIOR_SIGMA)))
    return g


def chi2_2d(graph: PoseGraph2D, poses: np.ndarray | None = None) -> float:
    """g2o chi2 F of a planar graph at ``poses`` (default: its own), computed by GTSAM."""
    poses = graph.poses if poses is None else poses
    return 2.0 * _between_graph_2d(graph).error(_values_2d(poses))


def lm_2d(graph: PoseGraph2D, poses: np.ndarray | None = None, max_iterations: int = 100) -> np.ndarray:
    """Levenberg-Marquardt from ``poses`` (default: the file's guess); returns the optimised poses."""
    poses = graph.poses if poses is None else poses
    fg = _with_prior_2d(_between_graph_2d(graph), poses[0])
    return _poses_2d(_optimize("lm", fg, _values_2d(poses), max_iterations), graph.num_poses)


def gn_2d(graph: PoseGraph2D, poses: np.ndarray | None = None, max_iterations: int = 100) -> np.ndarray:
    """Gauss-Newton from ``poses`` (default: the file's guess)."""
    poses = graph.poses if poses is None else poses
    fg = _with_prior_2d(_between_graph_2d(graph), poses[0])
    return _poses_2d(_optimize("gn", fg, _values_2d(poses), max_iterations), graph.num_poses)


def lago_2d(graph: PoseGraph2D) -> np.ndarray:
    """GTSAM's LAGO initialisation (orientations on the odometric spanning tree, then linear solves).

    GTSAM's LAGO accepts diagonal noise only, so it sees the diagonal of each information matrix; the
    LM that follows it uses the full matrices.
    """
    fg = gtsam.NonlinearFactorGraph()
    for (a, b), m, info in zip(graph.edges, graph.measurements, graph.information):
        noise = gtsam.noiseModel.Diagonal.Precisions(np.diag(info).copy())
        fg.add(gtsam.BetweenFactorPose2(int(a), int(b), gtsam.Pose2(*m), noise))
    fg = _with_prior_2d(fg, graph.poses[0])
    return _poses_2d(gtsam.lago.initialize(fg), graph.num_poses)


def shonan_rotations_2d(graph: PoseGraph2D, initial_theta: np.ndarray | None = None,
                        max_p: int = 10) -> tuple[np.ndarray, float]:
    """Shonan averaging of the rotations (GTSAM ShonanAveraging2, certifiable).

    Starts the Riemannian staircase from ``initial_theta`` or, when absent, from GTSAM's seeded random
    initialisation. Returns the angles rotated so that pose 0 keeps its angle, and the minimum
    eigenvalue of the certificate (>= about -1e-4 means the rotations are globally optimal).
    """
    factors = []
    for (a, b), m, info in zip(graph.edges, graph.measurements, graph.information):
        factors.append(gtsam.BetweenFactorPose2(int(a), int(b), gtsam.Pose2(*m),
                                                gtsam.noiseModel.Gaussian.Information(info)))
    # GTSAM's default certificate threshold (-1e-4) sometimes rejects a solution over rounding noise on
    # 1000-pose graphs; one retry at -1e-2 still tells a saddle (eigenvalues near -1) from an optimum
    for threshold in (-1e-4, -1e-2):
        params = gtsam.ShonanAveragingParameters2(gtsam.LevenbergMarquardtParams.CeresDefaults())
        params.setOptimalityThreshold(threshold)
        shonan = gtsam.ShonanAveraging2(factors, params)
        if initial_theta is None:
            initial = shonan.initializeRandomly()
        else:
            initial = gtsam.Values()
            for k, t in enumerate(initial_theta):
                initial.insert(k, gtsam.Rot2(float(t)))
        try:
            result, min_eig = shonan.run(initial, 2, max_p)
            break
        except RuntimeError:
            continue
    else:
        raise MarvoError(f"{graph.source}: Shonan averaging found no certified rotations up to p = {max_p}; "
                         "use --method lago+lm or default")
    theta = np.array([result.atRot2(k).theta() for k in range(graph.num_poses)])
    theta = theta - theta[0] + graph.poses[0, 2]
    return (theta + np.pi) % (2 * np.pi) - np.pi, float(min_eig)


def poses_from_rotations_2d(graph: PoseGraph2D, theta: np.ndarray) -> np.ndarray:
    """Full poses from angles: translations by linear least squares (translations.py)."""
    poses = np.array(graph.poses, float, copy=True)
    poses[:, 2] = theta
    return translations_given_rotations(poses, graph.edges, graph.measurements, graph.information)


# ---- SE(3) ----

def pose3(p: np.ndarray) -> gtsam.Pose3:
    """gtsam.Pose3 of ``x, y, z, qx, qy, qz, qw``."""
    return gtsam.Pose3(gtsam.Rot3.Quaternion(p[6], p[3], p[4], p[5]), gtsam.Point3(p[0], p[1], p[2]))


def pose3_to_array(p: gtsam.Pose3) -> np.ndarray:
    q = p.rotation().toQuaternion()
    t = p.translation()
    return np.array([t[0], t[1], t[2], q.x(), q.y(), q.z(), q.w()])


def _between_graph_3d(graph: PoseGraph3D) -> gtsam.NonlinearFactorGraph:
    fg = gtsam.NonlinearFactorGraph()
    P = _G2O_TO_GTSAM_6
    for (a, b), m, info in zip(graph.edges, graph.measurements, graph.information):
        noise = gtsam.noiseModel.Gaussian.Information(info[np.ix_(P, P)])
        fg.add(gtsam.BetweenFactorPose3(int(a), int(b), pose3(m), noise))
    return fg


def _values_3d(poses: np.ndarray) -> gtsam.Values:
    v = gtsam.Values()
    for k, p in enumerate(poses):
        v.insert(k, pose3(p))
    return v


def chi2_3d(graph: PoseGraph3D, poses: np.ndarray | None = None,
            extra: gtsam.NonlinearFactorGraph | None = None) -> float:
    """2 x GTSAM error of an SE(3) graph (information permuted from g2o's (t, R) to GTSAM's (R, t)),
    with the ``extra`` factors' error when given."""
    poses = graph.poses if poses is None else poses
    fg = _between_graph_3d(graph)
    if extra is not None:
        fg.push_back(extra)
    return 2.0 * fg.error(_values_3d(poses))


def _with_prior_3d(graph: PoseGraph3D, pose0: np.ndarray, extra: gtsam.NonlinearFactorGraph | None = None) -> gtsam.NonlinearFactorGraph:
    fg = _between_graph_3d(graph)
    fg.add(gtsam.PriorFactorPose3(0, pose3(pose0), gtsam.noiseModel.Isotropic.Sigma(6, _PRIOR_SIGMA)))
    if extra is not None:
        fg.push_back(extra)
    return fg


def _solve_3d(kind: str, graph: PoseGraph3D, poses, max_iterations: int, extra) -> np.ndarray:
    poses = graph.poses if poses is None else poses
    result = _optimize(kind, _with_prior_3d(graph, poses[0], extra), _values_3d(poses), max_iterations)
    return np.stack([pose3_to_array(result.atPose3(k)) for k in range(graph.num_poses)])


def gn_3d(graph: PoseGraph3D, poses: np.ndarray | None = None, max_iterations: int = 100,
          extra: gtsam.NonlinearFactorGraph | None = None) -> np.ndarray:
    """Gauss-Newton on SE(3) from ``poses`` (default: the file's guess)."""
    return _solve_3d("gn", graph, poses, max_iterations, extra)


def lm_3d(graph: PoseGraph3D, poses: np.ndarray | None = None, max_iterations: int = 100,
          extra: gtsam.NonlinearFactorGraph | None = None) -> np.ndarray:
    """Levenberg-Marquardt on SE(3) from ``poses`` (default: the file's guess)."""
    return _solve_3d("lm", graph, poses, max_iterations, extra)
