"""Pairs from the dive simulator (``marvo.sim``): procedural seafloors seen from two AUV poses.

Each pair draws a scene seed, a field of view (55-85 deg), one water type and two poses from the simulator's
``sample_pair_poses`` (down- or forward-looking, 1-6 m altitude, overlap >= ``min_overlap``). Each scene is one
of ``seabeds`` (``sim.scene.SEABEDS`` names, taken in turn by scene seed); over a structure's seabed
(pipeline, wreck) the first view is drawn within ``SITE_EXTENT_M`` of the structure's site.
"""
from __future__ import annotations

import numpy as np
from marvo.matching.pairs import WATER_TYPES, intrinsics_for, relative_pose, swapped_pair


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


#: over a pipeline or a wreck the first view is drawn in this half-width (m) around its site (the wreck's
#: debris lies within 8 m of it), so that the structure is in view
SITE_EXTENT_M = 6.0


class SimPairSource:
    """Pairs rendered by ``marvo.sim.render.render_view`` over ``marvo.sim.scene.Seafloor`` scenes."""

    def __init__(self, image_size=(320, 240), seed: int = 0, water_types=WATER_TYPES, min_overlap: float = 0.3,
                 scenes_per_seed: int = 1000, reuse: int = 1, seabeds: tuple[str, ...] = ("mixed",)):
        from marvo.sim.scene import check_seabed

        if reuse < 1:
            raise ValueError(f"reuse {reuse}: must be >= 1")
        if not seabeds:
            raise ValueError("seabeds: name at least one (sim.scene.SEABEDS)")
        for name in seabeds:
            check_seabed(name)
        self.seabeds = tuple(seabeds)
        self.size = tuple(image_size)
        self.rng = np.random.default_rng([seed, 13])
        self.seed = seed
        self.water_types = tuple(water_types)
        self.min_overlap = min_overlap
        self.scenes_per_seed = scenes_per_seed
        self._scene = None
        self._scene_id = None
        self.reuse = int(reuse)
        self._last, self._served = None, 0

    def _scene_for(self, scene_id: int):
        from marvo.sim.scene import Seafloor

        if scene_id != self._scene_id:
            seabed = self.seabeds[scene_id % len(self.seabeds)]
            self._scene, self._scene_id = Seafloor(scene_id, seabed=seabed), scene_id
        return self._scene

    def sample(self, water_type: str | None = None) -> dict:
        """A pair; with ``reuse`` > 1 each render is returned ``reuse`` times, every other time swapped."""
        if self._last is not None and self._served < self.reuse and water_type is None:
            self._served += 1
            return swapped_pair(self._last) if self._served % 2 == 0 else self._last
        self._last, self._served = self._render(water_type), 1
        return self._last

    def _render(self, water_type: str | None) -> dict:
        from marvo.physics.water import sample_water
        from marvo.sim.render import render_view
        from marvo.sim.scene import sample_pair_poses

        W, H = self.size
        # a fresh scene for about every fourth pair: building a scene costs more than a render
        if self._scene_id is None or self.rng.random() < 0.25:
            self._scene_for(self.seed * self.scenes_per_seed + int(self.rng.integers(self.scenes_per_seed)))
        scene = self._scene
        water = sample_water(self.rng, water_type or self.water_types[int(self.rng.integers(len(self.water_types)))])
        K = intrinsics_for(W, H, self.rng.uniform(55, 85))
        around = {} if scene.site is None else {"centre": scene.site[:2], "extent_m": SITE_EXTENT_M}
        poses = sample_pair_poses(scene, self.rng, K=K, width=W, height=H, min_overlap=self.min_overlap, **around)
        v0 = render_view(scene, poses.T_wc0, K, W, H, water, rng=self.rng)
        v1 = render_view(scene, poses.T_wc1, K, W, H, water, rng=self.rng)
        T = relative_pose(poses.T_wc0, poses.T_wc1)
        out = {"K": K.astype(np.float32), "T_0to1": T.astype(np.float32), "water": water.type_name, "seabed": scene.seabed,
               "B_inf": np.asarray(v0["B_inf"], np.float32)}
        for s, v in ((0, v0), (1, v1)):
            out[f"image{s}"] = np.asarray(v["rgb"], np.float32) / 255.0
            out[f"depth{s}"] = np.asarray(v["depth"], np.float32)
            rng_m = np.asarray(v["range"], np.float32)
            out[f"range{s}"] = np.where(rng_m > 0, rng_m, 15.0).astype(np.float32)  # no hit: open water
            out[f"beta{s}"] = np.asarray(v["beta"], np.float32)
        return out
