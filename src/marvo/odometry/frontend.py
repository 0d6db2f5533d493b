"""Keyframe front end: match each frame against the last keyframe, relative pose, keyframe selection.

Per frame the tracker gives a ``FrameTrack``: the essential-matrix relative pose to the keyframe (RANSAC,
cheirality), its inliers, their spatial coverage, the rotation-compensated parallax, and a tracking state:
``ok`` (enough well-spread inliers), ``degraded`` (few) or ``lost`` (no usable pose).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial import cKDTree

from marvo.geometry import estimate_relative_pose, rotation_angle_deg

OK, DEGRADED, LOST = "ok", "degraded", "lost"


@dataclass
class FrontendConfig:
    """Thresholds of tracking and keyframe selection (pixels at the input resolution)."""

    ransac_px: float = 1.0
    min_inliers_ok: int = 60
    min_inliers: int = 15  # below: lost
    kf_parallax_frac: float = 0.05  # rotation-compensated median parallax, fraction of the image width
    kf_min_overlap: float = 0.5  # inliers relative to the best seen against this keyframe
    kf_max_interval_s: float = 1.0
    kf_min_interval_s: float = 0.1
    low_parallax_px: float = 4.0  # below: the translation direction is noise, keep only the rotation
    stationary_parallax_px: float = 0.5  # below, with a pure-rotation fit: the camera did not move
    coverage_grid: tuple[int, int] = (8, 6)
    ratio_match_px: float = 1.5  # a keyframe keypoint seen in two pairs: same point within this
    min_ratio_points: int = 8
    prior_rotation_tol_deg: float = 0.5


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


def rotation_from_matches(k0: np.ndarray, k1: np.ndarray, K: np.ndarray, thresh_px: float):
    """(R, inlier mask) of a pure rotation b1 = R b0 (homography RANSAC, then Kabsch on the bearings)."""
    if len(k0) < 4:
        return None, None
    H, mask = cv2.findHomography(k0, k1, cv2.RANSAC, thresh_px)
    if H is None:
        return None, None
    inl = mask.ravel() > 0
    Kinv = np.linalg.inv(K)
    b0 = np.c_[k0[inl], np.ones(inl.sum())] @ Kinv.T
    b1 = np.c_[k1[inl], np.ones(inl.sum())] @ Kinv.T
    b0 /= np.linalg.norm(b0, axis=1, keepdims=True)
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    U, _, Vt = np.linalg.svd(b1.T @ b0)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt, inl


def sampson_px(k0: np.ndarray, k1: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Sampson distance of each match to the epipolar geometry E = [t]x R, in pixels."""
    Kinv = np.linalg.inv(K)
    x0 = np.c_[k0, np.ones(len(k0))] @ Kinv.T
    x1 = np.c_[k1, np.ones(len(k1))] @ Kinv.T
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    E = tx @ R
    Ex0 = x0 @ E.T
    Etx1 = x1 @ E
    num = np.sum(x1 * Ex0, axis=1) ** 2
    den = Ex0[:, 0] ** 2 + Ex0[:, 1] ** 2 + Etx1[:, 0] ** 2 + Etx1[:, 1] ** 2
    return np.sqrt(num / np.maximum(den, 1e-18)) * float(K[0, 0])


