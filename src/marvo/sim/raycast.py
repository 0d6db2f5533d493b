"""Ray marching against a bilinear heightfield: safe stepping, bracketing, regula-falsi refinement.

The primitives ``render.cast_view`` builds views from. Rays come in bundles from one origin, in the
coordinates of one ``GroundWindow`` (window-relative, so float32 keeps sub-millimetre precision).
A ray's parameter t is whatever its direction's scale makes it (``cast_view`` uses camera z-depth).
"""
from __future__ import annotations

import concurrent.futures
import functools
import os

import numpy as np

from marvo.sim.scene import SLOPE_BLOCK, GroundWindow

#: ray-casting threads (MARVO_SIM_THREADS overrides; the machine this was tuned on has 2 cores)
THREADS = max(1, int(os.environ.get("MARVO_SIM_THREADS", min(2, os.cpu_count() or 1))))
_MAX_REFINE_ITERATIONS = 10
#: vertical distance from ray point to ground at which the intersection counts as found
_TOLERANCE_M = 2e-4


class HeightGround:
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


class RayBundle:
    """A bundle of rays from one origin, stored as contiguous float32 components."""

    def __init__(self, origin: np.ndarray, d: np.ndarray):
        self.o = [np.float32(v) for v in origin]
        self.dx, self.dy, self.dz = (np.ascontiguousarray(d[:, k], dtype=np.float32) for k in range(3))

    def take(self, ids: np.ndarray) -> "RayBundle":
        out = RayBundle.__new__(RayBundle)
        out.o, out.dx, out.dy, out.dz = self.o, self.dx[ids], self.dy[ids], self.dz[ids]
        return out

    def gap(self, ground: HeightGround, t: np.ndarray) -> np.ndarray:
        """Height of the ray point above the ground (negative below)."""
        h = ground.height(self.o[0] + t * self.dx, self.o[1] + t * self.dy)
        return (self.o[2] + t * self.dz) - h


def march(ground: HeightGround, rays: RayBundle, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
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
    r, t_end = rays, t1
    if live.size < n:
        r, t, f, t_end = rays.take(live), t[live], f[live], t1[live]
        horizontal, reach, floor_step = horizontal[live], reach[live], floor_step[live]
    # the rays of `live` still marching; while most are, the stopped ones are masked, not copied out
    # (a step costs less than compacting nine arrays), and their steps are ignored
    active = None
    while live.size:
        slope = ground.local_slope(r.o[0] + t * r.dx, r.o[1] + t * r.dy)
        tn = f / np.maximum(slope * horizontal - r.dz, 1e-6)
        np.minimum(tn, reach, out=tn)
        np.maximum(tn, floor_step, out=tn)
        tn += t
        np.minimum(tn, t_end, out=tn)
        fn = r.gap(ground, tn)
        crossed = fn <= 0
        keep = tn < t_end
        if active is not None:
            crossed &= active
            keep &= active
        if crossed.any():
            ids = live[crossed]
            lo[ids], hi[ids], flo[ids], fhi[ids] = t[crossed], tn[crossed], f[crossed], fn[crossed]
            found[ids] = True
        keep &= ~crossed
        going = int(np.count_nonzero(keep))
        if going > keep.size // 2:
            t, f, active = tn, fn, (None if going == keep.size else keep)
            continue
        live = live[keep]
        r, t, f, t_end = r.take(keep), tn[keep], fn[keep], t_end[keep]
        horizontal, reach, floor_step = horizontal[keep], reach[keep], floor_step[keep]
        active = None
    ids = np.flatnonzero(found)
    if ids.size == n:  # every ray found the ground: refine the brackets as they are (refine may change them)
        return refine(ground, rays, lo, hi, flo, fhi)
    if ids.size:
        result[ids] = refine(ground, rays.take(ids), lo[ids], hi[ids], flo[ids], fhi[ids])
    return result


def march_parallel(ground: HeightGround, rays: RayBundle, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """``_march`` on interleaved halves of the rays in two threads (numpy releases the GIL in its
    kernels, so both cores work); small bundles run inline."""
    n = len(rays.dx)
    if n < 20000 or THREADS < 2:
        return march(ground, rays, t0, t1)
    parts = [np.arange(k, n, THREADS) for k in range(THREADS)]
    out = np.empty(n, np.float32)
    results = _pool(os.getpid()).map(lambda ids: march(ground, rays.take(ids), t0[ids], t1[ids]), parts)
    for ids, r in zip(parts, results):
        out[ids] = r
    return out


@functools.lru_cache(maxsize=1)
def _pool(pid: int) -> concurrent.futures.ThreadPoolExecutor:
    """The renderer's threads in process ``pid``: a forked child (a DataLoader worker) inherits the
    parent's pool object but not its threads, so it must make its own or its work would never run."""
    return concurrent.futures.ThreadPoolExecutor(max_workers=THREADS, thread_name_prefix="marvo-raycast")


def submit(fn, *args) -> concurrent.futures.Future:
    """Run ``fn(*args)`` in one of the renderer's threads (inline when there is one thread)."""
    if THREADS < 2:
        done: concurrent.futures.Future = concurrent.futures.Future()
        done.set_result(fn(*args))
        return done
    return _pool(os.getpid()).submit(fn, *args)


def refine(ground: HeightGround, rays: RayBundle, lo, hi, flo, fhi) -> np.ndarray:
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


def slab_interval(oz: float, dz: np.ndarray, norm: np.ndarray, hmin: float, hmax: float, max_range: float):
    """Ray parameters where each ray enters and leaves the slab hmin <= z <= hmax (capped at max range)."""
    down = dz < -1e-9
    sink = np.where(down, -dz, 1.0)
    t_enter = np.where(down, np.maximum((oz - hmax) / sink, 1e-3), 1e-3)
    t_cap = max_range / norm
    t_leave = np.where(down, np.minimum((oz - hmin) / sink, t_cap), t_cap if oz <= hmax else 0.0)
    t_enter = np.minimum(t_enter, t_leave)  # a ray reaching the slab only beyond max range never enters
    return t_enter.astype(np.float32), t_leave.astype(np.float32)
