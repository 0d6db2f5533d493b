"""Classical baselines through OpenCV: ORB and SIFT, with Lowe's ratio test and a mutual check."""
from __future__ import annotations

import cv2
import numpy as np

from marvo.matching.base import ImageCache, Matcher, to_gray_uint8


def ratio_mutual_matches(desc0: np.ndarray, desc1: np.ndarray, norm: int, ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Indices (i0, i1) of matches passing the ratio test in both directions and mutual, and a confidence.

    The confidence is ``1 - d1/d2`` of the forward match (nearest over second-nearest descriptor
    distance), so unambiguous matches score near 1 and those at the ratio limit ``1 - ratio``.
    """
    empty = (np.zeros(0, int), np.zeros(0, int), np.zeros(0, np.float32))
    if desc0 is None or desc1 is None or len(desc0) < 2 or len(desc1) < 2:
        return empty
    bf = cv2.BFMatcher(norm, crossCheck=False)
    fwd = bf.knnMatch(desc0, desc1, k=2)
    bwd = bf.knnMatch(desc1, desc0, k=2)
    best_back = {}
    for pair in bwd:
        if len(pair) == 2 and pair[0].distance < ratio * pair[1].distance:
            best_back[pair[0].queryIdx] = pair[0].trainIdx
    i0, i1, conf = [], [], []
    for pair in fwd:
        if len(pair) < 2:
            continue
        m, n = pair
        if m.distance < ratio * n.distance and best_back.get(m.trainIdx) == m.queryIdx:
            i0.append(m.queryIdx)
            i1.append(m.trainIdx)
            conf.append(1.0 - m.distance / max(n.distance, 1e-9))
    if not i0:
        return empty
    return np.array(i0), np.array(i1), np.array(conf, np.float32)


class OpenCVMatcher(Matcher):
    """Detector + descriptor from OpenCV, brute-force kNN with ratio test and mutual check."""

    def __init__(self, detector, norm: int, ratio: float):
        self.detector = detector
        self.norm = norm
        self.ratio = ratio
        self.image_cache = ImageCache()  # keypoints and descriptors of the last images

    def with_ratio(self, ratio: float) -> "OpenCVMatcher":
        """The same detector with another ratio-test bound (1.0: mutual nearest neighbours only)."""
        import copy

        other = copy.copy(self)
        other.ratio = float(ratio)
        return other

    def _detect(self, rgb: np.ndarray):
        def detect():
            kps, desc = self.detector.detectAndCompute(to_gray_uint8(rgb), None)
            return np.array([k.pt for k in kps], np.float32).reshape(-1, 2), desc

        return self.image_cache.get(rgb, detect)

    def _match(self, rgb0, rgb1):
        p0, d0 = self._detect(rgb0)
        p1, d1 = self._detect(rgb1)
        i0, i1, conf = ratio_mutual_matches(d0, d1, self.norm, self.ratio)
        return {"keypoints0": p0[i0], "keypoints1": p1[i1], "confidence": conf}


class ORBMatcher(OpenCVMatcher):
    """ORB (FAST + rotated BRIEF), Hamming distance; up to ``nfeatures`` keypoints per image.

    ``fast_threshold`` is lower than OpenCV's in-air default of 20: on CLAHE-equalised 320x240 frames of a
    generated 7C survey, 20 finds about 300 corners per frame and 10 about 1200, with 3.5x the matches
    (BENCHMARKS.md, Visual odometry).
    """

    name = "orb"

    def __init__(self, nfeatures: int = 2000, ratio: float = 0.8, fast_threshold: int = 10):
        super().__init__(cv2.ORB_create(nfeatures=nfeatures, fastThreshold=fast_threshold), cv2.NORM_HAMMING, ratio)


class SIFTMatcher(OpenCVMatcher):
    """SIFT (DoG + gradient histograms), L2 distance."""

    name = "sift"

    def __init__(self, nfeatures: int = 2000, ratio: float = 0.8):
        super().__init__(cv2.SIFT_create(nfeatures=nfeatures), cv2.NORM_L2, ratio)
