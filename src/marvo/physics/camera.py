"""Pinhole-camera geometry the water model needs: metric range along each pixel's ray."""
from __future__ import annotations

import numpy as np

from marvo.errors import MarvoError


def depth_to_range(depth_z: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Range along the ray (metres) from z-depth (metres): ``z * sqrt(((u-cx)/fx)^2 + ((v-cy)/fy)^2 + 1)``.

    ``depth_z`` is ``(H, W)``; pixel ``(u, v)`` is column ``u``, row ``v``, centres at integers. A negative
    ``fy`` (ICL-NUIM's y-up convention) gives the same range, since only the squared ray slope enters.
    Zero depth (no measurement) stays zero. Returns ``(H, W)`` float64.
    """
    depth_z = np.asarray(depth_z, dtype=np.float64)
    if depth_z.ndim != 2:
        raise MarvoError(f"depth map has shape {depth_z.shape}; pass a single-channel (H, W) z-depth in metres")
    if fx == 0 or fy == 0 or not np.all(np.isfinite([fx, fy, cx, cy])):
        raise MarvoError(f"intrinsics fx={fx} fy={fy} cx={cx} cy={cy} are not usable; fx and fy must be non-zero")
    h, w = depth_z.shape
    slope_x = (np.arange(w, dtype=np.float64) - cx) / fx
    slope_y = (np.arange(h, dtype=np.float64) - cy) / fy
    return depth_z * np.sqrt(slope_x[None, :] ** 2 + slope_y[:, None] ** 2 + 1.0)
