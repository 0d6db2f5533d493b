"""Ray casting of the seafloor heightfield: exact metric z-depth, range, shaded albedo, then water.

Approach (chosen for speed on two CPU cores, see docs/simulator.md): vectorised numpy ray marching
of the bilinear heightfield, coarse to fine.

1. A coarse pass casts one ray per 4x4 pixel block from the top of the height slab, with steps that
   can never cross the surface unseen (the vertical gap over the bound on the slope, at least one grid cell).
2. Every full-resolution ray starts a margin in front of the nearest coarse hit around it, so it needs
   only a few steps to bracket the surface.
3. Regula falsi (Illinois) on the bracket gives the intersection to sub-millimetre, so depth maps of
   two views agree where they see the same ground.

Camera convention: OpenCV, x right, y down, z forward; ``T_wc`` maps camera to world coordinates.
Rays are scaled so that their camera z component is 1: the ray parameter *is* the z-depth.
"""
from __future__ import annotations

import concurrent.futures
import functools
import os

import numpy as np

from marvo.errors import MarvoError
from marvo.sim.scene import SLOPE_BLOCK, GroundWindow, Seafloor
from marvo.sim.texture import detail_multiplier, remap_points

#: rays are cut at this range (metres); beyond it, water leaves only veiling light anyway
MAX_RANGE_M = 20.0
#: the water model sees this range where a ray hits nothing (open water: pure backscatter)
OPEN_WATER_RANGE_M = 1000.0
COARSE_BLOCK = 4
#: ray-casting threads (MARVO_SIM_THREADS overrides; the machine this was tuned on has 2 cores)
_THREADS = max(1, int(os.environ.get("MARVO_SIM_THREADS", min(2, os.cpu_count() or 1))))
_MAX_REFINE_ITERATIONS = 10
#: vertical distance from ray point to ground at which the intersection counts as found
_TOLERANCE_M = 2e-4
# light: a uniform sky dome plus a directional downwelling component, 25 degrees off vertical
_SUN = np.array([np.sin(np.radians(25.0)) * np.cos(0.6), np.sin(np.radians(25.0)) * np.sin(0.6), np.cos(np.radians(25.0))])
_SKY_SHARE = 0.55


