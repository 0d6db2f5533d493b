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

import functools
import threading

import numpy as np

from marvo.errors import MarvoError
from marvo.sim.raycast import HeightGround, RayBundle, march, march_parallel, slab_interval, submit
from marvo.sim.scene import GroundWindow, Seafloor
from marvo.sim.texture import detail_multiplier, remap_points

#: rays are cut at this range (metres); beyond it, water leaves only veiling light anyway
MAX_RANGE_M = 20.0
#: the water model sees this range where a ray hits nothing (open water: pure backscatter)
OPEN_WATER_RANGE_M = 1000.0
COARSE_BLOCK = 4
# light: a uniform sky dome plus a directional downwelling component, 25 degrees off vertical
_SUN = np.array([np.sin(np.radians(25.0)) * np.cos(0.6), np.sin(np.radians(25.0)) * np.sin(0.6), np.cos(np.radians(25.0))])
_SKY_SHARE = 0.55
#: unit direction toward the sun's directional light (world, z up)
SUN_DIRECTION = _SUN
#: camera poses over the exposure the snow's streaks are drawn between (each particle samples them by its streak)
SNOW_SUBFRAMES = 9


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
    t_enter, t_leave = slab_interval(o[2], d[:, 2], np.linalg.norm(d, axis=1), hmin, hmax, max_range)
    ends = np.concatenate([o[None, :2], o[:2] + t_enter[:, None] * d[:, :2], o[:2] + t_leave[:, None] * d[:, :2]])
    margin = 4.0 * scene.resolution_m
    return ends[:, 0].min() - margin, ends[:, 0].max() + margin, ends[:, 1].min() - margin, ends[:, 1].max() + margin


