"""Classical pose-graph solvers through GTSAM: Gauss-Newton, Levenberg-Marquardt, LAGO, chordal rotation
initialisation, LM on the rotations alone, Shonan averaging and its certificate, on SE(2) and SE(3), and
the translations given the rotations.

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
from marvo.pgo.se2 import rotation_matrices, wrap_angle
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


def _rot2_values(theta: np.ndarray) -> gtsam.Values:
    v = gtsam.Values()
    for k, t in enumerate(theta):
        v.insert(k, gtsam.Rot2(float(t)))
    return v


def _son_values(rotations) -> gtsam.Values:
    """SO(d) matrices as the ``SOn`` values that Shonan's certificate reads."""
    v = gtsam.Values()
    for k, R in enumerate(rotations):
        v.insert(k, gtsam.SOn.FromMatrix(np.asarray(R, float)))
    return v


#: From a warm start each level of Shonan's staircase only has to reach the stationary point that the
#: certificate is read at, and LM over the full poses follows: relative error tolerance and iterations of
#: that level's LM (GTSAM's Ceres defaults otherwise). On M3500 + 0.3 rad the warm staircase took 4.2 s with
#: the defaults and 3.0 s with these, to the same F after LM (10471.946) and minimum eigenvalue -1.3e-5
#: (docs/pgo.md, "The default").
WARM_LEVEL_LM = (1e-4, 20)


def _shonan_parameters(cls, threshold: float, warm: bool):
    lm = gtsam.LevenbergMarquardtParams.CeresDefaults()
    if warm:
        lm.setRelativeErrorTol(WARM_LEVEL_LM[0])
        lm.setMaxIterations(WARM_LEVEL_LM[1])
    params = cls(lm)
    params.setOptimalityThreshold(threshold)
    return params


def _shonan_2d(graph: PoseGraph2D, threshold: float, warm: bool = False) -> gtsam.ShonanAveraging2:
    factors = [gtsam.BetweenFactorPose2(int(a), int(b), gtsam.Pose2(*m), gtsam.noiseModel.Gaussian.Information(info))
               for (a, b), m, info in zip(graph.edges, graph.measurements, graph.information)]
    return gtsam.ShonanAveraging2(factors, _shonan_parameters(gtsam.ShonanAveragingParameters2, threshold, warm))


def certificate_scale(graph: PoseGraph2D | PoseGraph3D) -> float:
    """The scale of Shonan's certificate matrix: the mean over poses of the summed rotation precisions
    (SE-Sync's kappa) of the edges at the pose, i.e. the mean diagonal of the connection Laplacian."""
    from marvo.pgo.sesync import sesync_weights

    kappa, _ = sesync_weights(graph)
    return float(2.0 * kappa.sum() / graph.num_poses)


#: The default's certificate gate passes when Shonan's minimum eigenvalue at the chordal rotations is
#: >= -CERTIFICATE_TOLERANCE x certificate_scale. Relative, because the eigenvalue scales with the
#: precisions. Measured (docs/pgo.md): -2.6e-6 at worst where the chordal start reached the best F,
#: -0.22 on M3500 + 0.3 rad where it did not; a Shonan staircase from a random start stopped at -9.4e-5 on a
#: point that was not optimal, hence the margin.
CERTIFICATE_TOLERANCE = 1e-5
#: Shonan's staircase from a warm start (the chordal rotations) stops at >= -WARM_SHONAN_TOLERANCE x scale:
#: from there it ended at -1.15e-5 on M3500 + 0.3 rad, at the best F measured (10471.9), in one pass.
WARM_SHONAN_TOLERANCE = 1e-4
#: from GTSAM's random start the staircase keeps its absolute default first and retries once looser
#: (unchanged from before the chordal default: these gave shonan+lm's F in BENCHMARKS.md)
RANDOM_START_THRESHOLDS = (-1e-4, -1e-2)


