"""Motion blur over the exposure: the frame is the mean of the radiance the sensor sees while the shutter is
open, from ``t - e/2`` to ``t + e/2`` (the frame's timestamp is the middle of its exposure).

The exact mean renders the view at sub-frame poses and averages them (``exposure_average``). The dive uses a
cheaper equivalent, ``reprojection_blur``: the seabed is static, so the image at a sub-frame pose is the
middle image moved by each pixel's own flow, which its metric depth and the two poses give exactly; the
frame is the middle image sampled along that flow (first order in the flow's change across the image, the
path between the exposure's two ends taken as straight). What it cannot move right: occlusion edges, and
light that moves with the camera (the lamps' beam and haze), smeared with the seabed although they stay put
in the image; both are smooth or rare at survey speeds. docs/simulator.md (Motion blur) measures it against
``exposure_average`` on a frame.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from marvo.sim.camera import pinhole_px

#: samples along the flow: at most this many, spaced by at most SAMPLE_SPACING_PX
MAX_SAMPLES = 64
SAMPLE_SPACING_PX = 0.5
#: rays that hit nothing move as points this far away (rotation only)
FAR_M = 1000.0


def subframe_offsets(exposure_s: float, n: int) -> np.ndarray:
    """Midpoint-rule times ``(n,)`` in ``[-e/2, e/2]`` relative to the frame's timestamp."""
    return (np.arange(n) + 0.5) / n * exposure_s - 0.5 * exposure_s


def _project(points_w: list, T_wc: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``pinhole_px`` ``(H, W, 2)`` of world points given as three ``(H, W)`` coordinate arrays, moved into the
    camera by columns (an ``(N, 3)`` product is several times slower)."""
    R, t = np.asarray(T_wc, float)[:3, :3], np.asarray(T_wc, float)[:3, 3]
    d = [points_w[k] - t[k] for k in range(3)]
    x_c = np.stack([d[0] * R[0, m] + d[1] * R[1, m] + d[2] * R[2, m] for m in range(3)], -1)
    return pinhole_px(x_c.reshape(-1, 3), K).reshape(x_c.shape[:-1] + (2,))


def pixel_flow(depth: np.ndarray, K: np.ndarray, T_mid: np.ndarray, T_start: np.ndarray, T_end: np.ndarray):
    """Where each pixel of the middle view ``(H, W)`` sits at the exposure's start and end: two ``(H, W, 2)``
    pixel positions, from the z-depth ``depth`` (0 = no hit: a point at ``FAR_M``)."""
    height, width = depth.shape
    K = np.asarray(K, float)
    z = np.where(depth > 0, depth, FAR_M).astype(float)
    x = (np.arange(width, dtype=float) - K[0, 2]) / K[0, 0] * z
    y = ((np.arange(height, dtype=float) - K[1, 2]) / K[1, 1])[:, None] * z
    R, t = np.asarray(T_mid, float)[:3, :3], np.asarray(T_mid, float)[:3, 3]
    x_w = [x * R[k, 0] + y * R[k, 1] + z * R[k, 2] + t[k] for k in range(3)]
    return _project(x_w, T_start, K), _project(x_w, T_end, K)


def blur_length_px(depth, K, T_mid, T_start, T_end) -> np.ndarray:
    """Length ``(H, W)`` in pixels of each pixel's path over the exposure."""
    a, b = pixel_flow(depth, K, T_mid, T_start, T_end)
    return np.hypot(b[..., 0] - a[..., 0], b[..., 1] - a[..., 1])


def reprojection_blur(image: np.ndarray, depth: np.ndarray, K: np.ndarray, T_mid: np.ndarray, T_start: np.ndarray,
                      T_end: np.ndarray) -> np.ndarray:
    """The middle view ``image (H, W, C)`` float32 averaged along each pixel's flow from ``T_start`` to
    ``T_end`` (camera-to-world poses at the exposure's ends; ``T_mid`` the image's own pose)."""
    import cv2

    a, b = pixel_flow(depth, K, T_mid, T_start, T_end)
    length = float(np.hypot(b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]).max())
    n = min(MAX_SAMPLES, int(np.ceil(length / SAMPLE_SPACING_PX)) + 1)
    if length == 0.0:
        return image
    height, width = depth.shape
    us, vs = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
    out = np.zeros_like(image, dtype=np.float32)
    for s in (np.arange(n) + 0.5) / n:
        where = a + s * (b - a)  # the point of pixel (u, v) at this sub-frame; the sub-frame sees at (u, v)
        # what the middle image holds at (u, v) - flow, to first order
        mx = (2 * us - where[..., 0]).astype(np.float32)
        my = (2 * vs - where[..., 1]).astype(np.float32)
        out += cv2.remap(np.ascontiguousarray(image, np.float32), mx, my, cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)
    return out / np.float32(n)


def exposure_average(render: Callable[[float], np.ndarray], exposure_s: float, n: int) -> np.ndarray:
    """The exact sub-frame mean: ``render(offset)`` (the noise-free linear view at the frame's time plus
    ``offset`` seconds) averaged over ``n`` midpoint offsets across the exposure."""
    frames = [np.asarray(render(float(dt)), np.float64) for dt in subframe_offsets(exposure_s, n)]
    return np.mean(frames, axis=0).astype(np.float32)