def translation_given_rotation(k0: np.ndarray, k1: np.ndarray, R: np.ndarray, K: np.ndarray, thresh_px: float,
                               iterations: int = 200, seed: int = 0):
    """(t unit, inlier mask) of X1 = R X0 + t with R known: 2-point RANSAC, SVD refit, cheirality sign.

    With R known the epipolar constraint x1 . (t x R x0) = 0 says t is orthogonal to n = R x0 x x1, so
    two matches give t = n_a x n_b, and all inliers give t as the null vector of the stacked n.
    """
    if len(k0) < 8:
        return None, None
    Kinv = np.linalg.inv(K)
    x0 = np.c_[k0, np.ones(len(k0))] @ Kinv.T
    x1 = np.c_[k1, np.ones(len(k1))] @ Kinv.T
    n = np.cross(x0 @ R.T, x1)
    rng = np.random.default_rng(seed)
    pairs = np.stack([rng.choice(len(n), 2, replace=False) for _ in range(iterations)])
    hyp = np.cross(n[pairs[:, 0]], n[pairs[:, 1]])
    norms = np.linalg.norm(hyp, axis=1)
    hyp = hyp[norms > 1e-12] / norms[norms > 1e-12, None]
    if len(hyp) == 0:
        return None, None
    # Sampson error of every match under every hypothesis at once: (hypotheses, matches)
    Rx0 = x0 @ R.T
    tx_Rx0 = np.cross(hyp[:, None, :], Rx0[None])  # E x0 = t x (R x0)
    num = np.einsum("nj,hnj->hn", x1, tx_Rx0) ** 2
    Etx1 = np.cross(x1[None], hyp[:, None, :]) @ R  # E^T x1 = R^T (x1 x t)... as rows
    den = tx_Rx0[..., 0] ** 2 + tx_Rx0[..., 1] ** 2 + Etx1[..., 0] ** 2 + Etx1[..., 1] ** 2
    err = np.sqrt(num / np.maximum(den, 1e-18)) * float(K[0, 0])
    counts = (err < thresh_px).sum(axis=1)
    best = int(np.argmax(counts))
    best_inl, best_count = err[best] < thresh_px, int(counts[best])
    if best_count < 8:
        return None, None
    _, _, Vt = np.linalg.svd(n[best_inl], full_matrices=False)
    t = Vt[-1]
    _, d1, ok = unit_baseline_depths(k0[best_inl], k1[best_inl], R, t, K)
    if ok.mean() < 0.5:
        t = -t  # most points behind the cameras: the other sign
    inl = sampson_px(k0, k1, R, t, K) < thresh_px
    return t, inl


def unit_baseline_depths(p0: np.ndarray, p1: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray):
    """Depths of triangulated points in camera 0 and camera 1 for |t| = 1, and a validity mask."""
    Kinv = np.linalg.inv(K)
    n0 = (np.c_[p0, np.ones(len(p0))] @ Kinv.T)[:, :2]
    n1 = (np.c_[p1, np.ones(len(p1))] @ Kinv.T)[:, :2]
    P0 = np.hstack([np.eye(3), np.zeros((3, 1))])
    P1 = np.hstack([R, t.reshape(3, 1)])
    Xh = cv2.triangulatePoints(P0, P1, n0.T.astype(np.float64), n1.T.astype(np.float64))
    X0 = (Xh[:3] / np.where(np.abs(Xh[3]) < 1e-12, 1e-12, Xh[3])).T
    X1 = X0 @ R.T + t
    valid = (X0[:, 2] > 1e-3) & (X1[:, 2] > 1e-3) & (X0[:, 2] < 1e3)
    return X0[:, 2], X1[:, 2], valid


def scale_log_ratio(prev_points_j: np.ndarray, prev_depths_j: np.ndarray, points_j: np.ndarray,
                    depths_j: np.ndarray, match_px: float, min_points: int) -> tuple[float, float] | None:
    """log(s_jk / s_ij) from keyframe-j points seen in pair (i, j) and in pair (j, k), with a sigma.

    With unit baselines a point at true depth Z in j has depth Z / s_ij in the first pair and Z / s_jk in
    the second, so the ratio of the two depths is s_jk / s_ij. Median and MAD make it robust.
    """
    if len(prev_points_j) < min_points or len(points_j) < min_points:
        return None
    dist, idx = cKDTree(prev_points_j).query(points_j, distance_upper_bound=match_px)
    hit = np.isfinite(dist)
    if hit.sum() < min_points:
        return None
    logs = np.log(prev_depths_j[idx[hit]]) - np.log(depths_j[hit])
    med = float(np.median(logs))
    mad = float(np.median(np.abs(logs - med))) * 1.4826
    return med, max(mad / np.sqrt(hit.sum()), 0.01)