def rotation_certificate_2d(graph: PoseGraph2D, theta: np.ndarray) -> float:
    """Shonan's minimum eigenvalue (GTSAM ``ShonanAveraging2.computeMinEigenValue``) at the angles ``theta``,
    divided by ``certificate_scale``: >= -CERTIFICATE_TOLERANCE when ``theta`` is a global optimum of
    the rotation averaging problem (once ``theta`` is a stationary point of it; see ``refine_rotations_2d``)."""
    scale = certificate_scale(graph)
    shonan = _shonan_2d(graph, -CERTIFICATE_TOLERANCE * scale)  # the threshold plays no part here
    return float(shonan.computeMinEigenValue(_son_values(rotation_matrices(theta)))) / scale


def _staircase(graph, make, initial_values, random: bool, min_p: int, max_p: int):
    """GTSAM's Riemannian staircase (``run``) with our thresholds: one pass at the warm tolerance from a
    warm start; from a random start the absolute thresholds in turn."""
    scale = certificate_scale(graph)
    thresholds = RANDOM_START_THRESHOLDS if random else (-WARM_SHONAN_TOLERANCE * scale,)
    for threshold in thresholds:
        shonan = make(graph, threshold, not random)
        try:
            result, min_eig = shonan.run(shonan.initializeRandomly() if random else initial_values, min_p, max_p)
            return result, float(min_eig) / scale
        except RuntimeError:
            continue
    raise MarvoError(f"{graph.source}: Shonan averaging found no certified rotations up to p = {max_p}; "
                     "use --method chordal+lm or default")


def shonan_rotations_2d(graph: PoseGraph2D, initial_theta: np.ndarray | None = None,
                        max_p: int = 10) -> tuple[np.ndarray, float]:
    """Shonan averaging of the rotations (GTSAM ShonanAveraging2, certifiable).

    Starts the Riemannian staircase from ``initial_theta`` or, when absent, from GTSAM's seeded random
    initialisation (thresholds: ``_staircase``). Returns the angles rotated so that pose 0 keeps its
    angle, and the certificate's minimum eigenvalue over ``certificate_scale``.
    """
    initial = None if initial_theta is None else _rot2_values(initial_theta)
    result, min_eig = _staircase(graph, _shonan_2d, initial, initial_theta is None, 2, max_p)
    theta = np.array([result.atRot2(k).theta() for k in range(graph.num_poses)])
    theta = theta - theta[0] + graph.poses[0, 2]
    return wrap_angle(theta), min_eig


def chordal_rotations_2d(graph: PoseGraph2D) -> np.ndarray:
    """Angles from GTSAM's chordal relaxation (``InitializePose3.initializeOrientations``: a linear least
    squares over unconstrained 3x3 matrices, projected to SO(3)), run on the planar graph embedded in SE(3)
    (rotations about z; the rotation precision is the yaw information). For planar rotations the relaxation
    keeps the z axis, so the yaw of each result is the planar chordal estimate. Pose 0 keeps its angle."""
    fg = gtsam.NonlinearFactorGraph()
    for (a, b), m, info in zip(graph.edges, graph.measurements, graph.information):
        info6 = np.eye(6)
        info6[:3, :3] *= info[2, 2]  # GTSAM's Pose3 tangent is (R, t); only the rotation precision is read
        fg.add(gtsam.BetweenFactorPose3(int(a), int(b), gtsam.Pose3(gtsam.Rot3.Rz(m[2]), gtsam.Point3(m[0], m[1], 0.0)),
                                        gtsam.noiseModel.Gaussian.Information(info6)))
    fg.add(gtsam.PriorFactorPose3(0, gtsam.Pose3(gtsam.Rot3.Rz(graph.poses[0, 2]), gtsam.Point3(0, 0, 0)),
                                  gtsam.noiseModel.Isotropic.Sigma(6, _PRIOR_SIGMA)))
    rotations = gtsam.InitializePose3.initializeOrientations(fg)
    R = np.stack([rotations.atRot3(k).matrix() for k in range(graph.num_poses)])
    return np.arctan2(R[:, 1, 0], R[:, 0, 0])


