"""Underwater physics: image formation (Eq. 1, 6, 7, 8), water types and sampling, sensor, camera range.

- ``formation``: torch, batched ``(B, C, H, W)`` and differentiable; numpy in ``(H, W, C)`` too.
- ``water``: the Jerlov library, ``WaterParams``, ``sample_water``, ``render_underwater``.
- ``sensor``: sRGB transfer curves, Poisson-Gaussian noise.
- ``camera``: ``depth_to_range``.
"""
from marvo.physics.camera import depth_to_range
from marvo.physics.formation import MAX_OPTICAL_DEPTH, gamma_mask, invert_formation, revised_formation, simplified_formation
from marvo.physics.water import JERLOV_TYPES, WaterParams, render_underwater, sample_water, water_group

__all__ = [
    "JERLOV_TYPES", "MAX_OPTICAL_DEPTH", "WaterParams", "depth_to_range", "gamma_mask", "invert_formation",
    "render_underwater", "revised_formation", "sample_water", "simplified_formation", "water_group",
]
