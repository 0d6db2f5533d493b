"""Keyframe front end: match each frame against the last keyframe, relative pose, keyframe selection.

Per frame the tracker gives a ``FrameTrack``: the relative pose to the keyframe (the gyro's rotation with
a 2-point RANSAC direction, or without an IMU the homography or essential matrix), its inliers, their
spatial coverage, the rotation-compensated parallax, and a tracking state:
``ok`` (enough well-spread inliers), ``degraded`` (few) or ``lost`` (no usable pose).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from scipy.spatial import cKDTree

from marvo.geometry.two_view import (refine_angle_about_axis, rotation_from_matches, sampson_px, select_two_view_model,
                                     translation_given_rotation)
from marvo.matching.refine import refine_matches_subpixel
from marvo.odometry.preprocess import contrast_normalise

OK, DEGRADED, LOST = "ok", "degraded", "lost"
#: the keypoint grid (px) at which ``FrontendConfig``'s sub-pixel window and shift hold: the learned matcher's
#: stride at its working size; a matcher whose grid is coarser in the input's pixels gets them in proportion
SUBPIXEL_REFERENCE_GRID_PX = 8.0


@dataclass
class FrontendConfig:
    """Thresholds of tracking and keyframe selection (pixels at the input resolution)."""

    ransac_px: float = 1.0  # RANSAC inlier threshold of the two-view models (Sampson error)
    min_inliers_ok: int = 60  # a track with fewer inliers is "degraded"
    min_inliers: int = 15  # below: lost
    kf_parallax_frac: float = 0.05  # rotation-compensated median parallax, fraction of the image width
    kf_min_overlap: float = 0.5  # inliers relative to the best seen against this keyframe
    kf_max_interval_s: float = 1.0  # a keyframe at least this often
    kf_min_interval_s: float = 0.1  # and at most this often
    low_parallax_px: float = 4.0  # below: the translation direction is noise, keep only the rotation
    stationary_parallax_px: float = 0.5  # below, with a pure-rotation fit: the camera did not move
    coverage_grid: tuple[int, int] = (8, 6)  # columns, rows of the grid whose occupied share is the coverage
    # a keyframe keypoint seen in two pairs is the same point within this (at least half the keypoint grid of
    # a detector-free matcher, whose image0 keypoints are grid cells and image1 keypoints refined positions,
    # so the same seabed point is never the same keypoint)
    ratio_match_px: float = 1.5
    min_ratio_points: int = 8  # points seen in both pairs needed for a scale ratio
    # where fewer meet within ratio_match_px, each point takes the depth of the nearest point of the other pair
    # within this many times that radius. In 9C water the learned pairs hold 20-40 inliers, so on the 60 s 9C
    # survey only 33 of 178 keyframes had a ratio and none from 10 to 30 s: with no scale chain the
    # accelerometer's forward bias, which the still start cannot tell from tilt, ran the speed off by 3x after
    # the turns (docs/odometry.md, "Scale ratios from few matches"); 1 turns it off
    ratio_fallback_factor: float = 3.0
    # the floor of a scale ratio's sigma (log units): the points' spread over their count underestimates it,
    # since one pair's geometry moves all its depths together (ORB's ratios on the 60 s 3C survey: right to 0.0075,
    # 83 % of their spreads under 0.003); learned matchers take learned.min_ratio_sigma
    min_ratio_sigma: float = 0.01
    # ... which holds where the two pairs' mean adaptive variance scale is at most this, and grows in
    # proportion above it; 0 keeps the floor fixed, as classical matchers do (ORB's ratios on the 60 s 7C
    # survey were right to 0.005 with the fixed 0.01, median |z| 0.45; scaled from 0.25 its SE(3) ATE went
    # 0.12 -> 0.32 %); learned matchers take learned.ratio_sigma_reference_variance
    ratio_sigma_reference_variance: float = 0.0
    # frames left unmatched in a row while the parallax predicted from the last keyframe interval says no
    # keyframe is due (the IMU carries the state; poses between keyframes are interpolated anyway); learned
    # matchers take learned.max_skipped_frames
    max_skipped_frames: int = 0
    # detector-free matches are refined to sub-pixel by Lucas-Kanade on CLAHE frames (matching/refine.py):
    # the translation direction's median error fell from 0.78 to 0.13 deg on the 7C survey's keyframe pairs
    # (python -m marvo.commands.frontend_check, docs/odometry.md). Window and shift are in pixels of a matcher
    # whose keypoint grid is SUBPIXEL_REFERENCE_GRID_PX (the learned matcher at its working size) and grow with
    # the grid: a 640x480 dive matched at 320x240 has twice the matcher's error in its own pixels
    subpixel_window_px: int = 15
    # a refinement moving a match further than this keeps the matcher's position; 2 px kept most 9C and 640x480
    # matches where the matcher put them (share within 1 working px: 0.65 / 0.84, with 6 px 0.90 / 0.94;
    # docs/odometry.md, "How far the refinement may move a match")
    subpixel_max_shift_px: float = 6.0
    # match once the predicted parallax reaches this share of the keyframe bound: the prediction (the rate of
    # the last frame matched against this keyframe, else of the last keyframe interval) was within 1 % on the
    # 7C survey's steady legs, and a frame matched short of the bound is a second match for one keyframe
    skip_parallax_margin: float = 0.97
    kf_when_degraded: bool = True  # a degraded track makes a keyframe (not sooner than kf_min_interval_s)
    # frames may be skipped after a degraded track (never after a lost one); learned matchers take
    # learned.kf_when_degraded and learned.skip_after_degraded
    skip_after_degraded: bool = False
    # with the gyro's rotation held, the matches still measure the rotation about the world's up (the yaw,
    # which gravity does not fix): refined within this many degrees of the gyro's, so that the smoother can
    # estimate the gyro's yaw-axis bias (docs/odometry.md, "The yaw the images measure"); 0 turns it off
    yaw_refine_deg: float = 0.5


@dataclass
class FrameTrack:
    """Tracking result of one frame against the current keyframe (camera axes, X_frame = R X_kf + t)."""

    state: str
    num_matches: int = 0
    num_inliers: int = 0
    inlier_confidence: float = 0.0
    coverage: float = 0.0
    parallax_px: float = 0.0
    R: np.ndarray | None = None
    t: np.ndarray | None = None
    kf_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    frame_points: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    match_ms: float = 0.0
    rotation_from_prior: bool = False  # R is the gyro's (the essential matrix's rotation disagreed)
    model: str = "none"  # the two-view model that gave R, t: essential, homography, prior-rotation, rotation
    # the rotation about ``yaw_axis`` (world up in the keyframe's camera) measured by the matches, its sigma (rad)
    yaw_sigma: float | None = None
    yaw_axis: np.ndarray | None = None


def coverage(points: np.ndarray, width: int, height: int, grid: tuple[int, int]) -> float:
    """Fraction of the cells of a ``grid`` (columns, rows) over the image that hold at least one point."""
    if len(points) == 0:
        return 0.0
    gx = np.clip((points[:, 0] / width * grid[0]).astype(int), 0, grid[0] - 1)
    gy = np.clip((points[:, 1] / height * grid[1]).astype(int), 0, grid[1] - 1)
    return len(np.unique(gy * grid[0] + gx)) / float(grid[0] * grid[1])


def rotation_compensated_parallax(p0: np.ndarray, p1: np.ndarray, R: np.ndarray, K: np.ndarray) -> float:
    """Median distance between p1 and p0 moved by the rotation alone (the infinite homography K R K^-1)."""
    if len(p0) == 0:
        return 0.0
    H = K @ R @ np.linalg.inv(K)
    q = np.c_[p0, np.ones(len(p0))] @ H.T
    q = q[:, :2] / q[:, 2:3]
    return float(np.median(np.linalg.norm(q - p1, axis=1)))


def scale_log_ratio(prev_points_j: np.ndarray, prev_depths_j: np.ndarray, points_j: np.ndarray,
                    depths_j: np.ndarray, match_px: float, min_points: int,
                    min_sigma: float = FrontendConfig.min_ratio_sigma,
                    fallback_px: float | None = None) -> tuple[float, float] | None:
    """log(s_jk / s_ij) from keyframe-j points seen in pair (i, j) and in pair (j, k), with a sigma.

    With unit baselines a point at true depth Z in j has depth Z / s_ij in the first pair and Z / s_jk in
    the second, so the ratio of the two depths is s_jk / s_ij. Median and MAD make it robust. Where fewer
    than ``min_points`` points meet within ``match_px``, a point of the second pair is paired with the
    nearest of the first within ``fallback_px`` (when given): the scene's depth near it rather than its own.
    """
    if len(prev_points_j) < min_points or len(points_j) < min_points:
        return None
    tree = cKDTree(prev_points_j)
    dist, idx = tree.query(points_j, distance_upper_bound=match_px)
    hit = np.isfinite(dist)
    if hit.sum() < min_points and fallback_px is not None and fallback_px > match_px:
        dist, idx = tree.query(points_j, distance_upper_bound=fallback_px)
        hit = np.isfinite(dist)
    if hit.sum() < min_points:
        return None
    logs = np.log(prev_depths_j[idx[hit]]) - np.log(depths_j[hit])
    med = float(np.median(logs))
    mad = float(np.median(np.abs(logs - med))) * 1.4826
    return med, max(mad / np.sqrt(hit.sum()), min_sigma)


class KeyframeTracker:
    """Matches frames against the current keyframe image and decides when the next keyframe is due."""

    def __init__(self, matcher, K: np.ndarray, width: int, height: int, config: FrontendConfig | None = None,
                 lens=None):
        """``lens``: the camera's ``LensDistortion`` when it is not pinhole; matches are found on the raw
        frames and undistorted before any geometry."""
        self.matcher = matcher
        self.lens = lens
        self.K = np.asarray(K, dtype=float)
        self.width, self.height = width, height
        cfg = config or FrontendConfig()
        grid = matcher.keypoint_grid_px(width, height) if hasattr(matcher, "keypoint_grid_px") else None
        if grid is not None:
            k = grid / SUBPIXEL_REFERENCE_GRID_PX
            window = int(round(cfg.subpixel_window_px * k)) | 1 if cfg.subpixel_window_px > 0 else 0
            cfg = replace(cfg, ratio_match_px=max(cfg.ratio_match_px, 0.5 * grid), subpixel_window_px=window,
                          subpixel_max_shift_px=cfg.subpixel_max_shift_px * k)
        self.cfg = cfg
        self.kf_image: np.ndarray | None = None
        self.parallax_rate: float | None = None  # px/s over the last keyframe interval
        self.match_rate: float | None = None  # px/s of the last frame matched against the current keyframe
        self.skipped = 0
        self.refine = grid is not None and cfg.subpixel_window_px > 0
        self.kf_gray: np.ndarray | None = None
        self._last_gray: tuple[np.ndarray, np.ndarray] | None = None  # (frame, its CLAHE grey) of the last match
        self.kf_time: float | None = None
        self.kf_id: int | None = None
        self.best_inliers = 0

    def set_keyframe(self, image: np.ndarray, t: float, kf_id: int, last_track: FrameTrack | None = None) -> None:
        """Track against ``image`` from now on; it is keyframe ``kf_id`` taken at time ``t``.

        ``last_track`` (the track that made it a keyframe) gives the parallax rate that ``wants_match``
        extrapolates."""
        if last_track is not None and self.kf_time is not None and t > self.kf_time and last_track.state != LOST:
            self.parallax_rate = last_track.parallax_px / (t - self.kf_time)
        elif last_track is not None:
            self.parallax_rate = None
        self.kf_image = image
        if not self.refine or image is None:
            self.kf_gray = None
        elif self._last_gray is not None and self._last_gray[0] is image:
            self.kf_gray = self._last_gray[1]
        else:
            self.kf_gray = contrast_normalise(image)
        self.kf_time = t
        self.match_rate = None
        self.kf_id = kf_id
        self.best_inliers = 0

    def match(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(keypoints in the keyframe (N,2), in ``image`` (N,2), confidences (N,), matcher ms): the matches the
        front end uses, refined to sub-pixel for a detector-free matcher, in pinhole pixels (undistorted)."""
        import time

        c = self.cfg
        t0 = time.perf_counter()
        m = self.matcher.match(self.kf_image, image)
        ms = (time.perf_counter() - t0) * 1e3
        k0, k1 = np.asarray(m["keypoints0"], float), np.asarray(m["keypoints1"], float)
        if self.refine and len(k0):
            gray = contrast_normalise(image)
            self._last_gray = (image, gray)  # set_keyframe(image) reuses it
            k1, _ = refine_matches_subpixel(self.kf_gray, gray, k0, k1, c.subpixel_window_px, c.subpixel_max_shift_px)
        if self.lens is not None:
            k0, k1 = self.lens.undistort(k0), self.lens.undistort(k1)
        return k0, k1, np.asarray(m["confidence"], float), ms

    def track(self, image: np.ndarray, R_prior: np.ndarray | None = None, up_kf: np.ndarray | None = None) -> FrameTrack:
        """Match ``image`` against the keyframe and estimate the relative pose (``match``, then ``pose``)."""
        return self.pose(*self.match(image), R_prior=R_prior, up_kf=up_kf)

    def pose(self, k0: np.ndarray, k1: np.ndarray, conf: np.ndarray, match_ms: float = 0.0,
             R_prior: np.ndarray | None = None, up_kf: np.ndarray | None = None) -> FrameTrack:
        """The relative pose of matches k0 (keyframe) -> k1 (frame) and the tracking state.

        With ``R_prior`` (camera axes, keyframe to frame, from the gyro) the rotation is held at it and
        only the translation direction is estimated (2-point RANSAC): over a flat seafloor the two-view
        rotation trades against the direction. With ``up_kf`` too (the world's up in the keyframe's camera)
        the rotation about that axis, which neither gravity nor the direction fixes, is then refined from
        the inliers (``refine_angle_about_axis``, within ``yaw_refine_deg``; the inliers chosen again once
        with the refined pose), and the track carries its sigma. Without it the homography or the essential matrix gives
        the pose, whichever explains the matches better (``select_two_view_model``).
        """
        c = self.cfg
        n = len(k0)
        if n < c.min_inliers:
            return FrameTrack(state=LOST, num_matches=n, match_ms=match_ms)
        R, t, inl = None, None, None
        rotation_from_prior = False
        yaw_sigma = None
        model = "none"
        if np.median(np.linalg.norm(k1 - k0, axis=1)) >= c.low_parallax_px:
            if R_prior is not None:
                # the gyro's rotation over a keyframe interval is far better than any two-view rotation
                # here (docs/odometry.md: 0.16 deg off for the homography, 3.9 deg for the essential matrix)
                R = R_prior
                t, inl = translation_given_rotation(k0, k1, R_prior, self.K, c.ransac_px)
                rotation_from_prior = True
                model = "prior-rotation"
                if up_kf is not None and c.yaw_refine_deg > 0 and t is not None and inl.sum() >= c.min_inliers:
                    R, t, inl, yaw_sigma = self._refine_yaw(k0, k1, R_prior, up_kf, t, inl)
            else:
                try:
                    two_view = select_two_view_model(k0, k1, self.K, c.ransac_px)
                except cv2.error:
                    two_view = None  # degenerate point sets (e.g. no motion at all) make OpenCV's solvers assert
                if two_view is not None:
                    R, t, model = two_view.R, two_view.t, two_view.model
                    if model == "homography":
                        # the decomposition's direction is noisy; refit it on all matches with its rotation held
                        t = translation_given_rotation(k0, k1, R, self.K, c.ransac_px)[0]
                if R is not None and t is not None:
                    # count inliers by the epipolar (Sampson) error, not by recoverPose's cheirality test,
                    # which rejects most points at small baselines where depth signs are noise
                    inl = sampson_px(k0, k1, R, t, self.K) < c.ransac_px
        if R is None or t is None:
            model = "rotation"
            # too little motion for an essential matrix: a pure rotation explains the matches
            R, inl = rotation_from_matches(k0, k1, self.K, c.ransac_px * 2.0)
            if R is not None and R_prior is not None:
                # over a flat seabed a small translation looks like a rotation, so the fitted rotation
                # absorbs it and leaves no parallax: a vehicle starting to move would read as still
                # (docs/odometry.md, "A start read as still"). The fit keeps its inliers; the gyro's rotation
                # gives the pose and the parallax
                R, t = R_prior, None
                rotation_from_prior = True
        if R is None or inl.sum() < c.min_inliers:
            return FrameTrack(state=LOST, num_matches=n, num_inliers=0 if inl is None else int(inl.sum()), match_ms=match_ms)
        p0, p1 = k0[inl], k1[inl]
        num = int(inl.sum())
        cov = coverage(p1, self.width, self.height, c.coverage_grid)
        state = OK if num >= c.min_inliers_ok else DEGRADED
        self.best_inliers = max(self.best_inliers, num)
        parallax = rotation_compensated_parallax(p0, p1, R, self.K)
        return FrameTrack(state=state, num_matches=n, num_inliers=num, inlier_confidence=float(conf[inl].sum()),
                          coverage=cov, parallax_px=parallax, R=R, t=t, kf_points=p0, frame_points=p1, match_ms=match_ms,
                          rotation_from_prior=rotation_from_prior, model=model, yaw_sigma=yaw_sigma,
                          yaw_axis=None if yaw_sigma is None else np.asarray(up_kf, float) / np.linalg.norm(up_kf))

    def _refine_yaw(self, k0, k1, R_prior, up_kf, t, inl):
        """(R, t, inliers, sigma): the gyro's rotation turned about ``up_kf`` as the matches say, the sigma from
        the fit's own residuals; the inliers are chosen again with the refined pose and the fit repeated, as
        inliers picked under the gyro's rotation lean towards it."""
        c = self.cfg
        bound = np.radians(c.yaw_refine_deg)
        angle, sigma, R, t = refine_angle_about_axis(k0[inl], k1[inl], R_prior, up_kf, self.K, t, 0.0, bound, c.ransac_px, None)
        again = sampson_px(k0, k1, R, t, self.K) < c.ransac_px
        if again.sum() >= c.min_inliers:
            inl = again
            angle, sigma, R, t = refine_angle_about_axis(k0[inl], k1[inl], R_prior, up_kf, self.K, t, angle, bound,
                                                         c.ransac_px, None)
        return R, t, inl, sigma

    def wants_match(self, t: float, last_state: str | None) -> bool:
        """Whether the frame at time ``t`` is worth matching: False while the parallax extrapolated to it stays
        under ``skip_parallax_margin`` of the keyframe bound, for at most ``max_skipped_frames`` frames in a
        row, and never after a track that was not ``ok`` (with ``skip_after_degraded``: that was lost) or near
        the longest keyframe interval. The parallax grows at the rate of the last frame matched against this
        keyframe or, before one is, of the last keyframe interval; with neither (no frame matched since the
        first keyframe) the frame is matched."""
        c = self.cfg
        dt = t - self.kf_time
        rate = self.match_rate if self.match_rate is not None else self.parallax_rate
        due = (c.max_skipped_frames <= 0 or self.skipped >= c.max_skipped_frames or rate is None
               or last_state not in ((None, OK, DEGRADED) if c.skip_after_degraded else (None, OK))
               or dt >= c.kf_max_interval_s * c.skip_parallax_margin
               or rate * dt >= c.skip_parallax_margin * c.kf_parallax_frac * self.width)
        self.skipped = 0 if due else self.skipped + 1
        return due

    def keyframe_due(self, track: FrameTrack, t: float) -> bool:
        """Keyframe policy: enough parallax, too little overlap left, too long since the last, lost, or (with
        ``kf_when_degraded``) degraded."""
        c = self.cfg
        dt = t - self.kf_time
        if dt > 0 and track.state != LOST:
            self.match_rate = track.parallax_px / dt
        if dt < c.kf_min_interval_s:
            return False
        if track.state == LOST or dt >= c.kf_max_interval_s:
            return True
        if track.parallax_px >= c.kf_parallax_frac * self.width:
            return True
        if self.best_inliers and track.num_inliers < c.kf_min_overlap * self.best_inliers:
            return True
        return c.kf_when_degraded and track.state == DEGRADED
