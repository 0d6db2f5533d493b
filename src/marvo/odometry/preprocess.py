"""Image preparation before matching.

Underwater frames are low in contrast (backscatter veils the scene: the generated 3C survey frames have
an intensity std of 7 out of 255), and ORB/SIFT detectors with in-air thresholds find nothing in them.
Classical matchers therefore get CLAHE-equalised grey frames (ORB: 0 -> 126 matches on such a pair);
the learned matchers get the RGB frames as recorded, since correcting the water is their job (PARA).
"""
from __future__ import annotations

import cv2
import numpy as np

#: matchers built on hand-crafted detectors, tuned for in-air contrast
CLASSICAL_MATCHERS = ("orb", "sift")
CLAHE_CLIP = 3.0
CLAHE_TILES = (4, 4)


def contrast_normalise(image: np.ndarray) -> np.ndarray:
    """CLAHE-equalised uint8 grey image (H, W) of an RGB or grey frame."""
    g = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    if g.dtype != np.uint8:
        g = cv2.normalize(g, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    return cv2.createCLAHE(clipLimit=CLAHE_CLIP, tileGridSize=CLAHE_TILES).apply(g)


def preprocessor_for(matcher):
    """The frame preparation for ``matcher``: CLAHE for classical ones, identity for learned ones."""
    name = getattr(matcher, "name", "")
    return contrast_normalise if name in CLASSICAL_MATCHERS else (lambda image: image)
