"""Loop closures among keyframes: candidates from the estimated positions ranked by appearance, verified
by the matcher, two-view geometry and, where the images cannot say more, consistency with the estimate.

The rotation of a loop edge is measured where the images measure it: roll and pitch come from the
estimate, which gravity holds, and the yaw, which the gyro lets drift, from the matches
(``rotation = "yaw"``, ``geometry.two_view.rotation_about_axis``), with the sigma of its own fit. The
matches give a translation *direction*; the loop edge takes its length from the current estimate and gets a
weak information along that direction, so the edge corrects the drift across the direction (and in yaw)
without pretending to know the distance.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from marvo.errors import MarvoError
from marvo.geometry import angle_between_deg, estimate_relative_pose, rotation_angle_deg
from marvo.geometry.two_view import rotation_about_axis, sampson_px, translation_given_rotation, unit_baseline_depths
from marvo.odometry.lie import axis_information

#: a homography with at least this fraction of the essential matrix's inliers means a planar scene
PLANAR_INLIER_RATIO = 0.8

log = logging.getLogger("marvo.odometry")


#: ``LoopConfig.candidate_rank``'s values
CANDIDATE_RANKS = ("appearance", "overlap")


@dataclass
class LoopConfig:
    """Loop candidates, their verification and the information of a loop edge."""

    # keyframes closer than this (estimated camera positions) are candidates: the 60 s 7C survey's legs
    # run 2.2 m apart at 2.9 m altitude (45 % footprint overlap), which 1.5 m never reached
    radius_m: float = 3.0
    min_time_gap_s: float = 15.0  # a revisit, not the previous few keyframes
    max_candidates: int = 40  # verification costs a match each
    # images whose detections the matcher keeps while the candidates are verified, so a keyframe in several
    # candidates is detected once (a learned matcher encodes each pair together for loops and keeps none)
    cache_images: int = 16
    # a candidate must be able to be a revisit: by the estimate, keyframe j sees at least this share of keyframe
    # i's view (a plane at i's median scene distance). On a lit 9C survey at 1.5 m altitude every loop the search
    # took joined legs 2.7-2.9 m apart whose views do not overlap at all (matches on the lamps' fixed light
    # pattern): ORB 2 loops, both wrong, SE(3) ATE 0.22 -> 0.34 % (docs/odometry.md, "Loops between views that
    # cannot overlap")
    min_predicted_overlap: float = 0.1
    # which older keyframe is each keyframe's candidate, and which candidates stay under ``max_candidates``:
    # "appearance", the best thumbnail score; "overlap", the largest predicted overlap (``predicted_overlap``;
    # thumbnails break ties, and decide where no overlap can be predicted). "overlap" closed every true revisit
    # of three bench surveys (recall 0.14-0.62 -> 1.00) but moved SE(3) ATE either way, a held-out 3C survey's
    # 0.019 -> 0.034 m: docs/odometry.md, "Loop candidates by predicted overlap"
    candidate_rank: str = "appearance"
    # besides those, up to this many revisits: a keyframe's older keyframe with the largest predicted overlap,
    # at least ``revisit_overlap``, where that is not already its candidate (most overlap first). With the
    # learned front end the true revisits closed went 0.14-0.67 -> 0.71-1.00 on five surveys and loops, and
    # keyframe SE(3) ATE moved by +0.0004 m at worst over ten dives (docs/odometry.md, "Loop candidates by
    # predicted overlap")
    max_revisit_candidates: int = 20
    revisit_overlap: float = 0.5  # the predicted share of the view that makes a revisit candidate
    min_inliers: int = 25  # a loop needs this many inliers of the held-rotation direction RANSAC
    # classical matchers verify loops with mutual nearest neighbours only (no ratio test): across survey
    # legs the ratio test leaves 8-42 ORB matches, and with the rotation held by the estimate the 2-point
    # direction RANSAC finds 29-63 inliers among the ~400 mutual matches (docs/odometry.md)
    classical_ratio: float = 1.0
    max_rotation_error_deg: float = 10.0  # measured-rotation loops: against the estimate's
    # ripples and pipes give consistent false matches whose direction is 20-150 deg off (eval.loop_check)
    max_direction_error_deg: float = 15.0
    min_baseline_for_direction_m: float = 0.2  # a shorter revisit says "same place", with no direction
    sigma_rot_rad: float = float(np.radians(1.0))  # loop edge rotation sigma (roll and pitch in "yaw" mode)
    sigma_dir_rad: float = float(np.radians(2.0))  # loop edge direction sigma
    # "yaw": roll and pitch from the estimate (gravity), the yaw measured by the matches; "estimate": the
    # edge keeps the smoother's relative rotation (gyro + vision) and refits only the direction with it held;
    # "measured": the loop's own essential/homography rotation (docs/odometry.md, "Loops that measure yaw")
    rotation: str = "yaw"
    max_yaw_correction_deg: float = 10.0  # "yaw": the yaw drift searched, +- this
    yaw_step_deg: float = 2.0  # "yaw": grid step of that search, before its refinement within a step
    min_sigma_yaw_deg: float = 0.1  # "yaw": floor of the measured yaw's sigma (lens, rolling shutter, scene)
    # "yaw": a loop whose inliers are fewer than this share of its matches keeps the estimate's rotation. On
    # the 60 s 7C survey's cross-leg revisits (2.5 m apart, headings reversed) ORB kept 7-15 % of its matches
    # and the learned matcher 24-34 %, and their yaw was 0.2-5.9 and 0.9-3.1 deg off; on the 60 s 7C loop's
    # revisits both kept 94-100 %, 0.07-0.17 deg off (docs/odometry.md, "Loops that measure yaw")
    min_yaw_inlier_share: float = 0.6
    # "yaw": the estimate's offset between the two keyframes may be off by this share of the path flown
    # between them, so a yaw-measured loop's direction must agree with the estimate's only within the angle
    # that drift allows (ungated where the drift may exceed the offset): on the 60 s 7C loop the learned
    # front end's one loop across passes (2.7 m, 81 deg off) then goes, the 38 revisits 0.06-0.46 m apart stay
    drift_per_path: float = 0.03
    # periodic seabeds (ripples) give a second consensus of matches shifted by a wavelength: when the matches
    # that miss the measured direction hold another direction that the check below would accept too, with at
    # least this share of the measured one's inliers and more than ``ambiguous_apart_deg`` away, the images
    # cannot tell the two apart and the loop is refused. On the 5-minute 7C survey 8 of 25 loops had such a
    # rival (56-84 % of the inliers, 6-21 deg away), and in 4 of them the rival was the true direction
    # (docs/odometry.md, "Loops over a long survey")
    ambiguous_share: float = 0.5
    ambiguous_apart_deg: float = 4.0  # ... and more than this far from the measured direction
    # matches shifted along the baseline fit the epipolar geometry of a slightly wrong direction as points at
    # another depth: the loop's inliers triangulated at the estimate's baseline must lie at keyframe i's own
    # scene distance within this factor (widened by the drift allowed, ``drift_per_path``; not checked where
    # that drift may exceed the estimate's offset, as the direction check is not). On the bench's
    # 60 s 7C survey (seed 3) the learned front end's correct cross-leg loops triangulated at 1.00-1.02 of
    # it, its three loops whose matches were 150-170 px off the truth at 2.2-5.8, two of them accepted
    # 9-10 deg off in direction: SE(3) ATE 0.070 -> 0.103 m (docs/odometry.md, "Loops whose matches slid along
    # the baseline")
    max_structure_ratio: float = 1.5
    # a revisit across survey legs overlaps by a third of the view, and a learned matcher shown the whole of both
    # images matches the rest as well, wrongly: on the bench's 60 s 7C survey (seed 3) a median 6 % of its
    # matches on such candidates were within 3 px of the truth, 5 of 46 verified. Each image is therefore
    # matched with what lies outside the estimate's predicted overlap (keyframe i's scene plane seen from j,
    # widened by this margin and by the drift allowed, ``drift_per_path``) filled with its mean colour, and
    # matches there are dropped: a median 60 % within 3 px, 40 of 46 verified (docs/odometry.md, "Loops across
    # survey legs: the predicted overlap")
    mask_outside_overlap: bool = True
    overlap_margin_px: float = 16.0  # px: the least the predicted overlap is widened by, each side
    # "yaw": a loop whose views overlap by less than this share (predicted, as for the mask) keeps the estimate's
    # rotation. Across a narrow strip a turn about the optical axis looks like a sideways shift: on that survey the
    # two loops over 1 deg off (2.0 and 4.0 deg) were the two at 16 % overlap, of 34 (docs/odometry.md, "Loops
    # across survey legs: the predicted overlap")
    min_yaw_overlap: float = 0.25


@dataclass
class LoopClosure:
    """Edge from keyframe list position i (older) to j: T_ij is camera j in camera i (4,4).

    ``information`` is 6x6 in the g2o order (x, y, z, rx, ry, rz).
    """

    i: int
    j: int
    T_ij: np.ndarray
    information: np.ndarray
    inliers: int
    appearance: float


def loop_information(u: np.ndarray, length: float, cfg: LoopConfig, R_ij: np.ndarray | None = None,
                     yaw_axis_j: np.ndarray | None = None, sigma_yaw: float | None = None) -> np.ndarray:
    """Information of a loop edge (g2o order, in camera j as GTSAM's ``BetweenFactorPose3`` takes its error):
    firm across the measured direction ``u`` (camera i), weak along it (unknown length: sigma 0.5 x length +
    0.1 m, or the candidate radius for a yaw-measured loop, whose true length the drift may exceed); rotation
    ``cfg.sigma_rot_rad`` about every axis, or ``sigma_yaw`` about ``yaw_axis_j`` (world up in camera j)."""
    u = u / max(np.linalg.norm(u), 1e-12)
    if R_ij is not None:
        u = R_ij.T @ u
    perp = cfg.sigma_dir_rad * max(length, 0.05) + 0.02
    along = cfg.radius_m if yaw_axis_j is not None else 0.5 * length + 0.1
    a = np.cross(u, [1.0, 0.0, 0.0])
    if np.linalg.norm(a) < 1e-3:
        a = np.cross(u, [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(u, a)
    basis = np.stack([a, b, u], axis=1)
    cov_t = basis @ np.diag([perp**2, perp**2, along**2]) @ basis.T
    info = np.zeros((6, 6))
    info[:3, :3] = np.linalg.inv(cov_t)
    info[3:, 3:] = np.eye(3) / cfg.sigma_rot_rad**2
    if yaw_axis_j is not None and sigma_yaw is not None:
        info[3:, 3:] = axis_information(yaw_axis_j, sigma_yaw, cfg.sigma_rot_rad)
    return info


def seen_share(X_i: np.ndarray, T_i: np.ndarray, T_j: np.ndarray, K: np.ndarray, width: int, height: int) -> float:
    """Share of the points ``X_i`` (N, 3, camera i axes) that camera j sees inside its ``width`` x ``height``
    image; ``T_i``, ``T_j`` camera-to-world poses."""
    if len(X_i) == 0:
        return 0.0
    T_ji = np.linalg.inv(T_j) @ T_i
    q = (X_i @ T_ji[:3, :3].T + T_ji[:3, 3]) @ K.T
    front = q[:, 2] > 1e-6
    px = q[front, :2] / q[front, 2:]
    inside = (px[:, 0] >= 0) & (px[:, 0] < width) & (px[:, 1] >= 0) & (px[:, 1] < height)
    return float(inside.sum()) / float(len(X_i))


def _grid_rays(K: np.ndarray, width: int, height: int, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    v, u = np.mgrid[step // 2:height:step, step // 2:width:step]
    return v, u, np.c_[u.ravel(), v.ravel(), np.ones(u.size)] @ np.linalg.inv(K).T


def covisibility(depth_i: np.ndarray, T_i: np.ndarray, T_j: np.ndarray, K: np.ndarray, step: int = 16) -> float:
    """Share of camera i's pixels (every ``step``-th, with a depth hit) whose 3-D point camera j sees in its
    image: ``T_i``, ``T_j`` camera-to-world poses (the truth, for ground-truth revisits), ``depth_i`` camera i's
    metric z-depth."""
    h, w = depth_i.shape
    v, u, rays = _grid_rays(K, w, h, step)
    z = depth_i[v, u].astype(np.float64).ravel()
    hit = z > 0
    return seen_share(rays[hit] * z[hit, None], T_i, T_j, K, w, h) if hit.any() else 0.0


def predicted_overlap(distance_i: float, T_i: np.ndarray, T_j: np.ndarray, K: np.ndarray, width: int, height: int,
                      step: int = 16) -> float:
    """The share of keyframe i's view that keyframe j sees, by the estimated poses, for a scene plane facing
    camera i at z-distance ``distance_i`` (its points' median depth): whether a revisit can be one."""
    found = overlap_boxes(distance_i, T_i, T_j, K, width, height, 0.0, step=step)
    return 0.0 if found is None else found[2]


def overlap_boxes(distance_i: float, T_i: np.ndarray, T_j: np.ndarray, K: np.ndarray, width: int, height: int,
                  margin_px: float, lens=None, step: int = 8):
    """The boxes ``(x0, y0, x1, y1)`` of image i and image j (raw pixels) that hold the part of keyframe i's view
    that keyframe j sees by the estimated poses (a scene plane facing camera i at z-distance ``distance_i``),
    each widened by ``margin_px`` and clipped to the image, and that part's share of view i; None when j sees
    none of it. ``lens`` (a ``LensDistortion``) for a camera that is not pinhole."""
    v, u = np.mgrid[step // 2:height:step, step // 2:width:step]
    raw_i = np.c_[u.ravel(), v.ravel()].astype(np.float64)
    pin_i = raw_i if lens is None else lens.undistort(raw_i)
    X = np.c_[pin_i, np.ones(len(pin_i))] @ np.linalg.inv(K).T * distance_i
    T_ji = np.linalg.inv(T_j) @ T_i
    q = (X @ T_ji[:3, :3].T + T_ji[:3, 3]) @ K.T
    front = q[:, 2] > 1e-6
    raw_i, q = raw_i[front], q[front]
    raw_j = q[:, :2] / q[:, 2:]
    if lens is not None:
        raw_j = lens.distort(raw_j)
    # pixel centres at integer coordinates: the image spans -0.5 .. size - 0.5
    inside = (raw_j[:, 0] >= -0.5) & (raw_j[:, 0] < width - 0.5) & (raw_j[:, 1] >= -0.5) & (raw_j[:, 1] < height - 0.5)
    if inside.sum() < 3:
        return None

    def box(pts):
        # each grid point stands for the step x step pixels around it; the box's end is exclusive
        pts = np.round(pts, 6)  # a point on a pixel's edge stays on it
        lo, hi = np.floor(pts.min(0) - margin_px - (step - 1) / 2), np.floor(pts.max(0) + margin_px + (step - 1) / 2) + 1
        return (int(max(lo[0], 0)), int(max(lo[1], 0)), int(min(hi[0], width)), int(min(hi[1], height)))

    return box(raw_i[inside]), box(raw_j[inside]), float(inside.sum()) / float(len(front))


def _outside_filled(image: np.ndarray, box) -> np.ndarray:
    """``image`` with everything outside ``box`` set to its mean colour (an area without texture to match)."""
    x0, y0, x1, y1 = box
    out = np.empty_like(image)
    out[...] = image.reshape(-1, *image.shape[2:]).mean(0).astype(image.dtype)
    out[y0:y1, x0:x1] = image[y0:y1, x0:x1]
    return out


def _in_box(points: np.ndarray, box) -> np.ndarray:
    x0, y0, x1, y1 = box
    return (points[:, 0] >= x0) & (points[:, 0] < x1) & (points[:, 1] >= y0) & (points[:, 1] < y1)


def scene_distances(kf, kf_T_cam: np.ndarray) -> np.ndarray | None:
    """(K,) each keyframe's median scene z-distance in metres at the estimate's scale: its visual constraint's
    unit-baseline median depth times the estimated baseline, filled along the keyframes where it has none;
    None when no keyframe has one (``kf``: the odometry's ``KeyframeLog``, or anything with ``ids`` only)."""
    ids = list(getattr(kf, "ids", []))
    pos = {k: n for n, k in enumerate(ids)}
    d = np.full(len(ids), np.nan)
    for c in getattr(kf, "constraints", []):
        if getattr(c, "median_depth", None) and c.kf_i in pos and c.kf_j in pos:
            i, j = pos[c.kf_i], pos[c.kf_j]
            d[j] = c.median_depth * float(np.linalg.norm(kf_T_cam[j, :3, 3] - kf_T_cam[i, :3, 3]))
    ok = np.isfinite(d) & (d > 0)
    if not ok.any():
        return None
    return np.interp(np.arange(len(d)), np.flatnonzero(ok), d[ok])


def candidate_pairs(positions: np.ndarray, times: np.ndarray, thumbs: list, cfg: LoopConfig,
                    overlap=None) -> list[tuple[float, int, int]]:
    """(appearance, i, j) pairs with i older than j, near in space, far in time: one older keyframe i per j,
    best first by ``cfg.candidate_rank``.

    ``overlap(i, j)``, when given, is the share of keyframe i's view that keyframe j sees by the estimate
    (``predicted_overlap``); pairs under ``cfg.min_predicted_overlap`` are left out."""
    if cfg.candidate_rank not in CANDIDATE_RANKS:
        raise MarvoError(f"loops.candidate_rank {cfg.candidate_rank!r}: use appearance or overlap")
    by_overlap = cfg.candidate_rank == "overlap" and overlap is not None
    tree = cKDTree(positions)
    best: dict[int, tuple] = {}
    revisit: dict[int, tuple] = {}
    for i, j in tree.query_pairs(cfg.radius_m):
        i, j = min(i, j), max(i, j)
        if times[j] - times[i] < cfg.min_time_gap_s or thumbs[i] is None or thumbs[j] is None:
            continue
        share = overlap(i, j) if overlap is not None else None
        if share is not None and share < cfg.min_predicted_overlap:
            continue
        # a lawn-mower survey revisits each leg in the opposite heading: a down-looking camera then sees
        # the place turned by 180 deg, which is the thumbnail's pixels in reverse order
        score = max(float(np.dot(thumbs[i], thumbs[j])), float(np.dot(thumbs[i], thumbs[j][::-1])))
        rank = (share, score) if by_overlap else (score,)
        if j not in best or rank > best[j][0]:
            best[j] = (rank, score, i)
        if share is not None and share >= cfg.revisit_overlap and (j not in revisit or share > revisit[j][0]):
            revisit[j] = (share, score, i)
    pairs = sorted(((rank, s, i, j) for j, (rank, s, i) in best.items()), reverse=True)
    kept = [(s, i, j) for _, s, i, j in pairs[: cfg.max_candidates]]
    taken = {(i, j) for _, i, j in kept}
    extra = sorted(((sh, s, i, j) for j, (sh, s, i) in revisit.items() if (i, j) not in taken), reverse=True)
    return kept + [(s, i, j) for _, s, i, j in extra[: cfg.max_revisit_candidates]]


def relative_pose_planar_aware(k0: np.ndarray, k1: np.ndarray, K: np.ndarray, R_guess: np.ndarray):
    """(R, t unit, inliers) with X1 = R X0 + t, or None.

    Over a flat seafloor the essential matrix is nearly degenerate and its decomposition often picks a
    rotation several degrees off with a meaningless direction. When a homography explains the matches
    about as well, its decomposition (up to four solutions) is used instead, keeping the solution whose
    rotation is closest to the current estimate ``R_guess`` (camera i to j, as R).
    """
    try:
        rel = estimate_relative_pose(k0, k1, K, K, thresh_px=1.0)
    except cv2.error:
        rel = None
    e_inl = int((sampson_px(k0, k1, rel.R, rel.t, K) < 1.0).sum()) if rel is not None else 0
    best = (rel.R, rel.t, e_inl) if rel is not None else None
    if len(k0) >= 8:
        Hm, mask = cv2.findHomography(k0, k1, cv2.RANSAC, 2.0)
        h_inl = int(mask.sum()) if mask is not None else 0
        if Hm is not None and h_inl >= PLANAR_INLIER_RATIO * e_inl:
            n, Rs, ts, _ = cv2.decomposeHomographyMat(Hm, K)
            cands = [(rotation_angle_deg(R_guess.T @ R), R, t.ravel()) for R, t in zip(Rs, ts)
                     if np.linalg.norm(t) > 1e-9]
            if cands:
                _, R, t = min(cands, key=lambda c: c[0])
                # the decomposition's translation is noisy; refit it on all matches with R held
                t_refit, inl = translation_given_rotation(k0, k1, R, K, 1.0)
                if t_refit is not None:
                    best = (R, t_refit, int(inl.sum()))
    return best


def _rival_direction(k0: np.ndarray, k1: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray, inl: np.ndarray,
                     cfg: LoopConfig) -> np.ndarray | None:
    """The direction (camera i, as ``-R^T t``) that the matches outside the measured direction's inliers
    ``inl`` support, if it has ``cfg.ambiguous_share`` of those inliers and lies ``cfg.ambiguous_apart_deg`` away."""
    t2, inl2 = translation_given_rotation(k0[~inl], k1[~inl], R, K, 1.0)
    if t2 is None or inl2.sum() < cfg.ambiguous_share * inl.sum():
        return None
    u, u2 = -R.T @ np.ravel(t), -R.T @ np.ravel(t2)
    return u2 if angle_between_deg(u, u2) > cfg.ambiguous_apart_deg else None


def _structure_ratio(k0: np.ndarray, k1: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray, inl: np.ndarray,
                     length: float, distance_i: float) -> float | None:
    """The loop's inliers' (``inl``) median z-depth in camera i, triangulated with ``R``, ``t`` at the baseline
    ``length``, over keyframe i's scene distance ``distance_i``; None with too few points in front."""
    d0, _, ok = unit_baseline_depths(k0[inl], k1[inl], R, np.ravel(t), K)
    if ok.sum() < 8:
        return None
    return float(np.median(d0[ok])) * length / distance_i


def loop_matches(img_i: np.ndarray, img_j: np.ndarray, T_i: np.ndarray, T_j: np.ndarray, matcher, K: np.ndarray,
                 cfg: LoopConfig, lens=None, path_m: float = 0.0, distance_i: float | None = None):
    """The matches a loop candidate is verified with: ``(k0, k1, share)``, raw pixels of images i and j, and the
    share of view i that view j sees by the estimate (None without ``distance_i``); None when the estimate
    predicts no overlap at all. With ``distance_i`` (keyframe i's median scene z-distance at the estimate's
    scale) and ``cfg.mask_outside_overlap`` each image is matched only inside the predicted overlap
    (``overlap_boxes``). A matcher that is not rotation invariant sees a revisit in the opposite heading (a
    lawn-mower survey's next leg) upside down: image j is then matched turned by 180 deg and its keypoints
    turned back."""
    T_est = np.linalg.inv(T_i) @ T_j
    boxes, share = None, None
    if cfg.mask_outside_overlap and distance_i is not None and distance_i > 0:
        margin = max(cfg.overlap_margin_px, K[0, 0] * cfg.drift_per_path * path_m / distance_i)
        found = overlap_boxes(distance_i, T_i, T_j, K, img_i.shape[1], img_i.shape[0], margin, lens)
        if found is None:
            return None
        *boxes, share = found
        img_i, img_j = _outside_filled(img_i, boxes[0]), _outside_filled(img_j, boxes[1])
    turn = not getattr(matcher, "rotation_invariant", True) and abs(np.degrees(np.arctan2(T_est[1, 0], T_est[0, 0]))) > 90.0
    m = matcher.match(img_i, np.ascontiguousarray(np.rot90(img_j, 2)) if turn else img_j)
    k0, k1 = np.asarray(m["keypoints0"], float), np.asarray(m["keypoints1"], float)
    if turn:
        k1 = np.array([img_j.shape[1] - 1, img_j.shape[0] - 1], float) - k1
    if boxes is not None:
        keep = _in_box(k0, boxes[0]) & _in_box(k1, boxes[1])
        k0, k1 = k0[keep], k1[keep]
    return k0, k1, share


def verify_loop(img_i: np.ndarray, img_j: np.ndarray, T_i: np.ndarray, T_j: np.ndarray, matcher, K: np.ndarray,
                cfg: LoopConfig, lens=None, path_m: float = 0.0, distance_i: float | None = None,
                matches=None) -> tuple[np.ndarray, np.ndarray, int] | None:
    """(T_ij, information, inliers) if the two keyframe images agree with each other and with the estimate
    (``path_m``: the estimate's path length between the two keyframes, whose drift the direction check allows;
    ``distance_i``: keyframe i's median scene z-distance at the estimate's scale, ``scene_distances``, which
    the loop's triangulated inliers must agree with, and with which each image is matched only inside the
    estimate's predicted overlap; neither without it). ``matches``: ``loop_matches``'s answer for these images,
    when already computed.

    ``lens`` (a ``LensDistortion``) undistorts the matches of a camera that is not pinhole."""
    found = matches if matches is not None else loop_matches(img_i, img_j, T_i, T_j, matcher, K, cfg, lens, path_m, distance_i)
    if found is None:
        return None
    k0, k1, share = found
    T_est = np.linalg.inv(T_i) @ T_j
    if lens is not None:
        k0, k1 = lens.undistort(k0), lens.undistort(k1)
    yaw_axis_j = sigma_yaw = None
    if cfg.rotation == "yaw" and (share is None or share >= cfg.min_yaw_overlap):
        # R = R_ij^T = R_Wj^T Rz(psi)^T R_Wi = R_est Rot(a_i, -psi), a_i the world's up in camera i
        found = rotation_about_axis(k0, k1, T_est[:3, :3].T, T_i[2, :3], K, np.radians(cfg.max_yaw_correction_deg),
                                    np.radians(cfg.yaw_step_deg))
        if found is not None and found[4].sum() >= max(cfg.min_inliers, cfg.min_yaw_inlier_share * len(k0)):
            _, sigma, R, t, inl = found
            R_meas, num = R.T, int(inl.sum())
            yaw_axis_j = T_j[2, :3].copy()
            sigma_yaw = max(sigma, np.radians(cfg.min_sigma_yaw_deg))
    if cfg.rotation == "estimate" or (cfg.rotation == "yaw" and sigma_yaw is None):
        # the direction with the estimate's rotation held: 2-point RANSAC, robust to many outliers
        R_meas = T_est[:3, :3]
        R = R_meas.T
        t, inl = translation_given_rotation(k0, k1, R, K, 1.0)
        if t is None or int(inl.sum()) < cfg.min_inliers:
            return None
        t, num = t.ravel(), int(inl.sum())
    elif cfg.rotation == "measured":
        found = relative_pose_planar_aware(k0, k1, K, T_est[:3, :3].T)
        if found is None or found[2] < cfg.min_inliers:
            return None
        R, t, num = found
        R_meas = R.T
        if rotation_angle_deg(T_est[:3, :3].T @ R_meas) > cfg.max_rotation_error_deg:
            return None
    u = -R.T @ t
    length = float(np.linalg.norm(T_est[:3, 3]))
    if length >= cfg.min_baseline_for_direction_m:
        # a loop whose yaw the images measured (most of its matches inliers) is checked against the estimate's
        # direction only as far as the drift allows: where the drift exceeds the revisit's baseline the
        # estimate's direction is noise (the 60 s 7C loop's revisits lie 0.05-0.34 m apart, the estimate put
        # them 0.4-0.8 m and 33-115 deg off)
        drift = cfg.drift_per_path * path_m
        allowed = cfg.max_direction_error_deg
        if sigma_yaw is not None:
            allowed = 180.0 if drift >= length else allowed + float(np.degrees(np.arcsin(drift / length)))
        if angle_between_deg(u, T_est[:3, 3]) > allowed:
            return None
        # the measured direction's inliers, for the two checks that follow
        inl = sampson_px(k0, k1, R, t, K) < 1.0
        rival = _rival_direction(k0, k1, R, t, K, inl, cfg)
        if rival is not None and angle_between_deg(rival, T_est[:3, 3]) <= allowed:
            log.debug("loop candidate refused: a second direction %.1f deg away is as well supported",
                      angle_between_deg(rival, u))
            return None
        if distance_i is not None and distance_i > 0 and drift < length:
            # (where the drift may exceed the offset, the estimate's length, and so the depths, may be anything)
            ratio = _structure_ratio(k0, k1, R, t, K, inl, length, distance_i)
            bound = cfg.max_structure_ratio * (1.0 + drift / length)
            if ratio is None or not 1.0 / bound <= ratio <= bound:
                log.debug("loop candidate refused: its inliers triangulate at %s x the scene distance",
                          "n/a" if ratio is None else f"{ratio:.2f}")
                return None
        t = u * length
    else:
        # too short a baseline for a direction: the loop says "same place", with the estimate's offset
        t = T_est[:3, 3]
    T_ij = np.eye(4)
    T_ij[:3, :3] = R_meas
    T_ij[:3, 3] = t
    return T_ij, loop_information(t if length > 1e-6 else u, length, cfg, R_meas, yaw_axis_j, sigma_yaw), num


def detect_loops(seq, kf, kf_T_cam: np.ndarray, thumbs: list, matcher, K: np.ndarray,
                 cfg: LoopConfig | None = None, prepare=None, lens=None) -> list[LoopClosure]:
    """All verified loops among the keyframes (images re-read from the sequence, one pair at a time,
    through ``prepare``, the front end's image preparation; ``lens`` as in ``verify_loop``)."""
    cfg = cfg or LoopConfig()
    prepare = prepare or (lambda image: image)
    if hasattr(matcher, "with_ratio"):
        matcher = matcher.with_ratio(cfg.classical_ratio)
    if getattr(matcher, "encoding", "pair") != "pair":
        matcher = matcher.with_joint_encoding()
    times = np.asarray(kf.times)
    overlap = None
    distances = scene_distances(kf, kf_T_cam)
    if distances is not None and len(kf.frames) and cfg.min_predicted_overlap > 0:
        try:
            h, w = prepare(seq.image(kf.frames[0])).shape[:2]
        except (MarvoError, OSError, ValueError):
            h = w = None
        if h:
            def overlap(i, j):
                return predicted_overlap(distances[i], kf_T_cam[i], kf_T_cam[j], K, w, h)
    loops = []
    # the estimate's path length from the first keyframe, for the drift a loop's direction check allows
    flown = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(kf_T_cam[:, :3, 3], axis=0), axis=1))]
    cache = getattr(matcher, "image_cache", None)
    size = cache.size if cache is not None else None
    if cache is not None:
        cache.size = max(size, cfg.cache_images)
    try:
        # in order of the older keyframe: consecutive candidates share image i, and neighbouring i share some
        # of their j, whose encodings the matcher keeps (cache_images)
        for score, i, j in sorted(candidate_pairs(kf_T_cam[:, :3, 3], times, thumbs, cfg, overlap), key=lambda c: (c[1], c[2])):
            try:
                img_i, img_j = prepare(seq.image(kf.frames[i])), prepare(seq.image(kf.frames[j]))
            except (MarvoError, OSError, ValueError) as err:
                log.warning("loop candidate between frames %d and %d skipped: a frame could not be read (%s)",
                            kf.frames[i], kf.frames[j], err)
                continue
            found = verify_loop(img_i, img_j, kf_T_cam[i], kf_T_cam[j], matcher, K, cfg, lens=lens,
                                path_m=float(flown[j] - flown[i]),
                                distance_i=None if distances is None else float(distances[i]))
            if found is not None:
                T_ij, info, n = found
                loops.append(LoopClosure(i=i, j=j, T_ij=T_ij, information=info, inliers=n, appearance=score))
    finally:
        if cache is not None:
            cache.size = size
    log.info("loop closures: %d verified", len(loops))
    return loops
