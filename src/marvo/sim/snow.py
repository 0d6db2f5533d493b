"""Marine snow: small particles drifting in the water in front of the camera, lit by the vehicle's lamps
(and dimly by daylight), seen through the water between them and the lens.

The particles are a pure function of the dive's seed and the density: space (in coordinates that move with
the water) is cut into ``CELL_M`` cubes, and each cube draws its own Poisson count, positions, sizes and
albedos from a generator seeded by the cube's index, so any frame finds the particles around the camera
without a whole-dive list. The water carries them with a current drawn per dive (0.02-0.1 m/s over the
seabed) while they sink at 0.5-2 mm/s (40-170 m/day: the sinking speeds of marine snow aggregates, A. L.
Alldredge and M. W. Silver, "Characteristics, dynamics and significance of marine snow", Prog. Oceanogr. 20,
1988), and each tumbles on its own small loop (1-3 cm, 2-6 s). Radii follow a power law n(r) ~ r^-3 from
0.25 to 2.5 mm (the slopes of measured snow size spectra lie near -3 to -4).

A particle is a Lambertian sphere: radiance ``rho (gain E_lamp 2/3 + W/2)`` (``2/3`` the disc-averaged
radiance of a sphere lit from the camera's side, the lamps being beside the lens; ``W/2`` daylight from
above), seen as ``L exp(-beta_D(d) d) + B_inf (1 - exp(-beta_B d))`` at distance ``d`` (the daylight's haze in front
of it; the lamps' haze in front of it is left out: it would add at most ``alpha`` times the pixel's lamp haze,
and costs a volume integral per particle).
It covers its projected disc, widened by the defocus of a ``APERTURE_M`` lens focused on the seabed, as a
flux-conserving Gaussian; coverage ``alpha`` composites it over the frame:
``I' = (1 - alpha) I + alpha S``. Sub-frame positions over the exposure streak it (motion blur).
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from marvo.sim.camera import pinhole_px

CELL_M = 0.5
#: particles are drawn from NEAR_M to FAR_M in front of the lens (farther ones are sub-pixel specks)
NEAR_M, FAR_M = 0.08, 4.0
RADIUS_RANGE_M = (0.25e-3, 2.5e-3)
#: radius classes (m) a cube draws separately: far away, only the big ones are drawn
SIZE_CLASSES = ((0.25e-3, 0.5e-3), (0.5e-3, 1.0e-3), (1.0e-3, 2.5e-3))
#: the lens aperture (a 6 mm lens at f/2.8) and the seabed it is focused on, for the defocus of near snow
APERTURE_M = 2.0e-3
#: a stamp is cut at this many pixels from its centre (near, defocused particles are wider but faint)
MAX_STAMP_PX = 24
#: particles whose disc is smaller than this (pixels, radius) are not drawn (a 0.25 mm floc beyond 1.2 m at
#: fx = 480, 640x480): at most 3 % of a pixel, they are the water's own turbidity, which Eq. 1 already has
MIN_RADIUS_PX = 0.1
SPHERE_LIT_FROM_CAMERA = 2.0 / 3.0
DAYLIGHT_SHARE = 0.5
_OFFSET = 1 << 20  # cube indices shifted to non-negative seeds


@dataclass(frozen=True)
class MarineSnow:
    """The snow of one dive: ``density`` particles per cubic metre, moved by ``velocity (3,)`` m/s (world,
    z up: the current and the sinking); ``seed`` picks every particle."""

    seed: int
    density: float
    velocity: tuple[float, float, float]

    @classmethod
    def draw(cls, seed: int, density: float) -> MarineSnow:
        rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 9]))
        heading, speed, sink = rng.uniform(0, 2 * np.pi), rng.uniform(0.02, 0.10), rng.uniform(0.5e-3, 2.0e-3)
        return cls(int(seed), float(density), (speed * np.cos(heading), speed * np.sin(heading), -sink))

    def particles(self, lo: np.ndarray, hi: np.ndarray, t: float, keep=None) -> dict[str, np.ndarray]:
        """The particles that can be inside the world box ``lo..hi`` (3,) near time ``t``: ``base (M, 3)``
        positions at t = 0 in the water's coordinates, ``radius (M,)`` m, ``albedo (M,)``, ``loop (M, 3)``
        tumbling amplitude m, ``period (M,)`` s, ``phase (M, 3)``; ``at(particles, t)`` places them.

        ``keep``: a function of cube centres ``(C, 3)`` (world, at ``t``) giving the smallest radius (m) that
        can show in each cube (``inf``: skip the cube). Each cube draws its particles class by class of
        ``SIZE_CLASSES``, biggest first, from its own generator, so the classes it leaves out where they are
        too small to see change nothing in the ones it draws."""
        u = np.asarray(self.velocity)
        pad = 0.05  # the largest tumbling loop, and a little more
        first = np.floor((np.asarray(lo) - u * t - pad) / CELL_M).astype(np.int64)
        last = np.floor((np.asarray(hi) - u * t + pad) / CELL_M).astype(np.int64)
        grid = np.stack(np.meshgrid(*[np.arange(a, b + 1) for a, b in zip(first, last)], indexing="ij"), -1).reshape(-1, 3)
        smallest = np.zeros(len(grid)) if keep is None else keep((grid + 0.5) * CELL_M + u * t)
        # the classes each cube draws, biggest first: those whose largest radius can show there
        top = np.array([r1 for _, r1 in SIZE_CLASSES[::-1]])
        classes = (top[None, :] >= smallest[:, None]).cumprod(1).sum(1)
        parts = [p for (ix, iy, iz), k in zip(grid.tolist(), classes.tolist()) if k
                 for p in [_cube_classes(self.seed, self.density, ix, iy, iz, k)] if p is not None]
        if not parts:
            return {k: np.zeros((0, 3) if k in ("base", "loop", "phase") else 0) for k in
                    ("base", "radius", "albedo", "loop", "period", "phase")}
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    def at(self, particles: dict, t: float) -> np.ndarray:
        """World positions ``(M, 3)`` of ``particles`` at time ``t``."""
        swirl = particles["loop"] * np.sin(2 * np.pi * t / particles["period"][:, None] + particles["phase"])
        return particles["base"] + np.asarray(self.velocity) * t + swirl


class _CubeCache:
    """The particles of the cubes drawn lately, least recently used first out, within ``budget`` particles in all
    (12 floats each: 500000 are about 48 MB, tens of frames of snow at any density)."""

    def __init__(self, budget: int = 500_000):
        self.budget, self.size, self.hits = budget, 0, 0
        self._store: OrderedDict = OrderedDict()

    def clear(self) -> None:
        self._store.clear()
        self.size = self.hits = 0

    def get(self, key: tuple, make):
        if key in self._store:
            self._store.move_to_end(key)
            self.hits += 1
            return self._store[key]
        value = make()
        n = 0 if value is None else len(value["radius"])
        self._store[key] = value
        self.size += n
        while self.size > self.budget and len(self._store) > 1:
            _, old = self._store.popitem(last=False)
            self.size -= 0 if old is None else len(old["radius"])
        return value


_CUBES = _CubeCache()


def _cube_classes(seed: int, density: float, ix: int, iy: int, iz: int, classes: int) -> dict | None:
    """The particles of cube (ix, iy, iz) in the first ``classes`` of ``SIZE_CLASSES`` from the biggest, drawn
    from the cube's own generator (None if there are none). The biggest class first: leaving out the (smaller)
    rest only cuts the stream short. Kept in ``_CUBES`` for the next frames, which see most of the same cubes;
    callers must not change the arrays."""
    def draw():
        rng = np.random.default_rng([seed & 0xFFFFFFFF, 9, ix + _OFFSET, iy + _OFFSET, iz + _OFFSET])
        parts = []
        for r0, r1 in SIZE_CLASSES[::-1][:classes]:
            n = rng.poisson(density * CELL_M**3 * _class_share(r0, r1))
            if n:
                parts.append(_cube(rng, n, np.array([ix, iy, iz]) * CELL_M, r0, r1))
        if not parts:
            return None
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    return _CUBES.get((seed, density, ix, iy, iz, classes), draw)


def _class_share(r0: float, r1: float) -> float:
    """The fraction of all particles (n(r) ~ r^-3 on RADIUS_RANGE_M) with radius in [r0, r1]."""
    lo, hi = RADIUS_RANGE_M
    return (r0**-2 - r1**-2) / (lo**-2 - hi**-2)


def _cube(rng: np.random.Generator, n: int, corner: np.ndarray, r0: float, r1: float) -> dict[str, np.ndarray]:
    # inverse CDF of n(r) ~ r^-3 on [r0, r1]
    radius = 1.0 / np.sqrt(r0**-2 - rng.random(n) * (r0**-2 - r1**-2))
    return {"base": corner + rng.random((n, 3)) * CELL_M, "radius": radius, "albedo": rng.uniform(0.4, 0.9, n),
            "loop": rng.uniform(0.005, 0.015, (n, 3)), "period": rng.uniform(2.0, 6.0, n),
            "phase": rng.uniform(0, 2 * np.pi, (n, 3))}


def _view_volume(poses: list[np.ndarray], K: np.ndarray, width: int, height: int, far: float):
    """World box around the snow volume (up to z-depth ``far``) of every pose, and a function of cube centres
    giving the smallest particle radius that can show in each (``inf`` for cubes outside every frustum)."""
    corners = np.array([[0, 0], [width - 1, 0], [0, height - 1], [width - 1, height - 1]], float)
    rays = np.stack([(corners[:, 0] - K[0, 2]) / K[0, 0], (corners[:, 1] - K[1, 2]) / K[1, 1], np.ones(4)], 1)
    pts = [T[:3, 3] for T in poses] + [T[:3, 3] + far * rays @ T[:3, :3].T for T in poses]
    pts = np.vstack([np.atleast_2d(p) for p in pts])
    half = 0.5 * np.sqrt(3.0) * CELL_M + 0.05  # a cube's half-diagonal and the tumbling loop
    tx = max(abs(rays[:, 0]).max(), 1e-3)
    ty = max(abs(rays[:, 1]).max(), 1e-3)

    f = 0.5 * (K[0, 0] + K[1, 1])

    def smallest(centres: np.ndarray) -> np.ndarray:
        r_min = np.full(len(centres), np.inf)
        for T in poses:
            x = (centres - T[:3, 3]) @ T[:3, :3]
            z = x[:, 2]
            ok = (z > -half) & (z < far + half) & (np.abs(x[:, 0]) < tx * np.maximum(z, 0) + half * np.hypot(1, tx)) \
                & (np.abs(x[:, 1]) < ty * np.maximum(z, 0) + half * np.hypot(1, ty))
            r_min = np.where(ok, np.minimum(r_min, MIN_RADIUS_PX * np.maximum(z - half, NEAR_M) / f), r_min)
        return r_min

    return pts.min(0), pts.max(0), smallest


def snow_layer(snow: MarineSnow, times: np.ndarray, poses: list[np.ndarray], K: np.ndarray, width: int, height: int,
               depth: np.ndarray, water=None, lamps: tuple = (), gain: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The particles' coverage ``alpha (H, W)`` in [0, 1] and the radiance they show ``(H, W, 3)`` (as recorded:
    exposed, through the water), averaged over the exposure from ``times[0]`` to ``times[-1]`` (s; the
    camera-to-world ``poses`` at those times, sampled evenly: the middle one is the frame's).

    ``depth (H, W)``: the seabed's z-depth (0 = no hit), which hides the particles behind it and sets the
    focus; ``lamps`` and ``gain`` as in ``render.render_view``; ``water`` a ``WaterParams`` or None (air).
    Particles whose disc would be under ``MIN_RADIUS_PX`` are not drawn. Each particle takes as many
    sub-frame positions as its streak is long in pixels (at most ``len(times)``)."""
    K = np.asarray(K, float)
    n_pix = width * height
    alpha = np.zeros(n_pix)
    light = np.zeros((n_pix, 3))
    seen_depth = depth[depth > 0]
    # nothing is seen behind the seabed: the volume ends at the farthest ground in view (if all of it is ground)
    far = FAR_M if seen_depth.size < depth.size else min(FAR_M, float(seen_depth.max()) + 0.1)
    lo, hi, keep = _view_volume(poses, K, width, height, far)
    t_mid = 0.5 * (float(times[0]) + float(times[-1]))
    parts = snow.particles(lo, hi, t_mid, keep)
    if len(parts["radius"]):
        f = 0.5 * (K[0, 0] + K[1, 1])
        ctx = {"K": K, "f": f, "width": width, "height": height, "depth": depth, "far": far, "water": water,
               "lamps": lamps, "gain": gain, "focus": float(np.median(seen_depth)) if seen_depth.size else 3.0}
        # the particles that can show: big enough at their distance somewhere in the exposure
        ends = [(poses[0], times[0]), (poses[-1], times[-1])]
        cam = [(snow.at(parts, float(t)) - T[:3, 3]) @ T[:3, :3] for T, t in ends]
        z = np.maximum(np.minimum(cam[0][:, 2], cam[1][:, 2]), 1e-6)
        big = f * parts["radius"] / z >= MIN_RADIUS_PX
        both = [pinhole_px(c[big], K) for c in cam]
        streak = np.linalg.norm(both[1] - both[0], axis=1)
        parts = {k: v[big] for k, v in parts.items()}
        steps = np.clip(np.ceil(streak), 1, len(times)).astype(int) if len(times) > 1 else np.ones(len(streak), int)
        for n in np.unique(steps):
            group = {k: v[steps == n] for k, v in parts.items()}
            for i in range(n):
                s = (i + 0.5) / n  # midpoint rule over the exposure, the poses interpolated
                t = float(times[0]) + s * (float(times[-1]) - float(times[0]))
                T = poses[min(len(poses) - 1, int(s * len(poses)))] if n > 1 else poses[len(poses) // 2]
                _draw(snow, group, t, T, 1.0 / n, ctx, alpha, light)
    a = np.minimum(alpha, 1.0)
    shown = light / np.maximum(alpha, 1e-12)[:, None]
    return a.reshape(height, width), shown.reshape(height, width, 3)


def _draw(snow: MarineSnow, parts: dict, t: float, T: np.ndarray, weight: float, ctx: dict, alpha, light) -> None:
    """Splat ``parts`` as seen from pose ``T`` at time ``t``, with ``weight`` of the exposure."""
    from marvo.sim.lights import _attenuation, _beam

    K, width, height, depth, water = ctx["K"], ctx["width"], ctx["height"], ctx["depth"], ctx["water"]
    x_c = (snow.at(parts, t) - T[:3, 3]) @ T[:3, :3]  # world -> camera (R^T (X - c)), row-wise
    z = x_c[:, 2]
    uv = pinhole_px(x_c, K)
    u, v = uv[:, 0], uv[:, 1]
    keep = (z > NEAR_M) & (z < ctx["far"]) & (u > -MAX_STAMP_PX) & (u < width + MAX_STAMP_PX) & \
           (v > -MAX_STAMP_PX) & (v < height + MAX_STAMP_PX)
    ui, vi = np.clip(np.round(u).astype(int), 0, width - 1), np.clip(np.round(v).astype(int), 0, height - 1)
    ground = depth[vi, ui]
    keep &= (ground <= 0) | (z < ground)
    if not keep.any():
        return
    p, zk, uk, vk = x_c[keep], z[keep], u[keep], v[keep]
    f = ctx["f"]
    d = np.linalg.norm(p, axis=1)
    rho_px = f * parts["radius"][keep] / zk
    blur_px = APERTURE_M * f * np.abs(1.0 / zk - 1.0 / ctx["focus"])
    sigma = np.sqrt(rho_px**2 / 4 + blur_px**2 / 16 + 0.3**2)
    lamp_e = np.zeros((len(zk), 3))
    for lamp in ctx["lamps"]:
        vec = (p - np.asarray(lamp.position)).astype(np.float32)
        dl = np.maximum(np.linalg.norm(vec, axis=1), 1e-3)
        lamp_e += (lamp.power * _beam(lamp, vec, dl) / (dl * dl))[:, None] * _attenuation(water, dl)
    W = np.ones(3) if water is None else np.asarray(water.W, float)
    radiance = parts["albedo"][keep, None] * (ctx["gain"] * SPHERE_LIT_FROM_CAMERA * lamp_e + DAYLIGHT_SHARE * W)
    seen = radiance * _attenuation(water, d)
    if water is not None:
        seen += np.asarray(water.B_inf) * (1 - np.exp(-np.asarray(water.beta_B) * d[:, None]))
    _splat(alpha, light, uk, vk, sigma, weight * np.pi * rho_px**2, seen, width, height)


def _splat(alpha, light, u, v, sigma, area, seen, width, height) -> None:
    """Add flux-conserving Gaussian stamps of total coverage ``area`` (pixels^2) at ``(u, v)``."""
    radius = np.minimum(np.ceil(3 * sigma).astype(int), MAX_STAMP_PX)
    idx_all, w_all, row_all = [], [], []
    for r in np.unique(radius):
        sel = np.flatnonzero(radius == r)
        off = np.arange(-r, r + 1)
        ox, oy = np.meshgrid(off, off)
        px = np.round(u[sel]).astype(int)[:, None] + ox.ravel()[None]
        py = np.round(v[sel]).astype(int)[:, None] + oy.ravel()[None]
        g = np.exp(-((px - u[sel, None]) ** 2 + (py - v[sel, None]) ** 2) / (2 * sigma[sel, None] ** 2))
        w = g * (area[sel] / g.sum(1))[:, None]
        inside = (px >= 0) & (px < width) & (py >= 0) & (py < height)
        idx_all.append((py * width + px)[inside])
        w_all.append(w[inside])
        row_all.append(np.broadcast_to(sel[:, None], inside.shape)[inside])
    idx, w, rows = np.concatenate(idx_all), np.concatenate(w_all), np.concatenate(row_all)
    alpha += np.bincount(idx, weights=w, minlength=alpha.size)
    for c in range(3):
        light[:, c] += np.bincount(idx, weights=w * seen[rows, c], minlength=alpha.size)
