"""Underwater image formation: the revised model (Eq. 1), the simplified model PARA uses (Eq. 6), its
inversion J_hat (Eq. 7) and the radiance correction mask Gamma (Eq. 8).

One batched, differentiable torch implementation on ``(B, C, H, W)`` tensors. Every function also
accepts numpy arrays in image layout (``J (H, W, 3)``, range ``(H, W)``, coefficients ``(H, W, 3)`` or
``(3,)``) and then returns numpy arrays in the same layout; that path runs the same torch kernels on
zero-copy views (the formulas are elementwise, so they broadcast in either layout).

Optical depth ``beta * z`` is clamped at ``MAX_OPTICAL_DEPTH`` inside the inversion, so ``exp(beta z)``
never exceeds ``exp(5) ~ 148``: beyond that even a white object's direct signal (< 0.0067) is below the
shot noise of a mid-level haze (std 0.009 at 0.3, see ``sensor``) and cannot be recovered anyway, and an
unclamped inverse overflows at long range.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from marvo.errors import MarvoError

#: Largest optical depth ``beta * z`` the inversion undoes (transmission ``exp(-5) ~ 0.0067``).
MAX_OPTICAL_DEPTH = 5.0


def revised_formation(
    J: torch.Tensor,
    rng: torch.Tensor,
    beta_D: torch.Tensor,
    beta_B: torch.Tensor,
    B_inf: torch.Tensor,
    W: torch.Tensor | None = None,
) -> torch.Tensor:
    """Eq. 1, Akkaynak-Treibitz: ``I = J W exp(-beta_D z) + B_inf (1 - exp(-beta_B z))``.

    Args:
        J: ``(B, 3, H, W)`` in-air radiance, linear RGB in [0, 1].
        rng: ``(B, 1, H, W)`` range along the ray in metres.
        beta_D: ``(B, 3, H, W)`` or ``(B, 3, 1, 1)`` direct-signal attenuation at this range (1/m);
            range-dependent, see ``WaterParams.beta_D``.
        beta_B: ``(B, 3, H, W)`` or ``(B, 3, 1, 1)`` backscatter coefficient (1/m).
        B_inf: ``(B, 3, H, W)`` or ``(B, 3, 1, 1)`` veiling light, linear RGB.
        W: ``(B, 3, 1, 1)`` illumination (downwelling) gain; ``None`` means 1.

    Returns:
        ``(B, 3, H, W)`` underwater image, linear RGB (not clipped: the sensor model clips).
    """
    if isinstance(J, np.ndarray):
        return _numpy_call(_revised, J, rng, beta_D, beta_B, B_inf, W)
    _check_image(J, "J")
    return _revised(J, rng, beta_D, beta_B, B_inf, W)


def simplified_formation(J: torch.Tensor, z: torch.Tensor, beta: torch.Tensor, B_inf: torch.Tensor) -> torch.Tensor:
    """Eq. 6: ``I = J exp(-beta z) + B_inf (1 - exp(-beta z))``, one ``beta`` for signal and backscatter.

    Shapes: ``J (B, 3, H, W)``, ``z (B, 1, H, W)`` metres, ``beta`` and ``B_inf`` ``(B, 3, H, W)`` or
    ``(B, 3, 1, 1)``. Returns ``(B, 3, H, W)``.
    """
    if isinstance(J, np.ndarray):
        return _numpy_call(_simplified, J, z, beta, B_inf)
    _check_image(J, "J")
    return _simplified(J, z, beta, B_inf)


def invert_formation(I: torch.Tensor, z: torch.Tensor, beta: torch.Tensor, B_inf: torch.Tensor) -> torch.Tensor:
    """Eq. 7: ``J_hat = (I - B_inf (1 - exp(-tau))) exp(tau)``, ``tau = clamp(beta z, 0, MAX_OPTICAL_DEPTH)``.

    Shapes as ``simplified_formation``; returns ``J_hat (B, 3, H, W)``, unclipped. Exact inverse of
    ``simplified_formation`` wherever ``beta z < MAX_OPTICAL_DEPTH``; finite everywhere.
    """
    if isinstance(I, np.ndarray):
        return _numpy_call(_inverted, I, z, beta, B_inf)
    _check_image(I, "I")
    return _inverted(I, z, beta, B_inf)


def gamma_mask(I: torch.Tensor, J_hat: torch.Tensor, eps: float = 1e-3) -> torch.Tensor:
    """Eq. 8: ``Gamma = (1/3) sum_c J_hat_c / (I_c + eps)``, the channel-aggregated correction mask.

    ``I`` and ``J_hat`` are ``(B, 3, H, W)``; returns ``(B, 1, H, W)``. ``eps`` keeps black pixels finite.
    """
    if eps <= 0:
        raise MarvoError(f"gamma_mask: eps={eps} must be positive (it keeps I_c + eps away from zero)")
    if isinstance(I, np.ndarray):
        return _numpy_call(lambda a, b: (b / (a + eps)).mean(dim=-1), I, J_hat)
    _check_image(I, "I")
    return (J_hat / (I + eps)).mean(dim=1, keepdim=True)


# Elementwise kernels shared by both layouts.
def _revised(J, rng, beta_D, beta_B, B_inf, W):
    direct = J * torch.exp(-beta_D * rng)
    if W is not None:
        direct = direct * W
    return direct + B_inf * (1.0 - torch.exp(-beta_B * rng))


def _simplified(J, z, beta, B_inf):
    t = torch.exp(-beta * z)
    return J * t + B_inf * (1.0 - t)


def _inverted(I, z, beta, B_inf):
    tau = torch.clamp(beta * z, 0.0, MAX_OPTICAL_DEPTH)  # a negative optical depth is unphysical: read as 0
    return (I - B_inf * (1.0 - torch.exp(-tau))) * torch.exp(tau)


def _check_image(x: torch.Tensor, name: str) -> None:
    if x.ndim != 4 or x.shape[1] != 3:
        raise MarvoError(f"{name} has shape {tuple(x.shape)}; pass (B, 3, H, W) tensors or (H, W, 3) numpy arrays")


def _numpy_call(kernel: Callable, image: np.ndarray, *others) -> np.ndarray:
    """Run a kernel on numpy image-layout arguments (zero-copy torch views); return numpy.

    ``image`` is ``(H, W, 3)``; each other argument is ``(H, W, 3)``, ``(3,)``, an ``(H, W)`` range map
    (given a trailing channel axis so it broadcasts) or None. Computes in float32 when every array is
    float32 (rendering speed), else in float64.
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3:
        raise MarvoError(f"image has shape {image.shape}; pass (H, W, 3) numpy arrays or (B, 3, H, W) tensors")
    arrays = [image] + [None if a is None else np.asarray(a) for a in others]
    dtype = np.float32 if all(a.dtype == np.float32 for a in arrays if a is not None) else np.float64
    tensors = []
    for a in arrays:
        if a is not None:
            if a.shape == image.shape[:2]:
                a = a[..., None]
            if a.shape not in ((3,), image.shape, image.shape[:2] + (1,)):
                raise MarvoError(f"array has shape {a.shape} beside an image of {image.shape}; pass (H, W, 3) "
                                 "images, (H, W) range maps or (3,) per-channel coefficients")
            a = torch.from_numpy(np.ascontiguousarray(a, dtype=dtype))
        tensors.append(a)
    with torch.no_grad():
        return kernel(*tensors).numpy()
