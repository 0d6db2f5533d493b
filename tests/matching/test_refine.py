"""Sub-pixel refinement of matches (``matching.refine``) on a real photograph moved by a known sub-pixel shift."""
from pathlib import Path

import cv2
import numpy as np

from marvo.matching.refine import refine_matches_subpixel

KINECT = Path(__file__).resolve().parents[1] / "data" / "rgbd" / "kinect" / "color" / "1.png"
SHIFT = np.array([3.3, -1.7])  # image1(x) = image0(x - SHIFT): a point at x in image0 is at x + SHIFT in image1


def _pair():
    gray0 = cv2.cvtColor(cv2.imread(str(KINECT)), cv2.COLOR_BGR2GRAY)
    M = np.float32([[1, 0, SHIFT[0]], [0, 1, SHIFT[1]]])
    gray1 = cv2.warpAffine(gray0, M, (gray0.shape[1], gray0.shape[0]), flags=cv2.INTER_CUBIC,
                           borderMode=cv2.BORDER_REFLECT)
    # keypoints where the photograph has texture (the refinement needs gradients), away from the border
    corners = cv2.goodFeaturesToTrack(gray0, 60, 0.01, 20, mask=None)[:, 0].astype(float)
    h, w = gray0.shape
    keep = (corners[:, 0] > 40) & (corners[:, 0] < w - 40) & (corners[:, 1] > 40) & (corners[:, 1] < h - 40)
    return gray0, gray1, corners[keep]


def test_refinement_recovers_a_subpixel_shift_from_a_start_pixels_off():
    gray0, gray1, k0 = _pair()
    truth = k0 + SHIFT
    rng = np.random.default_rng(0)
    start = truth + rng.uniform(-3.5, 3.5, truth.shape)  # a matcher's coarse error, a few pixels
    k1, ok = refine_matches_subpixel(gray0, gray1, k0, start, window_px=31, max_shift_px=6.0)
    err = np.linalg.norm(k1 - truth, axis=1)
    assert ok.mean() > 0.8
    assert np.median(err[ok]) < 0.1  # against a start error of about 2.5 px
    assert np.median(np.linalg.norm(start - truth, axis=1)) > 1.5


def test_a_refinement_beyond_the_shift_bound_keeps_the_matchers_position():
    gray0, gray1, k0 = _pair()
    start = k0 + SHIFT + np.array([4.0, 0.0])  # 4 px off: the bound of 2 px refuses the move that fixes it
    k1, ok = refine_matches_subpixel(gray0, gray1, k0, start, window_px=31, max_shift_px=2.0)
    assert not ok.any() and np.allclose(k1, start, atol=1e-4)  # (float32 inside)
    k1, ok = refine_matches_subpixel(gray0, gray1, k0, start, window_px=31, max_shift_px=6.0)
    assert ok.mean() > 0.8 and np.median(np.linalg.norm(k1[ok] - (k0[ok] + SHIFT), axis=1)) < 0.1