class KeyframeTracker:
    """Matches frames against the current keyframe image and decides when the next keyframe is due."""

    def __init__(self, matcher, K: np.ndarray, width: int, height: int, config: FrontendConfig | None = None):
        self.matcher = matcher
        self.K = np.asarray(K, dtype=float)
        self.width, self.height = width, height
        self.cfg = config or FrontendConfig()
        self.kf_image: np.ndarray | None = None
        self.kf_time: float | None = None
        self.kf_id: int | None = None
        self.best_inliers = 0

    def set_keyframe(self, image: np.ndarray, t: float, kf_id: int) -> None:
        """Track against ``image`` from now on; it is keyframe ``kf_id`` taken at time ``t``."""
        self.kf_image = image
        self.kf_time = t
        self.kf_id = kf_id
        self.best_inliers = 0

    def track(self, image: np.ndarray, R_prior: np.ndarray | None = None) -> FrameTrack:
        """Match ``image`` against the keyframe and estimate the relative pose.

        ``R_prior`` (camera axes, keyframe to frame, from the gyro) settles the rotation/translation
        ambiguity of small baselines over flat seafloor: when the essential matrix's rotation disagrees
        with it, the translation is re-estimated with the rotation held at the prior.
        """
        import time

        c = self.cfg
        t0 = time.perf_counter()
        m = self.matcher.match(self.kf_image, image)
        ms = (time.perf_counter() - t0) * 1e3
        k0, k1 = np.asarray(m["keypoints0"], float), np.asarray(m["keypoints1"], float)
        conf = np.asarray(m["confidence"], float)
        n = len(k0)
        if n < c.min_inliers:
            return FrameTrack(state=LOST, num_matches=n, match_ms=ms)
        R, t, inl = None, None, None
        rotation_from_prior = False
        if np.median(np.linalg.norm(k1 - k0, axis=1)) >= c.low_parallax_px:
            try:
                rel = estimate_relative_pose(k0, k1, self.K, self.K, thresh_px=c.ransac_px)
            except cv2.error:
                rel = None  # degenerate point sets (e.g. no motion at all) make OpenCV's solver assert
            if rel is not None:
                # count inliers by the epipolar (Sampson) error, not by recoverPose's cheirality test,
                # which rejects most points at small baselines where depth signs are noise
                R, t = rel.R, rel.t
                inl = sampson_px(k0, k1, R, t, self.K) < c.ransac_px
            if R_prior is not None and (R is None or rotation_angle_deg(R_prior.T @ R) > c.prior_rotation_tol_deg):
                R = R_prior
                t, inl = translation_given_rotation(k0, k1, R_prior, self.K, c.ransac_px)
                rotation_from_prior = True
        if R is None or t is None:
            # too little motion for an essential matrix: a pure rotation explains the matches
            R, inl = rotation_from_matches(k0, k1, self.K, c.ransac_px * 2.0)
        if R is None or inl.sum() < c.min_inliers:
            return FrameTrack(state=LOST, num_matches=n, num_inliers=0 if inl is None else int(inl.sum()), match_ms=ms)
        p0, p1 = k0[inl], k1[inl]
        num = int(inl.sum())
        cov = coverage(p1, self.width, self.height, c.coverage_grid)
        state = OK if num >= c.min_inliers_ok else DEGRADED
        self.best_inliers = max(self.best_inliers, num)
        parallax = rotation_compensated_parallax(p0, p1, R, self.K)
        return FrameTrack(state=state, num_matches=n, num_inliers=num, inlier_confidence=float(conf[inl].sum()),
                          coverage=cov, parallax_px=parallax, R=R, t=t, kf_points=p0, frame_points=p1, match_ms=ms,
                          rotation_from_prior=rotation_from_prior)

    def keyframe_due(self, track: FrameTrack, t: float) -> bool:
        """Keyframe policy: enough parallax, too little overlap left, too long since the last, or degrading."""
        c = self.cfg
        dt = t - self.kf_time
        if dt < c.kf_min_interval_s:
            return False
        if track.state == LOST or dt >= c.kf_max_interval_s:
            return True
        if track.parallax_px >= c.kf_parallax_frac * self.width:
            return True
        if self.best_inliers and track.num_inliers < c.kf_min_overlap * self.best_inliers:
            return True
        return track.state == DEGRADED
