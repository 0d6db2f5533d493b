"""Seafloor albedo detail from real texture photographs, at several scales.

The photographs are those inside scikit-image's wheel (``gravel``, ``grass``, ``brick``; BSD licence, no
download). Each is mirror-tiled into a seamless 1024x1024 period, normalised to mean 1 (a multiplier on
the baked coarse albedo) and kept as a small mip pyramid so distant ground is not aliased.
"""
from __future__ import annotations

import functools

import cv2
import numpy as np

#: detail layers in the order of the baked weight channels; each is (photograph, period in metres, angle)
DETAIL_LAYERS: tuple[tuple[str, float, float], ...] = (
    ("gravel", 1.3, 0.41),   # pebbles and shell grit on rocks and rough ground
    ("grass", 2.1, 1.13),    # algae and seagrass patches
    ("brick", 2.7, 0.27),    # concrete and fouled paint on man-made structures
)
#: a second, coarser gravel layer mixed into every textured surface (multi-scale detail)
COARSE_GRAVEL_PERIOD_M = 7.9
MIP_LEVELS = 6


@functools.lru_cache(maxsize=None)
def detail_pyramid(name: str) -> tuple[np.ndarray, ...]:
    """Mip pyramid of one photograph: seamless (mirror-tiled), mean 1, float32, level 0 is 1024x1024."""
    import skimage.data

    photo = getattr(skimage.data, name)()
    if photo.ndim == 3:
        photo = cv2.cvtColor(photo[..., :3], cv2.COLOR_RGB2GRAY)
    gray = photo.astype(np.float32) / 255.0
    seamless = np.block([[gray, gray[:, ::-1]], [gray[::-1, :], gray[::-1, ::-1]]])
    seamless /= seamless.mean()
    levels = [seamless]
    for _ in range(MIP_LEVELS - 1):
        levels.append(cv2.pyrDown(levels[-1], borderType=cv2.BORDER_WRAP))
    return tuple(levels)


def mip_level_for(footprint_m: float, period_m: float) -> int:
    """Pyramid level whose texel is about the size of one pixel's footprint on the ground."""
    texel0 = period_m / 1024.0
    level = int(np.floor(np.log2(max(footprint_m / texel0, 1.0))))
    return min(max(level, 0), MIP_LEVELS - 1)


def sample_periodic(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear lookup of a periodic single-channel image at texel coordinates (u right, v down)."""
    h, w = image.shape
    u0 = np.floor(u)
    v0 = np.floor(v)
    fu = (u - u0).astype(np.float32)
    fv = (v - v0).astype(np.float32)
    iu = u0.astype(np.int64) % w
    iv = v0.astype(np.int64) % h
    iu1 = (iu + 1) % w
    iv1 = (iv + 1) % h
    flat = image.ravel()
    a = flat[iv * w + iu]
    b = flat[iv * w + iu1]
    c = flat[iv1 * w + iu]
    d = flat[iv1 * w + iu1]
    top = a + (b - a) * fu
    return top + ((c + (d - c) * fu) - top) * fv


def sample_layer(name: str, period_m: float, angle: float, x: np.ndarray, y: np.ndarray, footprint_m: float) -> np.ndarray:
    """Detail multiplier (mean about 1) of one photograph laid on the ground at world (x, y) metres."""
    level = mip_level_for(footprint_m, period_m)
    image = detail_pyramid(name)[level]
    texels_per_m = image.shape[0] / period_m
    c, s = np.cos(angle), np.sin(angle)
    u = (c * x - s * y) * texels_per_m
    v = (s * x + c * y) * texels_per_m
    return sample_periodic(image, u, v)


def detail_multiplier(weights: np.ndarray, x: np.ndarray, y: np.ndarray, footprint_m: float) -> np.ndarray:
    """Per-point albedo multiplier from the baked layer weights ``(N, len(DETAIL_LAYERS))`` in [0, 1].

    Where all weights are 0 (bare sand) the multiplier is 1: those stretches keep only the faint coarse
    albedo variation, the low texture real sand has.
    """
    out = np.ones(x.shape, dtype=np.float32)
    textured = weights.sum(axis=1)
    coarse = sample_layer("gravel", COARSE_GRAVEL_PERIOD_M, 2.2, x, y, footprint_m)
    out += 0.35 * textured * (coarse - 1.0)
    for k, (name, period, angle) in enumerate(DETAIL_LAYERS):
        w = weights[:, k]
        if not np.any(w > 0.0):
            continue
        out += w * (sample_layer(name, period, angle, x, y, footprint_m) - 1.0)
    return np.clip(out, 0.05, 3.0)
