"""Camera pose pairs over a seafloor that see common ground: training pairs for the matcher room.

``sample_pair_poses`` draws a first view at 1-6 m altitude, looking down or forward, and a second view
displaced and rotated from it, and keeps the pair once a low-resolution depth check says at least
``min_overlap`` of the first view's ground is visible, unoccluded, in the second.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marvo.errors import MarvoError
from marvo.sim.render import cast_view
from marvo.sim.scene import Seafloor


@dataclass(frozen=True)
class PosePair:
    """Two camera-to-world poses (OpenCV camera frame) and the measured co-visible fraction of view 0."""

    T_wc0: np.ndarray
    T_wc1: np.ndarray
    overlap: float
    camera: str


def look_pose(position: np.ndarray, yaw: float, tilt: float, roll: float = 0.0) -> np.ndarray:
    """Camera-to-world pose at ``position`` whose optical axis points along heading ``yaw`` (radians from
    world x), ``tilt`` below the horizon (pi/2 = straight down), rolled by ``roll`` about the axis."""
    f = np.array([np.cos(yaw) * np.cos(tilt), np.sin(yaw) * np.cos(tilt), -np.sin(tilt)])
    r = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    d = np.cross(f, r)
    c, s = np.cos(roll), np.sin(roll)
    T = np.eye(4)
    T[:3, :3] = np.stack([c * r + s * d, -s * r + c * d, f], axis=1)
    T[:3, 3] = position
    return T


def covisible_fraction(scene: Seafloor, T_wc0: np.ndarray, T_wc1: np.ndarray, K: np.ndarray, width: int,
                       height: int, tolerance: float = 0.05) -> float:
    """Fraction of view 0's ground pixels that view 1 sees unoccluded (relative depth tolerance)."""
    geo0 = cast_view(scene, T_wc0, K, width, height)
    geo1 = cast_view(scene, T_wc1, K, width, height)
    d0, d1 = geo0["depth"], geo1["depth"]
    v, u = np.nonzero(np.isfinite(d0))
    if u.size == 0:
        return 0.0
    cam0 = np.stack([(u - K[0, 2]) / K[0, 0] * d0[v, u], (v - K[1, 2]) / K[1, 1] * d0[v, u], d0[v, u]], axis=1)
    world = cam0 @ T_wc0[:3, :3].T + T_wc0[:3, 3]
    cam1 = (world - T_wc1[:3, 3]) @ T_wc1[:3, :3]
    z = cam1[:, 2]
    front = z > 1e-3
    u1 = np.round(K[0, 0] * cam1[:, 0] / np.where(front, z, 1.0) + K[0, 2]).astype(int)
    v1 = np.round(K[1, 1] * cam1[:, 1] / np.where(front, z, 1.0) + K[1, 2]).astype(int)
    inside = front & (u1 >= 0) & (u1 < width) & (v1 >= 0) & (v1 < height)
    seen = np.zeros(u.size, bool)
    ref = d1[v1[inside], u1[inside]]
    seen[inside] = np.abs(ref - z[inside]) < tolerance * z[inside] + 0.02
    return float(seen.mean())


def sample_pair_poses(scene: Seafloor, rng: np.random.Generator, K: np.ndarray | None = None, width: int = 640,
                      height: int = 480, camera: str | None = None, min_overlap: float = 0.3,
                      altitude: tuple[float, float] = (1.0, 6.0), extent_m: float = 300.0,
                      max_tries: int = 50, centre: tuple[float, float] = (0.0, 0.0)) -> PosePair:
    """Draw two camera poses over ``scene`` whose views overlap by at least ``min_overlap``.

    Args:
        scene: a ``Seafloor``.
        rng: the only source of randomness (same generator state, same pair).
        K, width, height: the camera (default: the simulator's 640x480 camera, fx = 0.75 width);
            the overlap is checked at 1/8 of this resolution.
        camera: "down", "forward", or None to draw one of the two.
        min_overlap: fraction of view 0's ground that view 1 must see.
        altitude: metres above the ground under each camera.
        extent_m, centre: view 0 is drawn in the square ``centre +- extent_m``.
    """
    from marvo.sim.camera import CameraRig

    if camera not in (None, "down", "forward"):
        raise MarvoError(f"sample_pair_poses: camera {camera!r} is unknown; use 'down', 'forward' or None")
    if not 0.0 <= min_overlap < 1.0:
        raise MarvoError(f"sample_pair_poses: min_overlap {min_overlap} must lie in [0, 1)")
    if K is None:
        K = CameraRig("down", width, height, 10.0).K
    K = np.asarray(K, dtype=np.float64)
    scale = 0.125
    K_small = K.copy()
    K_small[:2] *= scale
    K_small[0, 2] = (K[0, 2] + 0.5) * scale - 0.5
    K_small[1, 2] = (K[1, 2] + 0.5) * scale - 0.5
    ws, hs = max(int(width * scale), 8), max(int(height * scale), 8)
    lo, hi = altitude
    for _ in range(max_tries):
        kind = camera or ("down" if rng.uniform() < 0.5 else "forward")
        xy = np.asarray(centre, float) + rng.uniform(-extent_m, extent_m, 2)
        a0 = rng.uniform(lo, hi)
        yaw0 = rng.uniform(-np.pi, np.pi)
        tilt0 = np.pi / 2 - rng.uniform(0.0, 0.2) if kind == "down" else rng.uniform(np.radians(15), np.radians(45))
        ground0 = float(scene.height_at(xy[0], xy[1]))
        T0 = look_pose(np.array([xy[0], xy[1], ground0 + a0]), yaw0, tilt0, rng.normal(0.0, 0.05))
        # the second view moves by a fraction of the ground footprint, as consecutive keyframes do
        reach = a0 * width / K[0, 0] * (0.45 if kind == "down" else 0.8)
        step = rng.uniform(0.1, 1.0) * reach
        heading = rng.uniform(-np.pi, np.pi)
        xy1 = xy + step * np.array([np.cos(heading), np.sin(heading)])
        a1 = float(np.clip(a0 * np.exp(rng.normal(0.0, 0.15)), lo, hi))
        ground1 = float(scene.height_at(xy1[0], xy1[1]))
        tilt1 = float(np.clip(tilt0 + rng.normal(0.0, 0.08), np.radians(10), np.pi / 2))
        T1 = look_pose(np.array([xy1[0], xy1[1], ground1 + a1]), yaw0 + rng.normal(0.0, 0.35), tilt1,
                       rng.normal(0.0, 0.05))
        overlap = covisible_fraction(scene, T0, T1, K_small, ws, hs)
        if overlap >= min_overlap:
            return PosePair(T0, T1, overlap, kind)
    raise MarvoError(f"sample_pair_poses: no pair with overlap >= {min_overlap} in {max_tries} tries; lower min_overlap")
