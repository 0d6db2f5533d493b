"""Pairs from the dive simulator (``marvo.sim``): procedural seafloors seen from two AUV poses.

Used when the simulator's scene and renderer are installed (``sim_available``); each pair draws a scene
seed, an altitude (1-8 m), a down-looking pose with tilt, a second pose at a baseline of 5-40 % of the
footprint and one water type, and keeps the pair only if at least ``min_overlap`` of image 0's cells
have a valid ground-truth match in image 1.
"""
from __future__ import annotations

import importlib.util

import numpy as np
from scipy.spatial.transform import Rotation

from marvo.matching.pairs import WATER_TYPES, intrinsics_for, look_down_pose, relative_pose


def sim_available() -> bool:
    """True when ``marvo.sim.scene`` and ``marvo.sim.render`` can be imported."""
    try:
        return all(importlib.util.find_spec(m) is not None for m in ("marvo.sim.scene", "marvo.sim.render"))
    except ModuleNotFoundError:
        return False


def overlap_fraction(depth0, depth1, T_0to1, K, stride: int = 8) -> float:
    """Fraction of image 0's stride-``stride`` cells with a valid, unoccluded match in image 1."""
    import torch

    from marvo.matching.supervision import grid_points, warp_points

    H, W = depth0.shape
    h, w = -(-H // stride), -(-W // stride)
    pts = grid_points(h, w, stride, 1, "cpu")
    t = lambda a: torch.from_numpy(np.asarray(a, np.float32))[None]  # noqa: E731
    valid, _ = warp_points(pts, t(depth0), t(depth1), t(T_0to1), t(K), t(K))
    return float(valid.float().mean())


class SimPairSource:
    """Pairs rendered by ``marvo.sim.render.render_view`` over ``marvo.sim.scene.Seafloor`` scenes."""

    def __init__(self, image_size=(320, 240), seed: int = 0, water_types=WATER_TYPES, min_overlap: float = 0.3,
                 scenes_per_seed: int = 1000):
        self.size = tuple(image_size)
        self.rng = np.random.default_rng([seed, 13])
        self.seed = seed
        self.water_types = tuple(water_types)
        self.min_overlap = min_overlap
        self.scenes_per_seed = scenes_per_seed
        self._scene = None
        self._scene_id = None

    def _scene_for(self, scene_id: int):
        from marvo.sim.scene import Seafloor

        if scene_id != self._scene_id:
            self._scene, self._scene_id = Seafloor(scene_id), scene_id
        return self._scene

    def sample(self, water_type: str | None = None, max_tries: int = 10) -> dict:
        from marvo.physics.water import sample_water
        from marvo.sim.render import render_view

        W, H = self.size
        # a fresh scene every few pairs: scene construction costs more than a render
        scene_id = self.seed * self.scenes_per_seed + int(self.rng.integers(self.scenes_per_seed))
        scene = self._scene_for(scene_id if self._scene_id is None or self.rng.random() < 0.25 else self._scene_id)
        water = sample_water(self.rng, water_type or self.water_types[int(self.rng.integers(len(self.water_types)))])
        best = None
        for _ in range(max_tries):
            K = intrinsics_for(W, H, self.rng.uniform(55, 85))
            altitude = self.rng.uniform(1.0, 8.0)
            footprint = altitude * W / K[0, 0]
            xy0 = self.rng.uniform(-20, 20, 2)
            T_w0 = look_down_pose(self.rng, altitude, 25.0, xy=xy0)
            T_w1 = look_down_pose(self.rng, altitude * self.rng.uniform(0.8, 1.25), 25.0,
                                  xy=xy0 + self.rng.uniform(-1, 1, 2) * self.rng.uniform(0.05, 0.4) * footprint)
            T_w1[:3, :3] = Rotation.from_euler("z", self.rng.uniform(-0.5, 0.5)).as_matrix() @ T_w0[:3, :3]
            T_w0[2, 3] += _ground_height(scene, xy0)
            T_w1[2, 3] += _ground_height(scene, xy0)
            v0 = render_view(scene, T_w0, K, W, H, water, rng=self.rng)
            v1 = render_view(scene, T_w1, K, W, H, water, rng=self.rng)
            T = relative_pose(T_w0, T_w1)
            ov = overlap_fraction(v0["depth"], v1["depth"], T, K)
            best = (v0, v1, K, T)
            if ov >= self.min_overlap:
                break
        v0, v1, K, T = best
        out = {"K": K.astype(np.float32), "T_0to1": T.astype(np.float32), "water": water.type_name,
               "B_inf": np.asarray(v0["B_inf"], np.float32)}
        for s, v in ((0, v0), (1, v1)):
            out[f"image{s}"] = (np.asarray(v["rgb"], np.float32) / 255.0)
            out[f"depth{s}"] = np.asarray(v["depth"], np.float32)
            rng_m = np.asarray(v["range"], np.float32)
            out[f"range{s}"] = np.where(rng_m > 0, rng_m, 15.0).astype(np.float32)
            out[f"beta{s}"] = np.asarray(v["beta"], np.float32)
        return out


def _ground_height(scene, xy) -> float:
    """Seafloor height under ``xy`` when the scene offers it (so altitude is above the ground)."""
    for name in ("height", "height_at", "elevation"):
        fn = getattr(scene, name, None)
        if callable(fn):
            try:
                return float(np.asarray(fn(np.array([xy[0]]), np.array([xy[1]]))).ravel()[0])
            except TypeError:
                continue
    return 0.0
