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
    """IEC 61966-2-1 sRGB decoding of values in [0, 1] to linear [0, 1]."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB encoding of linear values (clipped to [0, 1])."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1.0 / 2.4) - 0.055)


def add_sensor_noise(
    linear: np.ndarray,
    noise_rng: np.random.Generator,
    full_well_e: float = FULL_WELL_E,
    read_noise: float = READ_NOISE,
) -> np.ndarray:
    """Poisson shot noise on ``full_well_e * x`` electrons plus Gaussian read noise, clipped to [0, 1]."""
    signal = np.clip(linear, 0.0, 1.0)
    electrons = noise_rng.poisson(signal * full_well_e)
    noisy = electrons / full_well_e + noise_rng.normal(0.0, read_noise, size=signal.shape)
    return np.clip(noisy, 0.0, 1.0)
