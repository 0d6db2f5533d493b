"""Seafloor albedo detail from real texture photographs and a grain texture, at several scales.

The photographs are those inside scikit-image's wheel (``gravel``, ``grass``, ``brick``; BSD licence, no
download). Each is mirror-tiled into a seamless 1024x1024 period, normalised to mean 1 (a multiplier on
the baked coarse albedo) and kept as a small mip pyramid so distant ground is not aliased.

Below the 2.5 cm grid of the baked albedo, every surface, bare sand included, carries ``grain``: a
synthetic periodic texture of 1-5 cm speckle (sand grain clumps, shell grit, small stones), as real
seabed photographs show even on open sand. It is generated once from a fixed seed, band-limited in
Fourier space so it tiles seamlessly.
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
#: the grain texture's period (m): 2 mm texels, so its 1-5 cm speckle survives the mip levels of 1-2 cm pixels
GRAIN_PERIOD_M = 2.048
#: contrast (std of the log-multiplier at full resolution) of the grain on bare sand and, added, on textured surfaces
SAND_GRAIN_CONTRAST = 0.22
TEXTURED_GRAIN_CONTRAST = 0.15
# speckle components of the grain: (Gaussian sigma in texels of 2 mm, weight); 2-10 texels = 0.4-2 cm radius
_GRAIN_BANDS = ((2.0, 0.45), (4.0, 0.6), (9.0, 0.55))
_GRAIN_SEED = 20261213


def grain_image(size: int = 1024) -> np.ndarray:
    """The seamless grain texture ``(size, size)`` float32, mean 1: log-normal 1-5 cm speckle plus sparse
    bright shell fragments and dark small stones. Periodic because it is filtered in Fourier space."""
    rng = np.random.default_rng(_GRAIN_SEED)
    f = np.fft.fftfreq(size)
    f2 = f[:, None] ** 2 + f[None, :] ** 2
    field = np.zeros((size, size))
    for sigma, weight in _GRAIN_BANDS:
        band = np.fft.ifft2(np.fft.fft2(rng.standard_normal((size, size))) * np.exp(-2.0 * np.pi**2 * sigma**2 * f2)).real
        field += weight * band / band.std()
    # shells and pebbles: sparse points, blurred to 0.5-1 cm blobs, bright and dark
    spots = (rng.random((size, size)) < 0.0015).astype(float) - (rng.random((size, size)) < 0.0015)
    spots = np.fft.ifft2(np.fft.fft2(spots) * np.exp(-2.0 * np.pi**2 * 2.5**2 * f2)).real
    field = field / field.std() + 1.2 * spots / spots.std()
    field /= field.std()
    grain = np.exp(field - field.mean())
    return (grain / grain.mean()).astype(np.float32)


@functools.lru_cache(maxsize=None)
def detail_pyramid(name: str) -> tuple[np.ndarray, ...]:
    """Mip pyramid of one photograph (or ``"grain"``): seamless (mirror-tiled), mean 1, float32, level 0
    is 1024x1024."""
    if name == "grain":
        seamless = grain_image()
    else:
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


def remap_points(image: np.ndarray, u: np.ndarray, v: np.ndarray, nearest: bool = False, wrap: bool = False) -> np.ndarray:
    """Sample ``image`` (H, W) or (H, W, C) at texel coordinates (u right, v down) of N points.

    OpenCV's remap does the bilinear lookups (SIMD, 1/32-texel weights: ample for colour, which is why
    the ray caster does its own float lookups for heights). Points are laid out as rows of 1024, since
    remap wants images under 32767 pixels a side. Returns (N,) or (N, C) of the image's dtype.
    """
    n = u.size
    rows = -(-n // 1024)
    pad = rows * 1024 - n
    mu = np.pad(u.astype(np.float32), (0, pad)).reshape(rows, 1024)
    mv = np.pad(v.astype(np.float32), (0, pad)).reshape(rows, 1024)
    out = cv2.remap(image, mu, mv, cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_WRAP if wrap else cv2.BORDER_REPLICATE)
    return out.reshape((rows * 1024,) + image.shape[2:])[:n]


def sample_periodic(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear lookup of a periodic single-channel image at texel coordinates (u right, v down)."""
    h, w = image.shape
    # remap's fixed-point maps hold coordinates below 32767: reduce modulo the period first (by floor, ten
    # times cheaper than np.mod on float32; a result a rounding off [0, w) still wraps)
    u = u - np.float32(w) * np.floor(u * np.float32(1.0 / w))
    v = v - np.float32(h) * np.floor(v * np.float32(1.0 / h))
    return remap_points(image, u, v, wrap=True)


def sample_layer(name: str, period_m: float, angle: float, x: np.ndarray, y: np.ndarray, footprint_m: float,
                 origin: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Detail multiplier (mean about 1) of one photograph laid on the ground at world points
    ``origin + (x, y)`` metres; ``x, y`` are small offsets (float32), the origin is exact (float64)."""
    level = mip_level_for(footprint_m, period_m)
    image = detail_pyramid(name)[level]
    h, w = image.shape
    texels_per_m = image.shape[0] / period_m
    c, s = np.cos(angle), np.sin(angle)
    # the origin's texel phase in float64, the per-point offsets in float32: no precision lost far out
    u0 = np.float32(np.mod((c * origin[0] - s * origin[1]) * texels_per_m, w))
    v0 = np.float32(np.mod((s * origin[0] + c * origin[1]) * texels_per_m, h))
    cu, su = np.float32(c * texels_per_m), np.float32(s * texels_per_m)
    return sample_periodic(image, cu * x - su * y + u0, su * x + cu * y + v0)


def detail_multiplier(weights: np.ndarray, x: np.ndarray, y: np.ndarray, footprint_m: float,
                      origin: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Per-point albedo multiplier from the baked layer weights ``(N, len(DETAIL_LAYERS))`` in [0, 1],
    at world points ``origin + (x, y)``.

    Where all weights are 0 (bare sand) only the grain remains: those stretches have less contrast than
    rocks but are not flat, as real sand is not.
    """
    textured = np.sum([weights[:, k] for k in range(weights.shape[1])], axis=0)  # not .sum(1): 20x slower on (N, 3)
    # the grain multiplies (a log-contrast) so it never turns albedo negative
    grain = np.log(sample_layer("grain", GRAIN_PERIOD_M, 0.7, x, y, footprint_m, origin))
    out = np.exp((SAND_GRAIN_CONTRAST + TEXTURED_GRAIN_CONTRAST * np.minimum(textured, 1.0)) * grain)
    out = out.astype(np.float32)
    coarse = sample_layer("gravel", COARSE_GRAVEL_PERIOD_M, 2.2, x, y, footprint_m, origin)
    out *= 1.0 + 0.35 * textured * (coarse - 1.0)
    for k, (name, period, angle) in enumerate(DETAIL_LAYERS):
        w = weights[:, k]
        if not np.any(w > 0.0):
            continue
        out *= 1.0 + w * (sample_layer(name, period, angle, x, y, footprint_m, origin) - 1.0)
    return np.clip(out, 0.05, 3.0)