def cast_view(scene: Seafloor, T_wc: np.ndarray, K: np.ndarray, width: int, height: int,
              max_range: float = MAX_RANGE_M) -> dict:
    """Geometry of one view without water.

    Returns dict with ``depth (H, W)`` float32 z-depth (NaN = no hit), ``range (H, W)`` float32 (NaN = no
    hit), ``water_range (H, W)`` float32 the path the water terms see (``background_ranges``),
    ``hit (M,)`` flat indices of pixels that hit ground, ``hit_x, hit_y (M,)`` their ground points
    in window coordinates, and ``window`` the ground window they index.
    """
    T_wc, K = _check_inputs(T_wc, K, width, height)
    width, height = int(width), int(height)
    window = scene.window(*_footprint(scene, T_wc, K, width, height, max_range))
    ground = HeightGround(window)
    origin = T_wc[:3, 3] - np.array([window.x0, window.y0, 0.0])
    R = T_wc[:3, :3]
    intr = (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), width, height)
    b = COARSE_BLOCK
    ch, cw = -(-height // b), -(-width // b)
    cx, cy, cn = _camera_grid(*intr, b)
    cd = _world_rays(R, cx, cy)
    c0, c1 = slab_interval(origin[2], cd[:, 2], cn, window.hmin, window.hmax, max_range)
    coarse = march(ground, RayBundle(origin, cd), c0, c1).reshape(ch, cw)
    # nearest coarse hit in each 3x3 block neighbourhood; rays with no coarse hit near them see open water
    near = np.where(np.isnan(coarse), np.inf, coarse)
    padded = np.pad(near, 1, constant_values=np.inf)
    nearest = np.min([padded[r:r + ch, c:c + cw] for r in range(3) for c in range(3)], axis=0)
    start = np.repeat(np.repeat(nearest, b, axis=0), b, axis=1)[:height, :width].ravel()
    seen = np.flatnonzero(np.isfinite(start))
    xn, yn, norm = _camera_grid(*intr, 1)
    n = width * height

    def some(a: np.ndarray, ids: np.ndarray) -> np.ndarray:  # a[ids], without the copy when ids is everything
        return a if ids.size == a.shape[0] else a[ids]

    d = _world_rays(R, some(xn, seen), some(yn, seen))
    t0, t1 = slab_interval(origin[2], d[:, 2], some(norm, seen), window.hmin, window.hmax, max_range)
    # start in front of the nearest coarse hit by what ground at 45 degrees could rise over the spacing
    # of coarse rays (b pixels), plus 2 cm: features that steep and narrower than b pixels are the only
    # ones this can miss (objects here are wider: beams >= 10 cm, links >= 14 cm)
    start_seen = some(start, seen)
    lateral = 2.0 * b * start_seen / min(K[0, 0], K[1, 1])
    t_begin = np.maximum(t0, start_seen - 0.02 - lateral / np.maximum(-d[:, 2], 0.2))
    todo = np.flatnonzero(t_begin < t1)
    seen, d, t_begin, t1 = some(seen, todo), some(d, todo), some(t_begin, todo), some(t1, todo)
    t_hit = march_parallel(ground, RayBundle(origin, d), t_begin, t1)
    ok = np.flatnonzero(np.isfinite(t_hit))
    hit, t_hit, d = some(seen, ok), some(t_hit, ok), some(d, ok)
    if hit.size == n:  # every pixel sees ground (a down view)
        depth = t_hit.astype(np.float32)
        rng_m = depth * norm
        water_range = rng_m.copy()
    else:
        depth = np.full(n, np.nan, np.float32)
        depth[hit] = t_hit
        rng_m = np.full(n, np.nan, np.float32)
        rng_m[hit] = t_hit * norm[hit]
        miss = np.ones(n, bool)
        miss[hit] = False
        water_range = rng_m.copy()
        R32 = R.astype(np.float32)
        ray_dz = R32[2, 0] * xn[miss] + R32[2, 1] * yn[miss] + R32[2, 2]  # as _world_rays
        water_range[miss] = background_ranges(origin[2], ray_dz, norm[miss],
                                              float(np.median(window.height)), max_range)
    return {"depth": depth.reshape(height, width), "range": rng_m.reshape(height, width),
            "water_range": water_range.reshape(height, width), "hit": hit,
            "hit_x": (origin[0] + t_hit * d[:, 0]).astype(np.float32),
            "hit_y": (origin[1] + t_hit * d[:, 1]).astype(np.float32),
            "hit_z": (origin[2] + t_hit * d[:, 2]).astype(np.float32), "window": window}


def background_ranges(z0: float, ray_dz: np.ndarray, ray_norm: np.ndarray, seabed_z: float,
                      max_range: float) -> np.ndarray:
    """(N,) float32: the path through water of rays that hit nothing within ``max_range``: a ray that points
    down to the seabed's level ``seabed_z`` (world z, from a camera at ``z0``; ``ray_dz`` the world z of the ray
    per unit z-depth, ``ray_norm`` its length) still crosses the water to the seabed beyond the cut, at least
    ``max_range``; others see open water (``OPEN_WATER_RANGE_M``). With open water everywhere past the cut a
    forward view showed a false horizon there: the seabed's direct signal stopped and its backscatter jumped
    (3C green: 1 - exp(-0.05 x 20) = 63 % of B_inf, then all of it). Those rays see the far seabed's mean
    radiance (``far_seabed``) through the water to it."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (seabed_z - z0) / ray_dz
    down = (ray_dz < 0) & (t > 0)
    out = np.full(ray_dz.shape, OPEN_WATER_RANGE_M, np.float32)
    out[down] = np.clip(t[down] * ray_norm[down], max_range, OPEN_WATER_RANGE_M)
    return out


def shade(window: GroundWindow, x: np.ndarray, y: np.ndarray, footprint_m: float) -> np.ndarray:
    """Linear in-air radiance ``(N, 3)`` of ground points (window coordinates): albedo x detail x light."""
    albedo, light = shade_parts(window, x, y, footprint_m)
    return np.clip(albedo * light[:, None], 0.0, 1.0)


def height_gradient(window: GroundWindow, x: np.ndarray, y: np.ndarray):
    """The bilinear heightfield's gradient ``hx, hy (N,)`` at ground points (window coordinates) and
    ``inv = 1 / |(-hx, -hy, 1)|``: the unit surface normal (world, z up) is ``(-hx, -hy, 1) * inv``."""
    ground = HeightGround(window)
    idx, fx, fy = ground.corners(x, y)
    nx = ground.nx
    f = ground.flat
    a, b, c, d = f[idx], f[idx + 1], f[idx + nx], f[idx + nx + 1]
    hx = ((b - a) * (1 - fy) + (d - c) * fy) * ground.inv_res
    hy = ((c - a) * (1 - fx) + (d - b) * fx) * ground.inv_res
    return hx, hy, 1.0 / np.sqrt(hx * hx + hy * hy + 1.0)


def shade_parts(window: GroundWindow, x: np.ndarray, y: np.ndarray, footprint_m: float,
                sun_factor: np.ndarray | None = None, gradient: tuple | None = None):
    """The parts of ``shade``: albedo x detail ``(N, 3)`` and the daylight shading ``(N,)`` (the surface
    normals are ``height_gradient``'s). ``sun_factor (N,)`` multiplies the sun's directional share of the
    daylight (caustics, ``sim.caustics``); the sky's diffuse share carries none. ``gradient``:
    ``height_gradient`` at the points, when the caller has it."""
    hx, hy, inv = height_gradient(window, x, y) if gradient is None else gradient
    nz = inv
    lambert = np.maximum((-hx * _SUN[0] - hy * _SUN[1] + _SUN[2]) * inv, 0.0) / _SUN[2]
    if sun_factor is not None:
        lambert = lambert * sun_factor
    light = _SKY_SHARE * 0.5 * (1.0 + nz) + (1.0 - _SKY_SHARE) * lambert

    inv_res = np.float32(1.0 / window.resolution)
    gx, gy = x * inv_res, y * inv_res
    albedo = remap_points(window.albedo, gx, gy).astype(np.float32) * np.float32(1.0 / 255.0)
    # layer weights vary over metres: the nearest grid sample is enough
    weights = remap_points(window.weights, gx, gy, nearest=True).astype(np.float32) * np.float32(1.0 / 255.0)
    detail = detail_multiplier(weights, x, y, footprint_m, origin=(window.x0, window.y0))
    return albedo * detail[:, None], light.astype(np.float32)


def render_view(scene: Seafloor, T_wc: np.ndarray, K: np.ndarray, width: int, height: int, water=None,
                rng: np.random.Generator | None = None, max_range: float = MAX_RANGE_M,
                lamps: tuple = (), *, time_s: float = 0.0, caustics=None, snow=None, exposure_s: float = 0.0,
                pose_at=None, forward_scatter: float = 0.0, sensor_gain: float = 1.0) -> dict[str, np.ndarray]:
    """Render one view of the seafloor through water.

    Args:
        scene: a ``Seafloor``.
        T_wc: ``(4, 4)`` camera-to-world pose, camera frame x right, y down, z forward (OpenCV).
        K: ``(3, 3)`` pinhole intrinsics.
        width, height: image size in pixels.
        water: a ``marvo.physics.water.WaterParams`` draw, or None for in-air rendering (no water fields).
        rng: draws the sensor noise; None renders noise-free.
        lamps: ``marvo.sim.lights.Lamp`` s fixed to the camera; their light takes ``water.exposure`` as its
            gain, like the ambient terms (the camera meters the lit scene: ``marvo.sim.dive``).
        time_s: the frame's time (s), for the caustics and the snow's drift.
        caustics: a ``sim.caustics.Caustics`` sea state modulating the sun's light on the seabed, or None.
        snow: a ``sim.snow.MarineSnow``, drawn over the seabed, or None.
        exposure_s: the shutter time; above 0 the frame is blurred over ``pose_at(time_s -+ exposure_s / 2)``
            (``sim.motion_blur``); ``T_wc`` is the pose at ``time_s``, the middle of the exposure.
        pose_at: camera-to-world pose ``(4, 4)`` at a time (s), needed with ``exposure_s`` > 0.
        forward_scatter: the strength of the small-angle scattering blur of the direct signal
            (``sim.forward_scatter``: scattering coefficient over the least attenuated channel's ``beta_D``); 0 none.
        sensor_gain: the sensor's analog gain over its base gain (auto-exposure, ``sim.exposure``): shot noise's
            variance and read noise's std scale with it (``physics.sensor.noise_at_gain``).

    Returns:
        dict with ``rgb (H, W, 3) uint8`` sRGB-encoded, ``depth (H, W) float32`` metric z-depth (0 = no hit),
        ``range (H, W) float32`` metres along the ray (0 = no hit), ``beta (H, W, 3) float32`` the
        simplified-model attenuation at that range, ``B_inf (3,) float32``, ``linear (H, W, 3) float32``
        the in-air linear radiance before water, ``clean (H, W, 3) float32`` the recorded linear frame before
        sensor noise. With ``lamps``, ``caustics`` or ``snow`` also ``albedo (H, W, 3)`` (albedo x detail),
        ``illumination (H, W, 3)`` the light on the surface as recorded (``W`` x daylight shading + gain x
        lamp irradiance, times ``1 - snow cover``) and ``backscatter (H, W, 3)`` (daylight's and the lit
        water's, as recorded, plus the snow in front), so that ``(I - backscatter) exp(beta range) /
        illumination`` inverts a linear frame to the albedo (blurred along the path, with ``exposure_s``; with
        ``forward_scatter`` the albedo seen through the small-angle blur, docs/simulator.md).
    """
    if exposure_s < 0 or (exposure_s > 0 and pose_at is None):
        raise MarvoError(f"render_view: exposure {exposure_s} s needs to be >= 0, and > 0 only with pose_at")
    if not (np.isfinite(forward_scatter) and forward_scatter >= 0 and np.isfinite(sensor_gain) and sensor_gain > 0):
        raise MarvoError(f"render_view: forward_scatter {forward_scatter} must be >= 0 and sensor_gain {sensor_gain} > 0")
    geo = cast_view(scene, T_wc, K, width, height, max_range)
    post = _frame_effects(geo, np.asarray(T_wc, float), K, water, tuple(lamps), time_s, snow, exposure_s, pose_at)
    scatter = None if forward_scatter == 0 or water is None else (float(forward_scatter), float(K[0, 0]), float(K[1, 1]))
    if not lamps and caustics is None and snow is None:
        return through_water(geo, shade_view(geo, K), water, rng, post=None if post is None else (lambda c: post(c, {})),
                             scatter=scatter, sensor_gain=sensor_gain)
    return _lit_view(geo, T_wc, K, water, rng, tuple(lamps), time_s, caustics, post, scatter, sensor_gain)


def _frame_effects(geo, T_wc, K, water, lamps, time_s, snow, exposure_s, pose_at):
    """What happens to the recorded linear frame before sensor noise: motion blur, then the snow over it.
    Returns None (nothing) or a function of the frame that records the snow's cover in ``effects``."""
    if exposure_s == 0 and snow is None:
        return None
    from marvo.sim.motion_blur import reprojection_blur

    height, width = geo["depth"].shape
    depth = np.nan_to_num(geo["depth"], nan=0.0)
    gain = 1.0 if water is None else float(water.exposure)

    def apply(clean: np.ndarray, effects: dict) -> np.ndarray:
        if exposure_s > 0:
            ends = pose_at(time_s - 0.5 * exposure_s), pose_at(time_s + 0.5 * exposure_s)
            clean = reprojection_blur(clean, depth, K, T_wc, *ends)
        if snow is not None:
            from marvo.sim.snow import snow_layer

            # the snow's own sub-frames: particles near the lens streak far more than the seabed
            times = time_s + (np.linspace(-0.5, 0.5, SNOW_SUBFRAMES) * exposure_s if exposure_s > 0 else np.zeros(1))
            poses = [T_wc] if exposure_s == 0 else [np.asarray(pose_at(float(t)), float) for t in times]
            alpha, shown = snow_layer(snow, times, poses, K, width, height, depth, water, lamps, gain)
            effects["snow_alpha"], effects["snow_radiance"] = alpha, shown
            a = alpha[..., None].astype(np.float32)
            clean = (1 - a) * clean + a * shown.astype(np.float32)
        return clean

    return apply


#: ``sim.lights.HazeTable`` s of the lit haze's coarse ray grid, by camera, rig and water (see ``_haze_table``),
#: and the lock that lets renders in several threads share them
_HAZE_TABLES: dict = {}
_HAZE_LOCK = threading.Lock()


def _haze_table(K: np.ndarray, width: int, height: int, lamps: tuple, water):
    """The lit haze's ``HazeTable`` on the rays of the ``BACKSCATTER_STEP`` grid, kept between frames: the rays
    and the lamps are fixed to the camera, and a dive keeps its water (auto-exposure changes only the gain,
    applied after). The last few tables are kept."""
    from marvo.sim.lights import BACKSCATTER_STEP, HazeTable

    intr = (float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(width), int(height))
    key = (intr, lamps, np.asarray(water.beta_D_coeffs, np.float64).tobytes(),
           np.asarray(water.beta_B, np.float64).tobytes())
    with _HAZE_LOCK:
        table = _HAZE_TABLES.get(key)
        if table is None:
            cx, cy, cnorm = _camera_grid(*intr, BACKSCATTER_STEP)
            rays = np.stack([cx, cy, np.ones_like(cx)], axis=1) / cnorm[:, None]
            while len(_HAZE_TABLES) >= 4:
                _HAZE_TABLES.pop(next(iter(_HAZE_TABLES)))
            table = _HAZE_TABLES[key] = HazeTable(lamps, rays, water)
        return table


def _lit_view(geo: dict, T_wc: np.ndarray, K: np.ndarray, water, rng, lamps: tuple, time_s: float = 0.0,
              caustics=None, post=None, scatter=None, sensor_gain: float = 1.0) -> dict:
    """``render_view`` with vehicle lights (``marvo.sim.lights``), caustics or snow: the fields that invert."""
    from marvo.sim.lights import BACKSCATTER_STEP, irradiance

    height, width = geo["depth"].shape
    hit = geo["hit"]
    n = width * height
    xn, yn, _ = _camera_grid(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), width, height, 1)
    gain = np.float32(1.0 if water is None else water.exposure)

    def image(at_hits: np.ndarray | None, channels: tuple = (3,)) -> np.ndarray:  # per-hit values -> every pixel
        if at_hits is not None and hit.size == n:
            return at_hits
        out = np.zeros((n,) + channels, np.float32)
        if at_hits is not None:
            out[hit] = at_hits
        return out

    a = light = e = None
    if hit.size:
        footprint = float(np.median(geo["range"].ravel()[hit])) / float(np.asarray(K)[0, 0])
        window = geo["window"]
        sun = None if caustics is None else caustics.factor(geo["hit_x"] + window.x0, geo["hit_y"] + window.y0,
                                                            geo["hit_z"], time_s)
        gradient = height_gradient(window, geo["hit_x"], geo["hit_y"])
        lit = None
        if lamps:
            def lamp_light():
                hx, hy, inv = gradient
                depth = geo["depth"].ravel()[hit]
                xh, yh = (xn, yn) if hit.size == n else (xn[hit], yn[hit])
                R = np.asarray(T_wc, np.float32)[:3, :3]
                # R^T n row-wise, by columns (a BLAS product stalls on a shared CPU), n = (-hx, -hy, 1) inv
                normals_c = np.stack([(R[2, k] - hx * R[0, k] - hy * R[1, k]) * inv for k in range(3)], axis=1)
                return irradiance(lamps, np.stack([xh * depth, yh * depth, depth], axis=1), normals_c, water)

            lit = submit(lamp_light)  # in another thread, while the texture is looked up
        a, light = shade_parts(window, geo["hit_x"], geo["hit_y"], footprint, sun_factor=sun, gradient=gradient)
        e = None if lit is None else lit.result()
    albedo, daylight, lamp_e = image(a), image(light, ()), image(e)
    haze = np.zeros((height, width, 3), np.float32)
    if lamps and water is not None:
        # the lit haze on a coarser grid (it is smooth), bilinearly up to the image
        import cv2

        step = BACKSCATTER_STEP
        h_c, w_c = -(-height // step), -(-width // step)
        rng_c = geo["range"][step // 2::step, step // 2::step]
        rng_c = np.pad(rng_c, ((0, h_c - rng_c.shape[0]), (0, w_c - rng_c.shape[1])), mode="edge").ravel()
        haze_c = _haze_table(K, width, height, lamps, water).at(rng_c).reshape(h_c, w_c, 3)
        haze = cv2.resize(haze_c, (w_c * step, h_c * step), interpolation=cv2.INTER_LINEAR)[:height, :width]
    direct = (albedo * lamp_e).reshape(height, width, 3) * gain
    # the far seabed's radiance: daylight only
    radiance = np.stack([albedo[:, k] * daylight for k in range(3)], axis=1).reshape(height, width, 3)
    effects: dict = {}
    view = through_water(geo, radiance, water, rng, lit={"direct": direct, "backscatter": haze * gain},
                         post=None if post is None else (lambda clean: post(clean, effects)), scatter=scatter,
                         sensor_gain=sensor_gain)
    W = np.ones(3, np.float32) if water is None else np.asarray(water.W, np.float32)
    illumination = lamp_e * gain
    for k in range(3):  # channel by channel: faster than broadcasting over a trailing axis of 3
        illumination[:, k] += daylight * W[k]
    illumination = illumination.reshape(height, width, 3)
    backscatter = haze * gain
    if water is not None:
        from marvo.physics.water import daylight_backscatter

        backscatter = backscatter + daylight_backscatter(water, geo["water_range"])
    if "snow_alpha" in effects:  # I = (1 - a) I_seabed + a S: the seabed's terms scale by 1 - a, S joins the haze
        a = effects["snow_alpha"][..., None].astype(np.float32)
        illumination = (1 - a) * illumination
        backscatter = (1 - a) * backscatter + a * effects["snow_radiance"].astype(np.float32)
    view.update({"albedo": albedo.reshape(height, width, 3), "illumination": illumination.astype(np.float32, copy=False),
                 "backscatter": backscatter.astype(np.float32, copy=False)})
    return view


def far_seabed(geo: dict) -> np.ndarray:
    """Flat indices of the pixels whose rays meet the seabed only beyond the ray caster's cut
    (``background_ranges``): they see the far seabed, taken as the mean of the seabed in view."""
    far = geo["water_range"].ravel() < OPEN_WATER_RANGE_M
    far[geo["hit"]] = False
    return np.flatnonzero(far)


def shade_view(geo: dict, K: np.ndarray) -> np.ndarray:
    """In-air linear radiance ``(H, W, 3)`` of a ``cast_view`` result (0 where no ground is hit)."""
    height, width = geo["depth"].shape
    hit = geo["hit"]
    radiance = np.zeros((width * height, 3), np.float32)
    if hit.size:
        footprint = float(np.median(geo["range"].ravel()[hit])) / float(np.asarray(K)[0, 0])
        radiance[hit] = shade(geo["window"], geo["hit_x"], geo["hit_y"], footprint)
    return radiance.reshape(height, width, 3)


def through_water(geo: dict, radiance: np.ndarray, water=None, rng: np.random.Generator | None = None,
                  lit: dict | None = None, post=None, scatter: tuple | None = None, sensor_gain: float = 1.0) -> dict:
    """The ``render_view`` outputs from geometry and in-air radiance: water model, noise, sRGB, fields (the far
    seabed's pixels, ``far_seabed``, take the mean radiance of the seabed in view); ``lit``: the vehicle lights' terms (``physics.water.render_underwater``); ``post``: a function of the
    recorded linear frame ``(H, W, 3)`` applied before the sensor noise (blur, snow); ``scatter``: ``(strength,
    fx, fy)`` of the forward-scattering blur of the direct signal (``sim.forward_scatter``), in water only;
    ``sensor_gain``: the analog gain the noise is drawn at (``physics.sensor.noise_at_gain``)."""
    from marvo.physics.sensor import add_sensor_noise, linear_to_srgb, noise_at_gain

    height, width = geo["depth"].shape
    # the sensor noise's normals are drawn in another thread while the water model runs (the same draws)
    normals = None if rng is None else submit(rng.standard_normal, (height, width, 3), np.float32)
    rng_m = np.nan_to_num(geo["range"], nan=0.0)
    water_r = geo["water_range"]
    far, hit = far_seabed(geo), geo["hit"]
    if far.size and hit.size:
        flat = np.array(radiance, np.float32).reshape(-1, 3)
        flat[far] = flat[hit].mean(axis=0)
        radiance = flat.reshape(height, width, 3)
    if water is None:
        if lit is not None:
            radiance = radiance + lit["direct"] + lit["backscatter"]
        clean = np.clip(radiance, 0.0, 1.0)
        beta = np.zeros((height, width, 3), np.float32)
        b_inf = np.zeros(3, np.float32)
    elif scatter is not None:
        clean, beta = _scattered_formation(radiance, rng_m, water_r, water, lit, *scatter)
        b_inf = np.asarray(water.B_inf, np.float32).copy()
    else:
        from marvo.physics.water import render_underwater

        seen = render_underwater(radiance, water_r, water, lit=lit)
        clean, beta, b_inf = seen["rgb"], seen["beta"], seen["B_inf"]
    if post is not None:
        clean = np.clip(post(clean), 0.0, 1.0)
    # the same noise render_underwater(noise_rng=rng) draws, after the effects on the exposure
    noise = {} if sensor_gain == 1.0 else noise_at_gain(sensor_gain)
    linear = add_sensor_noise(clean, rng, normals=normals.result(), **noise) if rng is not None else clean
    rgb = np.clip(linear_to_srgb(linear) * 255.0 + 0.5, 0, 255).astype(np.uint8)
    depth_out = np.nan_to_num(geo["depth"], nan=0.0).astype(np.float32)
    return {"rgb": rgb, "depth": depth_out, "range": rng_m, "beta": np.asarray(beta, np.float32),
            "B_inf": np.asarray(b_inf, np.float32), "linear": radiance, "clean": clean}


def _scattered_formation(radiance: np.ndarray, rng_m: np.ndarray, water_r: np.ndarray, water, lit: dict | None,
                         strength: float, fx: float, fy: float):
    """Eq. 1 (``physics.water.render_underwater``, with the lamps' terms) with the direct signal blurred by forward
    scattering (``sim.forward_scatter``) before the backscatter is added: ``(clean (H, W, 3), beta (H, W, 3))``."""
    from marvo.sim.forward_scatter import forward_scatter, scattering_depth

    from marvo.physics.water import daylight_backscatter, transmission

    r = np.asarray(water_r, np.float32)
    beta = water.beta_D(r)
    t = transmission(beta, r)
    radiance = np.clip(np.asarray(radiance, np.float32), 0.0, 1.0)
    W = np.asarray(water.W, np.float32)
    backscatter = daylight_backscatter(water, r)
    attenuated = np.empty_like(radiance)
    for k in range(3):  # channel by channel: broadcasting over a trailing axis of 3 is several times slower
        direct = radiance[..., k] * W[k]
        if lit is not None:
            direct = direct + np.asarray(lit["direct"][..., k], np.float32)
        attenuated[..., k] = direct * t[..., k]
    if lit is not None:
        backscatter = backscatter + np.asarray(lit["backscatter"], np.float32)
    direct = forward_scatter(attenuated, scattering_depth(rng_m, beta, strength), fx, fy)
    return np.clip(direct + backscatter, 0.0, 1.0).astype(np.float32), beta