def _check_inputs(T_wc: np.ndarray, K: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    T_wc = np.asarray(T_wc, dtype=np.float64)
    K = np.asarray(K, dtype=np.float64)
    if T_wc.shape != (4, 4) or not np.all(np.isfinite(T_wc)):
        raise MarvoError(f"render_view: T_wc must be a finite 4x4 pose, got shape {T_wc.shape}")
    if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise MarvoError("render_view: K must be a 3x3 pinhole matrix with positive fx, fy")
    if int(width) < 8 or int(height) < 8 or int(width) > 8192 or int(height) > 8192:
        raise MarvoError(f"render_view: resolution {width}x{height} is out of range; use 8..8192 pixels a side, e.g. 640x480")
    return T_wc, K


class _Ground:
    """Bilinear queries on one window, in window-relative coordinates (float32 keeps precision there)."""

    def __init__(self, window: GroundWindow):
        self.w = window
        self.flat = window.height.ravel()
        self.ny, self.nx = window.height.shape
        self.inv_res = np.float32(1.0 / window.resolution)
        self.x_max = np.float32(self.nx - 1.001)
        self.y_max = np.float32(self.ny - 1.001)
        self.slopes = window.slope_blocks
        self.slope_flat = self.slopes.ravel()
        self.inv_block = np.float32(1.0 / (SLOPE_BLOCK * window.resolution))
        self.block_m = np.float32(SLOPE_BLOCK * window.resolution)

    def local_slope(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Slope bound valid within one block of (x, y)."""
        bx = np.clip(x * self.inv_block, 0, self.slopes.shape[1] - 1).astype(np.int32)
        by = np.clip(y * self.inv_block, 0, self.slopes.shape[0] - 1).astype(np.int32)
        return self.slope_flat[by * np.int32(self.slopes.shape[1]) + bx]

    def corners(self, x: np.ndarray, y: np.ndarray):
        gx = np.clip(x * self.inv_res, 0.0, self.x_max)
        gy = np.clip(y * self.inv_res, 0.0, self.y_max)
        cx = gx.astype(np.int32)
        cy = gy.astype(np.int32)
        idx = cy * np.int32(self.nx) + cx
        gx -= cx
        gy -= cy
        return idx, gx, gy

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        idx, fx, fy = self.corners(x, y)
        f = self.flat
        a = f[idx]
        b = f[idx + 1]
        idx += np.int32(self.nx)
        c = f[idx]
        d = f[idx + 1]
        b -= a
        b *= fx
        a += b
        d -= c
        d *= fx
        c += d
        c -= a
        c *= fy
        a += c
        return a


class _Rays:
    """A bundle of rays from one origin, stored as contiguous float32 components."""

    def __init__(self, origin: np.ndarray, d: np.ndarray):
        self.o = [np.float32(v) for v in origin]
        self.dx, self.dy, self.dz = (np.ascontiguousarray(d[:, k], dtype=np.float32) for k in range(3))

    def take(self, ids: np.ndarray) -> "_Rays":
        out = _Rays.__new__(_Rays)
        out.o, out.dx, out.dy, out.dz = self.o, self.dx[ids], self.dy[ids], self.dz[ids]
        return out

    def gap(self, ground: _Ground, t: np.ndarray) -> np.ndarray:
        """Height of the ray point above the ground (negative below)."""
        h = ground.height(self.o[0] + t * self.dx, self.o[1] + t * self.dy)
        return (self.o[2] + t * self.dz) - h


def _march(ground: _Ground, rays: _Rays, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """First intersection parameter of each ray with the ground in [t0, t1]; NaN where none."""
    n = len(rays.dx)
    result = np.full(n, np.nan, dtype=np.float32)
    if n == 0:
        return result
    horizontal = np.hypot(rays.dx, rays.dy)
    # a step never crosses the surface unseen: the ray sinks by -d_z per unit t, the ground rises at most
    # slope * horizontal, with the slope bounded over the blocks around the ray point, so the step may
    # move at most one block sideways; the floor of one grid cell keeps grazing rays moving
    reach = (ground.block_m / np.maximum(horizontal, 1e-6)).astype(np.float32)
    floor_step = (ground.w.resolution / np.maximum(horizontal, 0.5 * np.abs(rays.dz))).astype(np.float32)
    lo = np.empty(n, np.float32); hi = np.empty(n, np.float32)
    flo = np.empty(n, np.float32); fhi = np.empty(n, np.float32)
    found = np.zeros(n, bool)
    t = t0.astype(np.float32)
    f = rays.gap(ground, t)
    inside = f <= 0  # the ray starts at or below the ground: the hit is its start
    result[inside] = t[inside]
    live = np.flatnonzero(~inside & (t < t1))
    r, t, f, t_end = rays.take(live), t[live], f[live], t1[live]
    horizontal, reach, floor_step = horizontal[live], reach[live], floor_step[live]
    while live.size:
        slope = ground.local_slope(r.o[0] + t * r.dx, r.o[1] + t * r.dy)
        tn = f / np.maximum(slope * horizontal - r.dz, 1e-6)
        np.minimum(tn, reach, out=tn)
        np.maximum(tn, floor_step, out=tn)
        tn += t
        np.minimum(tn, t_end, out=tn)
        fn = r.gap(ground, tn)
        crossed = fn <= 0
        if crossed.any():
            ids = live[crossed]
            lo[ids], hi[ids], flo[ids], fhi[ids] = t[crossed], tn[crossed], f[crossed], fn[crossed]
            found[ids] = True
        keep = ~crossed & (tn < t_end)
        if keep.all():
            t, f = tn, fn
            continue
        live = live[keep]
        r, t, f, t_end = r.take(keep), tn[keep], fn[keep], t_end[keep]
        horizontal, reach, floor_step = horizontal[keep], reach[keep], floor_step[keep]
    ids = np.flatnonzero(found)
    if ids.size:
        result[ids] = _refine(ground, rays.take(ids), lo[ids], hi[ids], flo[ids], fhi[ids])
    return result


def _march_parallel(ground: _Ground, rays: _Rays, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """``_march`` on interleaved halves of the rays in two threads (numpy releases the GIL in its
    kernels, so both cores work); small bundles run inline."""
    n = len(rays.dx)
    if n < 20000 or _THREADS < 2:
        return _march(ground, rays, t0, t1)
    parts = [np.arange(k, n, _THREADS) for k in range(_THREADS)]
    out = np.empty(n, np.float32)
    results = _pool(os.getpid()).map(lambda ids: _march(ground, rays.take(ids), t0[ids], t1[ids]), parts)
    for ids, r in zip(parts, results):
        out[ids] = r
    return out


@functools.lru_cache(maxsize=1)
def _pool(pid: int) -> concurrent.futures.ThreadPoolExecutor:
    """The ray-casting threads of process ``pid``: a forked child (a DataLoader worker) inherits the
    parent's pool object but not its threads, so it must make its own or its work would never run."""
    return concurrent.futures.ThreadPoolExecutor(max_workers=_THREADS, thread_name_prefix="marvo-raycast")


def _refine(ground: _Ground, rays: _Rays, lo, hi, flo, fhi) -> np.ndarray:
    """Illinois regula falsi on brackets with flo > 0 >= fhi, until the ray point is within
    _TOLERANCE_M of the ground (converged rays drop out, so late iterations are cheap)."""
    result = hi.copy()
    live = np.arange(len(lo))
    kept_lo = np.zeros(len(lo), bool)
    kept_hi = np.zeros(len(lo), bool)
    for _ in range(_MAX_REFINE_ITERATIONS):
        denom = np.maximum(flo - fhi, 1e-12)
        tm = hi + fhi * (hi - lo) / denom
        fm = rays.gap(ground, tm)
        result[live] = tm
        below = fm <= 0
        # Illinois: when the same end is kept twice, halve its function value so the bracket shrinks
        flo[below & kept_lo] *= 0.5
        fhi[~below & kept_hi] *= 0.5
        hi[below] = tm[below]; fhi[below] = fm[below]
        above = ~below
        lo[above] = tm[above]; flo[above] = fm[above]
        kept_lo, kept_hi = below, above
        open_ = np.abs(fm) > _TOLERANCE_M
        if not open_.any():
            break
        if not open_.all():
            live, rays = live[open_], rays.take(open_)
            lo, hi, flo, fhi = lo[open_], hi[open_], flo[open_], fhi[open_]
            kept_lo, kept_hi = kept_lo[open_], kept_hi[open_]
    return result


def _slab(oz: float, dz: np.ndarray, norm: np.ndarray, hmin: float, hmax: float, max_range: float):
    """Ray parameters where each ray enters and leaves the slab hmin <= z <= hmax (capped at max range)."""
    down = dz < -1e-9
    sink = np.where(down, -dz, 1.0)
    t_enter = np.where(down, np.maximum((oz - hmax) / sink, 1e-3), 1e-3)
    t_cap = max_range / norm
    t_leave = np.where(down, np.minimum((oz - hmin) / sink, t_cap), t_cap if oz <= hmax else 0.0)
    t_enter = np.minimum(t_enter, t_leave)  # a ray reaching the slab only beyond max range never enters
    return t_enter.astype(np.float32), t_leave.astype(np.float32)


def pixel_rays(K: np.ndarray, us: np.ndarray, vs: np.ndarray) -> np.ndarray:
    """Camera-frame rays with z = 1 through pixel coordinates (``(N,) each``, OpenCV pixel centres)."""
    return np.stack([(us - K[0, 2]) / K[0, 0], (vs - K[1, 2]) / K[1, 1], np.ones_like(us)], axis=1)


@functools.lru_cache(maxsize=8)
def _camera_grid(fx: float, fy: float, cx: float, cy: float, width: int, height: int, step: int):
    """Normalised coordinates (x/z, y/z) and ray lengths of pixel (block) centres, float32, flattened."""
    us = step * np.arange(-(-width // step)) + 0.5 * (step - 1)
    vs = step * np.arange(-(-height // step)) + 0.5 * (step - 1)
    xn = ((us - cx) / fx).astype(np.float32)
    yn = ((vs - cy) / fy).astype(np.float32)
    X, Y = np.meshgrid(xn, yn)
    return X.ravel(), Y.ravel(), np.sqrt(X * X + Y * Y + 1.0).ravel()


def _world_rays(R: np.ndarray, xn: np.ndarray, yn: np.ndarray) -> np.ndarray:
    """World directions R @ (xn, yn, 1) as an (N, 3) float32 array (no BLAS: it stalls on a shared CPU)."""
    R = R.astype(np.float32)
    return np.stack([R[k, 0] * xn + R[k, 1] * yn + R[k, 2] for k in range(3)], axis=1)


def _footprint(scene: Seafloor, T_wc: np.ndarray, K: np.ndarray, width: int, height: int, max_range: float):
    """World rectangle holding everything the view can see."""
    us, vs = np.meshgrid(np.linspace(0, width - 1, 9), np.linspace(0, height - 1, 9))
    d = pixel_rays(K, us.ravel(), vs.ravel())
    d = np.stack([d @ T_wc[k, :3] for k in range(3)], axis=1)
    o = T_wc[:3, 3]
    hmin, hmax = scene.height_bounds
    t_enter, t_leave = _slab(o[2], d[:, 2], np.linalg.norm(d, axis=1), hmin, hmax, max_range)
    ends = np.concatenate([o[None, :2], o[:2] + t_enter[:, None] * d[:, :2], o[:2] + t_leave[:, None] * d[:, :2]])
    margin = 4.0 * scene.resolution_m
    return ends[:, 0].min() - margin, ends[:, 0].max() + margin, ends[:, 1].min() - margin, ends[:, 1].max() + margin


def cast_view(scene: Seafloor, T_wc: np.ndarray, K: np.ndarray, width: int, height: int,
              max_range: float = MAX_RANGE_M) -> dict:
    """Geometry of one view without water.

    Returns dict with ``depth (H, W)`` float32 z-depth (NaN = no hit), ``range (H, W)`` float32 (NaN = no
    hit), ``hit (M,)`` flat indices of pixels that hit ground, ``hit_x, hit_y (M,)`` their ground points
    in window coordinates, and ``window`` the ground window they index.
    """
    T_wc, K = _check_inputs(T_wc, K, width, height)
    width, height = int(width), int(height)
    window = scene.window(*_footprint(scene, T_wc, K, width, height, max_range))
    ground = _Ground(window)
    origin = T_wc[:3, 3] - np.array([window.x0, window.y0, 0.0])
    R = T_wc[:3, :3]
    intr = (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), width, height)
    b = COARSE_BLOCK
    ch, cw = -(-height // b), -(-width // b)
    cx, cy, cn = _camera_grid(*intr, b)
    cd = _world_rays(R, cx, cy)
    c0, c1 = _slab(origin[2], cd[:, 2], cn, window.hmin, window.hmax, max_range)
    coarse = _march(ground, _Rays(origin, cd), c0, c1).reshape(ch, cw)
    # nearest coarse hit in each 3x3 block neighbourhood; rays with no coarse hit near them see open water
    near = np.where(np.isnan(coarse), np.inf, coarse)
    padded = np.pad(near, 1, constant_values=np.inf)
    nearest = np.min([padded[r:r + ch, c:c + cw] for r in range(3) for c in range(3)], axis=0)
    start = np.repeat(np.repeat(nearest, b, axis=0), b, axis=1)[:height, :width].ravel()
    seen = np.flatnonzero(np.isfinite(start))
    xn, yn, norm = _camera_grid(*intr, 1)
    d = _world_rays(R, xn[seen], yn[seen])
    t0, t1 = _slab(origin[2], d[:, 2], norm[seen], window.hmin, window.hmax, max_range)
    # start in front of the nearest coarse hit by what ground at 45 degrees could rise over the spacing
    # of coarse rays (b pixels), plus 2 cm: features that steep and narrower than b pixels are the only
    # ones this can miss (objects here are wider: beams >= 10 cm, links >= 14 cm)
    lateral = 2.0 * b * start[seen] / min(K[0, 0], K[1, 1])
    t_begin = np.maximum(t0, start[seen] - 0.02 - lateral / np.maximum(-d[:, 2], 0.2))
    todo = t_begin < t1
    seen, d, t_begin, t1 = seen[todo], d[todo], t_begin[todo], t1[todo]
    t_hit = _march_parallel(ground, _Rays(origin, d), t_begin, t1)
    ok = np.isfinite(t_hit)
    hit, t_hit, d = seen[ok], t_hit[ok], d[ok]
    depth = np.full(width * height, np.nan, np.float32)
    depth[hit] = t_hit
    rng_m = np.full(width * height, np.nan, np.float32)
    rng_m[hit] = t_hit * norm[hit]
    return {"depth": depth.reshape(height, width), "range": rng_m.reshape(height, width), "hit": hit,
            "hit_x": (origin[0] + t_hit * d[:, 0]).astype(np.float32),
            "hit_y": (origin[1] + t_hit * d[:, 1]).astype(np.float32), "window": window}


def shade(window: GroundWindow, x: np.ndarray, y: np.ndarray, footprint_m: float) -> np.ndarray:
    """Linear in-air radiance ``(N, 3)`` of ground points (window coordinates): albedo x detail x light."""
    ground = _Ground(window)
    idx, fx, fy = ground.corners(x, y)
    nx = ground.nx
    f = ground.flat
    a, b, c, d = f[idx], f[idx + 1], f[idx + nx], f[idx + nx + 1]
    hx = ((b - a) * (1 - fy) + (d - c) * fy) * ground.inv_res
    hy = ((c - a) * (1 - fx) + (d - b) * fx) * ground.inv_res
    inv = 1.0 / np.sqrt(hx * hx + hy * hy + 1.0)
    nz = inv
    lambert = np.maximum((-hx * _SUN[0] - hy * _SUN[1] + _SUN[2]) * inv, 0.0) / _SUN[2]
    light = _SKY_SHARE * 0.5 * (1.0 + nz) + (1.0 - _SKY_SHARE) * lambert

    gx, gy = x * ground.inv_res, y * ground.inv_res
    albedo = remap_points(window.albedo, gx, gy).astype(np.float32) * np.float32(1.0 / 255.0)
    # layer weights vary over metres: the nearest grid sample is enough
    weights = remap_points(window.weights, gx, gy, nearest=True).astype(np.float32) * np.float32(1.0 / 255.0)
    world_x = x + np.float32(window.x0)
    world_y = y + np.float32(window.y0)
    detail = detail_multiplier(weights, world_x, world_y, footprint_m)
    return np.clip(albedo * (detail * light)[:, None], 0.0, 1.0)


def render_view(scene: Seafloor, T_wc: np.ndarray, K: np.ndarray, width: int, height: int, water=None,
                rng: np.random.Generator | None = None, max_range: float = MAX_RANGE_M) -> dict[str, np.ndarray]:
    """Render one view of the seafloor through water.

    Args:
        scene: a ``Seafloor``.
        T_wc: ``(4, 4)`` camera-to-world pose, camera frame x right, y down, z forward (OpenCV).
        K: ``(3, 3)`` pinhole intrinsics.
        width, height: image size in pixels.
        water: a ``marvo.physics.water.WaterParams`` draw, or None for in-air rendering (no water fields).
        rng: draws the sensor noise; None renders noise-free.

    Returns:
        dict with ``rgb (H, W, 3) uint8`` sRGB-encoded, ``depth (H, W) float32`` metric z-depth (0 = no hit),
        ``range (H, W) float32`` metres along the ray (0 = no hit), ``beta (H, W, 3) float32`` the
        simplified-model attenuation at that range, ``B_inf (3,) float32``, ``linear (H, W, 3) float32``
        the in-air linear radiance before water.
    """
    geo = cast_view(scene, T_wc, K, width, height, max_range)
    return through_water(geo, shade_view(geo, K), water, rng)


def shade_view(geo: dict, K: np.ndarray) -> np.ndarray:
    """In-air linear radiance ``(H, W, 3)`` of a ``cast_view`` result (0 where no ground is hit)."""
    height, width = geo["depth"].shape
    hit = geo["hit"]
    radiance = np.zeros((width * height, 3), np.float32)
    if hit.size:
        footprint = float(np.median(geo["range"].ravel()[hit])) / float(np.asarray(K)[0, 0])
        radiance[hit] = shade(geo["window"], geo["hit_x"], geo["hit_y"], footprint)
    return radiance.reshape(height, width, 3)


def through_water(geo: dict, radiance: np.ndarray, water=None, rng: np.random.Generator | None = None) -> dict:
    """The ``render_view`` outputs from geometry and in-air radiance: water model, noise, sRGB, fields."""
    from marvo.physics.sensor import add_sensor_noise, linear_to_srgb

    height, width = geo["depth"].shape
    rng_m = np.nan_to_num(geo["range"], nan=0.0)
    if water is None:
        linear = add_sensor_noise(radiance, rng) if rng is not None else radiance
        beta = np.zeros((height, width, 3), np.float32)
        b_inf = np.zeros(3, np.float32)
    else:
        from marvo.physics.water import render_underwater

        seen = render_underwater(radiance, np.where(rng_m > 0, rng_m, OPEN_WATER_RANGE_M), water, noise_rng=rng)
        linear, beta, b_inf = seen["rgb"], seen["beta"], seen["B_inf"]
    rgb = np.clip(linear_to_srgb(linear) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    depth_out = np.nan_to_num(geo["depth"], nan=0.0).astype(np.float32)
    return {"rgb": rgb, "depth": depth_out, "range": rng_m, "beta": np.asarray(beta, np.float32),
            "B_inf": np.asarray(b_inf, np.float32), "linear": radiance}