def refine_rotations_2d(graph: PoseGraph2D, theta: np.ndarray, max_iterations: int = 100) -> np.ndarray:
    """LM on the rotations alone (GTSAM ``BetweenFactorRot2``, yaw information) from ``theta``: a
    stationary point of rotation averaging near ``theta``, where Shonan's certificate means something."""
    fg = gtsam.NonlinearFactorGraph()
    for (a, b), m, info in zip(graph.edges, graph.measurements, graph.information):
        fg.add(gtsam.BetweenFactorRot2(int(a), int(b), gtsam.Rot2(m[2]), gtsam.noiseModel.Isotropic.Precision(1, info[2, 2])))
    fg.add(gtsam.PriorFactorRot2(0, gtsam.Rot2(float(theta[0])), gtsam.noiseModel.Isotropic.Sigma(1, _PRIOR_SIGMA)))
    result = _optimize("lm", fg, _rot2_values(theta), max_iterations)
    return np.array([result.atRot2(k).theta() for k in range(graph.num_poses)])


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


def gnc_weights_3d(graph: PoseGraph3D, uncertain: np.ndarray, poses: np.ndarray | None = None,
                   extra: gtsam.NonlinearFactorGraph | None = None, probability: float = 0.99) -> np.ndarray:
    """(E,) weights in [0, 1] of the graph's edges from GTSAM's graduated non-convexity with a truncated least
    squares loss (Yang et al. 2020, "Graduated Non-Convexity for Robust Spatial Perception"): the edges not
    ``uncertain`` (and ``extra``) are known inliers, an uncertain edge is an inlier while its chi2 stays
    below its dimension's chi-square quantile at ``probability``. Weight 1 marks an inlier, 0 an outlier."""
    uncertain = np.asarray(uncertain, bool)
    poses = graph.poses if poses is None else poses
    if not uncertain.any():
        return np.ones(len(graph.edges))
    fg = _with_prior_3d(graph, poses[0], extra)
    params = gtsam.GncLMParams(gtsam.LevenbergMarquardtParams())
    params.setLossType(gtsam.GncLossType.TLS)
    # the edges come first in the factor graph, then the prior and the extra factors
    params.setKnownInliers([k for k in range(fg.size()) if k >= len(uncertain) or not uncertain[k]])
    optimizer = gtsam.GncLMOptimizer(fg, _values_3d(poses), params)
    optimizer.setInlierCostThresholdsAtProbability(probability)
    optimizer.optimize()
    return np.asarray(optimizer.getWeights(), float)[: len(uncertain)]


def _rotation_information_3d(info: np.ndarray) -> np.ndarray:
    """The rotation block of a g2o (t, R)-ordered SE(3) information."""
    return info[3:, 3:]


def _rot3_values(rotations: np.ndarray) -> gtsam.Values:
    v = gtsam.Values()
    for k, R in enumerate(rotations):
        v.insert(k, gtsam.Rot3(np.asarray(R, float)))
    return v


def _rotations_of(values: gtsam.Values, n: int) -> np.ndarray:
    return np.stack([values.atRot3(k).matrix() for k in range(n)])


def _gauge_rotations_3d(graph: PoseGraph3D, rotations: np.ndarray) -> np.ndarray:
    """``rotations`` turned as a whole so that pose 0 keeps its rotation from the file."""
    R0 = pose3(graph.poses[0]).rotation().matrix()
    return np.einsum("ab,nbc->nac", R0 @ rotations[0].T, rotations)


def chordal_rotations_3d(graph: PoseGraph3D) -> np.ndarray:
    """(N, 3, 3) rotations from GTSAM's chordal relaxation (``InitializePose3.initializeOrientations``),
    pose 0 held at its rotation."""
    fg = _with_prior_3d(graph, graph.poses[0])
    return _gauge_rotations_3d(graph, _rotations_of(gtsam.InitializePose3.initializeOrientations(fg), graph.num_poses))


