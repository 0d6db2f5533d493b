"""Frame-to-frame monocular ORB visual odometry: the classical baseline (LIBVISO2-like, no map, no IMU).

Each frame is matched with ORB against the previous one; the essential matrix (RANSAC, cheirality)
gives rotation and direction, and the length of each step is propagated from the previous step by the
depths of points triangulated in both pairs (the first step has length 1: the result is up to scale, to
be evaluated with Sim(3) alignment). Where a pair fails, the previous step is repeated (constant
velocity), and the frame is counted as lost.
"""
from __future__ import annotations

import logging
import time

import numpy as np

from marvo.errors import MarvoError
from marvo.geometry.two_view import unit_baseline_depths
from marvo.io.progress import progress_bar
from marvo.io.sequence import Sequence
from marvo.matching import get_matcher
from marvo.odometry.frontend import FrontendConfig, KeyframeTracker, scale_log_ratio
from marvo.odometry.outputs import write_poses_tum
from marvo.odometry.preprocess import contrast_normalise
from marvo.odometry.sensors import camera_calibration

log = logging.getLogger("marvo.eval")

#: steps with less parallax than this (px) keep the previous direction: theirs is noise
MIN_PARALLAX_PX = 2.0


def run_orb_vo(sequence_path, out_tum, progress: bool = False) -> dict:
    """Run the baseline on a sequence; writes the camera trajectory (every frame) to ``out_tum``."""
    seq = Sequence.open(sequence_path)
    K, T_bs, width, height = camera_calibration(seq)
    tracker = KeyframeTracker(get_matcher("orb"), K, width, height, FrontendConfig(low_parallax_px=MIN_PARALLAX_PX))
    cfg = tracker.cfg
    times = seq.timestamps_ns.astype(np.float64) * 1e-9
    n = len(times)
    T_wc = np.tile(np.eye(4), (n, 1, 1))
    step = np.eye(4)  # last camera motion (previous camera -> current), for constant-velocity fallback
    prev_pts = prev_depths = None
    length = 1.0
    lost = 0
    t0 = time.perf_counter()
    prev_image = None
    for i in progress_bar(range(n), desc="orb-vo", unit="frame", disable=not progress):
        try:
            image = contrast_normalise(seq.image(i))
        except (MarvoError, OSError, ValueError):
            image = None
        if i == 0 or prev_image is None or image is None:
            T_wc[i] = T_wc[i - 1] @ step if i > 0 else np.eye(4)
            lost += int(i > 0)
            prev_image = image if image is not None else prev_image
            prev_pts = None
            continue
        tracker.set_keyframe(prev_image, times[i - 1], i - 1)
        tr = tracker.track(image)
        if tr.R is None or tr.t is None or tr.parallax_px < MIN_PARALLAX_PX:
            rel = step if tr.R is None else _rotation_only(tr.R, step)
            lost += int(tr.R is None)
            prev_pts = None
        else:
            d_prev, d_new, ok = unit_baseline_depths(tr.kf_points, tr.frame_points, tr.R, tr.t, K)
            if prev_pts is not None:
                ratio = scale_log_ratio(prev_pts, prev_depths, tr.kf_points[ok], d_prev[ok],
                                        cfg.ratio_match_px, cfg.min_ratio_points, cfg.min_ratio_sigma)
                if ratio is not None:
                    length *= float(np.exp(ratio[0]))
            # unit-baseline depths: the next ratio compares baselines, whatever this one's length
            prev_pts, prev_depths = tr.frame_points[ok], d_new[ok]
            rel = np.eye(4)
            rel[:3, :3] = tr.R.T
            rel[:3, 3] = -tr.R.T @ tr.t * length
        step = rel
        T_wc[i] = T_wc[i - 1] @ rel
        prev_image = image
    wall = time.perf_counter() - t0
    # the body frame of the first camera pose would need gravity; the baseline stays in camera-0 axes
    write_poses_tum(out_tum, times, T_wc)
    seq.close()
    return {"frames": n, "lost_frames": lost, "wall_s": wall,
            "real_time_factor": float(times[-1] - times[0]) / max(wall, 1e-9) if n > 1 else 0.0}


def _rotation_only(R: np.ndarray, step: np.ndarray) -> np.ndarray:
    rel = step.copy()
    rel[:3, :3] = R.T
    return rel
