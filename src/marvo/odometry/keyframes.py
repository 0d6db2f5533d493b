"""Keyframe bookkeeping and the conversion of a frame track into a visual constraint.

The adaptive covariance of the paper lives here: a constraint's variance grows as its confidence-weighted
inlier count and its inliers' spatial coverage shrink, so clear, well-spread frames dominate the graph
and murky or one-sided frames are down-weighted automatically.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from marvo.geometry.two_view import unit_baseline_depths
from marvo.odometry.frontend import LOST, FrameTrack, FrontendConfig, scale_log_ratio
from marvo.odometry.smoother import VisualConstraint

@dataclass
class ConstraintConfig:
    """The adaptive covariance of a visual constraint (Sec. 5.2): base sigmas and what scales them."""

    reference_inliers: float = 150.0  # confidence-weighted inlier count at which the base sigmas hold
    reference_coverage: float = 0.5  # share of the coverage grid's cells with inliers at which they hold
    base_sigma_rot_deg: float = 0.3  # rotation of a two-view pose
    base_sigma_dir_deg: float = 2.0  # angular error of its translation direction
    # variance scales past these bounds carry no more information (or are no better) than the bounds
    variance_scale_min: float = 0.25
    variance_scale_max: float = 400.0  # (see variance_scale_min)
    rotation_from_prior_inflation: float = 10.0  # a rotation taken from the gyro is no visual measurement: weak
    # the yaw the matches measure (FrameTrack.yaw_sigma) is trusted to this multiple of its fit's sigma: against
    # the truth its errors were 1.1-1.5 sigma on the 60 s 7C survey's keyframe pairs, 1.7 on the 9C survey's
    yaw_sigma_inflation: float = 2.0
    min_sigma_yaw_deg: float = 0.005  # its floor: a fit of many matches is no better than the model they follow
    reference_parallax_px: float = 10.0  # a shorter baseline's direction is worse in proportion
    min_predicted_motion_m: float = 0.05  # shorter IMU-predicted displacements cannot tell a flipped direction


def adaptive_variance_scale(inlier_confidence: float, coverage: float, cfg: ConstraintConfig | None = None) -> float:
    """Variance multiplier, inversely proportional to the weighted inlier count and to the coverage."""
    c = cfg or ConstraintConfig()
    n = max(inlier_confidence, 1.0)
    cov = max(coverage, 1e-2)
    return float(np.clip((c.reference_inliers / n) * (c.reference_coverage / cov), c.variance_scale_min, c.variance_scale_max))


@dataclass
class _PairPoints:
    """Inliers of a constraint in its newer keyframe with their unit-baseline depths (scale propagation)."""

    points: np.ndarray
    depths: np.ndarray


@dataclass
class KeyframeLog:
    """Keyframe ids, frames and times in order, the per-keyframe log rows, and the last constraint."""

    ids: list[int] = field(default_factory=list)
    frames: list[int] = field(default_factory=list)
    times: list[float] = field(default_factory=list)
    rows: list[dict] = field(default_factory=list)
    backend_ms: list[float] = field(default_factory=list)
    last_constraint: VisualConstraint | None = None
    last_points: _PairPoints | None = None
    constraints: list[VisualConstraint] = field(default_factory=list)
    constraint_cfg: ConstraintConfig = field(default_factory=ConstraintConfig)

    def add(self, k: int, frame: int, t: float, track: FrameTrack, cons: VisualConstraint | None, smoother,
            backend_ms: float | None = None) -> None:
        self.ids.append(k)
        self.frames.append(frame)
        self.times.append(t)
        if backend_ms is not None:
            self.backend_ms.append(backend_ms)
        if cons is not None:
            self.constraints.append(cons)
        est = smoother.estimates.get(k)
        self.rows.append({
            "keyframe": k, "frame": frame, "t": t, "state": track.state, "matches": track.num_matches,
            "inliers": track.num_inliers, "coverage": round(track.coverage, 4),
            "parallax_px": round(track.parallax_px, 2),
            "covariance_scale": None if cons is None else round(cons.variance_scale, 4),
            "direction_used": None if cons is None else cons.use_direction,
            "yaw_sigma_deg": None if cons is None or cons.sigma_yaw is None else round(float(np.degrees(cons.sigma_yaw)), 5),
            "scale_log_ratio": None if cons is None or cons.log_ratio is None else round(cons.log_ratio, 5),
            "scale_ratio_sigma": None if cons is None or cons.log_ratio is None else round(cons.ratio_sigma, 5),
            # the constraint's older keyframe and its unit-baseline median depth: the loop search's scene
            # distance (loop_closure.scene_distances), also when loops are replayed from this log
            "constraint_from": None if cons is None else cons.kf_i,
            "median_depth": None if cons is None or cons.median_depth is None else round(cons.median_depth, 5),
            "match_ms": round(track.match_ms, 2), "backend_ms": None if backend_ms is None else round(backend_ms, 3),
            "position": None if est is None else [round(float(v), 5) for v in np.asarray(est.pose.translation())],
        })


def make_constraint(track: FrameTrack, k_prev: int, k: int, kf: KeyframeLog, K: np.ndarray,
                    cfg: FrontendConfig, u_predicted: np.ndarray | None = None) -> VisualConstraint | None:
    """The visual constraint of keyframe k against k_prev from the frame's track, or None when lost.

    ``u_predicted`` is the IMU-predicted displacement of camera k in camera k_prev (metres); a measured
    direction pointing away from a confident prediction is a flipped essential-matrix solution, and its
    direction is dropped (the rotation is kept).
    """
    if track.state == LOST or track.R is None:
        kf.last_constraint, kf.last_points = None, None
        return None
    cc = kf.constraint_cfg
    var = adaptive_variance_scale(track.inlier_confidence, track.coverage, cc)
    sd = float(np.sqrt(var))
    # a rotation taken from the gyro is no independent visual measurement: keep it weak
    rot_sd = sd * (cc.rotation_from_prior_inflation if track.rotation_from_prior else 1.0)
    # the track maps keyframe into frame (X_k = R X_prev + t); the factor wants camera k seen from k_prev
    R_ij = track.R.T
    has_direction = track.t is not None and track.parallax_px >= cfg.low_parallax_px
    u_ij = -track.R.T @ track.t if track.t is not None else np.array([0.0, 0.0, 1.0])
    if has_direction and u_predicted is not None and np.linalg.norm(u_predicted) > cc.min_predicted_motion_m:
        has_direction = float(np.dot(u_ij, u_predicted)) > 0.0
    cons = VisualConstraint(kf_i=k_prev, kf_j=k, R_ij=R_ij, u_ij=u_ij, sigma_rot=np.radians(cc.base_sigma_rot_deg) * rot_sd,
                            sigma_dir=np.radians(cc.base_sigma_dir_deg) * sd
                            * max(1.0, cc.reference_parallax_px / max(track.parallax_px, 1e-3)),
                            use_direction=has_direction,
                            stationary=track.t is None and track.parallax_px < cfg.stationary_parallax_px,
                            variance_scale=var)
    if track.yaw_sigma is not None:
        # the factor's rotation error lives in camera k (R_ij = R_meas Exp(e)): the axis, up in camera k_prev,
        # seen from camera k
        cons.sigma_yaw = max(track.yaw_sigma * cc.yaw_sigma_inflation, np.radians(cc.min_sigma_yaw_deg))
        cons.yaw_axis = track.R @ track.yaw_axis
    points = None
    if cons.use_direction:
        d_prev, d_new, ok = unit_baseline_depths(track.kf_points, track.frame_points, track.R, track.t, K)
        prev = kf.last_points
        if prev is not None and kf.last_constraint is not None and kf.last_constraint.kf_j == k_prev:
            floor = cfg.min_ratio_sigma
            if cfg.ratio_sigma_reference_variance > 0:
                mean_var = 0.5 * (var + kf.last_constraint.variance_scale)
                floor *= max(1.0, mean_var / cfg.ratio_sigma_reference_variance)
            ratio = scale_log_ratio(prev.points, prev.depths, track.kf_points[ok], d_prev[ok],
                                    cfg.ratio_match_px, cfg.min_ratio_points, floor,
                                    cfg.ratio_match_px * cfg.ratio_fallback_factor)
            if ratio is not None:
                cons.log_ratio, cons.ratio_sigma = ratio
                cons.previous_constraint = id(kf.last_constraint)
        points = _PairPoints(points=track.frame_points[ok], depths=d_new[ok])
        if ok.any():
            cons.median_depth = float(np.median(d_new[ok]))
    kf.last_constraint, kf.last_points = (cons, points) if points is not None else (None, None)
    return cons
