"""The camera sensor: exposure metering, sRGB transfer curves and Poisson-Gaussian (shot + read) noise.

The image formation model works on linear radiance. Photographs and 8-bit frames are sRGB-encoded, so
in-air RGB is linearised before the model and the underwater result is re-encoded after it; noise is
added in between, on the linear signal, as a raw sensor does.
"""
from __future__ import annotations

import numpy as np

from marvo.errors import MarvoError

#: Electrons at full scale (signal 1.0): shot-noise std is sqrt(x / FULL_WELL_E), 0.011 at x = 0.5
#: (2.9 codes of 8 bits), a small-pixel machine-vision sensor at base gain.
FULL_WELL_E = 4000.0
#: Read-noise std as a fraction of full scale (0.5 of an 8-bit code).
READ_NOISE = 0.002
#: Linear luminance an auto-exposure meters the scene to: photographic middle grey (sRGB ~118 of 255).
MIDDLE_GREY = 0.18
#: Rec. 709 luminance weights of linear RGB, the metering a camera does.
LUMA_WEIGHTS = (0.2126, 0.7152, 0.0722)


def _is_tensor(x) -> bool:
    return type(x).__module__.startswith("torch")


def srgb_to_linear(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB decoding of values in [0, 1] to linear [0, 1] (float32 stays float32).

    A torch tensor is decoded by the same curve in torch (differentiable: PARA decodes its input)."""
    if _is_tensor(x):
        import torch

        x = x.clamp(0.0, 1.0)
        return torch.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4)
    x = np.clip(_float(x), 0.0, 1.0)
    return np.where(x <= 0.04045, x / 12.92, ((x + 0.055) / 1.055) ** 2.4).astype(x.dtype, copy=False)


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB encoding of linear values, clipped to [0, 1] (float32 stays float32); torch
    tensors as ``srgb_to_linear``."""
    if _is_tensor(x):
        import torch

        x = x.clamp(0.0, 1.0)
        # the clamp inside the power keeps its gradient finite at 0 (that branch is not taken there)
        return torch.where(x <= 0.0031308, 12.92 * x, 1.055 * x.clamp(min=0.0031308) ** (1.0 / 2.4) - 0.055)
    x = np.clip(_float(x), 0.0, 1.0)
    # the power as exp(log(x) / 2.4): twice as fast as numpy's float32 power, within a few ulp of it
    power = np.exp(np.log(np.maximum(x, 0.0031308)) * (1.0 / 2.4))
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * power - 0.055).astype(x.dtype, copy=False)


def exposure_gain(expected_linear: np.ndarray, brightest_linear: np.ndarray | None = None,
                  target: float = MIDDLE_GREY, headroom: float = 0.9, gain_range: tuple[float, float] = (0.05, 20.0)) -> float:
    """The gain a metering camera applies so a scene of mean linear RGB ``expected_linear (3,)`` reads
    ``target`` luminance.

    ``brightest_linear (3,)``, when given, is the brightest radiance the scene is expected to hold (the
    veiling light of open water): the gain is capped so it stays below ``headroom``, as a camera's
    highlight protection does. The gain is limited to ``gain_range`` (shutter and ISO have finite range).
    """
    luma = float(np.dot(LUMA_WEIGHTS, np.asarray(expected_linear, dtype=np.float64)))
    gain = target / max(luma, 1e-6)
    if brightest_linear is not None:
        gain = min(gain, headroom / max(float(np.max(brightest_linear)), 1e-6))
    return float(np.clip(gain, *gain_range))


def add_sensor_noise(
    linear: np.ndarray,
    noise_rng: np.random.Generator,
    full_well_e: float = FULL_WELL_E,
    read_noise: float = READ_NOISE,
    normals: np.ndarray | None = None,
) -> np.ndarray:
    """Shot plus read noise on a linear image in [0, 1], clipped to [0, 1].

    The Poisson-Gaussian model in its heteroscedastic Gaussian form (Foi et al. 2008): variance
    ``x / full_well_e + read_noise^2``. It matches Poisson shot noise above ~20 electrons (x > 0.005)
    and is four times cheaper to draw than ``Generator.poisson`` on a 640x480 frame. ``normals``: the
    standard normal draws of the image's shape, when the caller drew them ahead (``noise_rng`` is then not
    used); the same call on ``noise_rng`` gives the same frame.
    """
    signal = np.clip(_float(linear), 0.0, 1.0)
    std = np.sqrt(signal / full_well_e + read_noise**2)
    if normals is None:
        normals = noise_rng.standard_normal(signal.shape, dtype=signal.dtype)
    elif normals.shape != signal.shape:
        raise MarvoError(f"add_sensor_noise: normals {normals.shape} do not match the image {signal.shape}")
    noisy = signal + std * normals.astype(signal.dtype, copy=False)
    return np.clip(noisy, 0.0, 1.0)


def noise_at_gain(analog_gain: float, full_well_e: float = FULL_WELL_E, read_noise: float = READ_NOISE) -> dict:
    """``add_sensor_noise``'s ``full_well_e`` and ``read_noise`` at an analog gain ``analog_gain`` over the base
    gain: the same output level then holds ``1 / gain`` as many electrons (shot-noise variance ``gain x /
    full_well_e``) and the read noise, referred to the input, is amplified with the signal (std ``gain *
    read_noise``). A brighter exposure by a longer shutter would collect more electrons instead; a camera at its
    longest shutter brightens by gain, and its noise grows so."""
    if not (np.isfinite(analog_gain) and analog_gain > 0):
        raise ValueError(f"analog gain {analog_gain} must be a positive number")
    return {"full_well_e": full_well_e / analog_gain, "read_noise": read_noise * analog_gain}


def _float(x) -> np.ndarray:
    x = np.asarray(x)
    return x if x.dtype in (np.float32, np.float64) else x.astype(np.float64)
