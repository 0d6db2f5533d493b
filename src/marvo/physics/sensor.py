"""The camera sensor: sRGB transfer curves and Poisson-Gaussian (shot + read) noise.

The image formation model works on linear radiance. Photographs and 8-bit frames are sRGB-encoded, so
in-air RGB is linearised before the model and the underwater result is re-encoded after it; noise is
added in between, on the linear signal, as a raw sensor does.
"""
from __future__ import annotations

import numpy as np

#: Electrons at full scale (signal 1.0): shot-noise std is sqrt(x / FULL_WELL_E), 0.011 at x = 0.5
#: (2.9 codes of 8 bits), a small-pixel machine-vision sensor at base gain.
FULL_WELL_E = 4000.0
#: Read-noise std as a fraction of full scale (0.5 of an 8-bit code).
READ_NOISE = 0.002


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB decoding of values in [0, 1] to linear [0, 1] (float32 stays float32)."""
    x = np.clip(_float(x), 0.0, 1.0)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(x.dtype, copy=False)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB encoding of linear values, clipped to [0, 1] (float32 stays float32)."""
    x = np.clip(_float(x), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1.0 / 2.4) - 0.055).astype(x.dtype, copy=False)


def add_sensor_noise(
    linear: np.ndarray,
    noise_rng: np.random.Generator,
    full_well_e: float = FULL_WELL_E,
    read_noise: float = READ_NOISE,
) -> np.ndarray:
    """Shot plus read noise on a linear image in [0, 1], clipped to [0, 1].

    The Poisson-Gaussian model in its heteroscedastic Gaussian form (Foi et al. 2008): variance
    ``x / full_well_e + read_noise^2``. It matches Poisson shot noise above ~20 electrons (x > 0.005)
    and is four times cheaper to draw than ``Generator.poisson`` on a 640x480 frame.
    """
    signal = np.clip(_float(linear), 0.0, 1.0)
    std = np.sqrt(signal / full_well_e + read_noise**2)
    noisy = signal + std * noise_rng.standard_normal(signal.shape, dtype=signal.dtype)
    return np.clip(noisy, 0.0, 1.0)


def _float(x) -> np.ndarray:
    x = np.asarray(x)
    return x if x.dtype in (np.float32, np.float64) else x.astype(np.float64)