def refine_rotations_3d(graph: PoseGraph3D, rotations: np.ndarray, max_iterations: int = 100) -> np.ndarray:
    """LM on the rotations alone (GTSAM ``BetweenFactorRot3`` with each edge's rotation information block)."""
    fg = gtsam.NonlinearFactorGraph()
    for (a, b), m, info in zip(graph.edges, graph.measurements, graph.information):
        fg.add(gtsam.BetweenFactorRot3(int(a), int(b), pose3(m).rotation(),
                                       gtsam.noiseModel.Gaussian.Information(_rotation_information_3d(info))))
    fg.add(gtsam.PriorFactorRot3(0, gtsam.Rot3(rotations[0]), gtsam.noiseModel.Isotropic.Sigma(3, _PRIOR_SIGMA)))
    return _rotations_of(_optimize("lm", fg, _rot3_values(rotations), max_iterations), graph.num_poses)


def _shonan_3d(graph: PoseGraph3D, threshold: float, warm: bool = False) -> gtsam.ShonanAveraging3:
    from marvo.pgo.sesync import sesync_weights

    kappa, _ = sesync_weights(graph)
    measurements = [gtsam.BinaryMeasurementRot3(int(a), int(b), pose3(m).rotation(),
                                                gtsam.noiseModel.Isotropic.Precision(3, float(k)))
                    for (a, b), m, k in zip(graph.edges, graph.measurements, kappa)]
    return gtsam.ShonanAveraging3(measurements, _shonan_parameters(gtsam.ShonanAveragingParameters3, threshold, warm))


def rotation_certificate_3d(graph: PoseGraph3D, rotations: np.ndarray) -> float:
    """As ``rotation_certificate_2d``, with GTSAM's ShonanAveraging3 (SE-Sync's kappa as each edge's
    isotropic rotation precision)."""
    scale = certificate_scale(graph)
    shonan = _shonan_3d(graph, -CERTIFICATE_TOLERANCE * scale)
    return float(shonan.computeMinEigenValue(_son_values(rotations))) / scale


def shonan_rotations_3d(graph: PoseGraph3D, initial: np.ndarray | None = None, max_p: int = 10) -> tuple[np.ndarray, float]:
    """Shonan averaging of the rotations (GTSAM ShonanAveraging3) from ``initial`` (N, 3, 3) or a random
    start; the rotations (pose 0 kept) and the scaled minimum eigenvalue, as ``shonan_rotations_2d``."""
    start = None if initial is None else _rot3_values(initial)
    result, min_eig = _staircase(graph, _shonan_3d, start, initial is None, 3, max_p)
    return _gauge_rotations_3d(graph, _rotations_of(result, graph.num_poses)), min_eig


def poses_from_rotations_3d(graph: PoseGraph3D, rotations: np.ndarray) -> np.ndarray:
    """(N, 7) poses with ``rotations`` and the translations by linear least squares (each edge says
    ``t_j - t_i = R_i t_ij``, weighted by its translation information turned into the world frame; pose 0's
    translation held), solved by GTSAM's sparse elimination."""
    lin = gtsam.GaussianFactorGraph()
    unit = gtsam.noiseModel.Unit.Create(3)
    for (a, b), m, info in zip(graph.edges, graph.measurements, graph.information):
        Ri = rotations[a]
        W = Ri @ info[:3, :3] @ Ri.T
        LT = np.linalg.cholesky(W).T  # W = L L^T: L^T whitens
        lin.add(gtsam.JacobianFactor(int(a), -LT, int(b), LT, LT @ (Ri @ m[:3]), unit))
    lin.add(gtsam.JacobianFactor(0, np.eye(3) / _PRIOR_SIGMA, graph.poses[0, :3] / _PRIOR_SIGMA, unit))
    t = lin.optimize()
    out = np.zeros((graph.num_poses, 7))
    for k in range(graph.num_poses):
        out[k] = pose3_to_array(gtsam.Pose3(gtsam.Rot3(rotations[k]), gtsam.Point3(*t.at(k))))
    return out
