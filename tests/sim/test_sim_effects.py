"""Caustics, marine snow and motion blur (``sim.caustics``, ``sim.snow``, ``sim.motion_blur``): their physical
properties, the fields that still invert, the dive options and their bad input."""
from dataclasses import replace

import numpy as np
import pytest
import yaml

from marvo.errors import MarvoError
from marvo.physics.water import sample_water, with_gain
from marvo.sim.camera import CameraRig
from marvo.sim.caustics import KAPPA, N_WAVES, Caustics, pattern_mean
from marvo.sim.lights import light_rig
from marvo.sim.pairs import look_pose
from marvo.sim.render import SUN_DIRECTION, render_view
from marvo.sim.scene import Seafloor
from marvo.sim.snow import MarineSnow, snow_layer

W, H = 64, 48
K = CameraRig("down", W, H, 10.0).K


@pytest.fixture(scope="module")
def shallow():
    return Seafloor(5, seabed_depth_m=4.0)


def _down_pose(scene, x, y, altitude):
    return look_pose(np.array([x, y, float(scene.height_at(x, y)) + altitude]), 0.4, np.pi / 2 - 0.05)


def _water(kind="IB", daylight=1.0, gain=3.0):
    w = sample_water(np.random.default_rng(3), kind, nominal_range_m=None)
    return with_gain(replace(w, W=w.W * daylight, B_inf=w.B_inf * daylight), gain)


# --- caustics -----------------------------------------------------------------------------------------------

def test_the_pattern_normaliser_is_the_mean_over_independent_phases():
    """E_kappa from the Bessel integral against a Monte-Carlo draw of the phases."""
    phases = np.random.default_rng(0).uniform(0, 2 * np.pi, (400_000, N_WAVES))
    mc = np.exp(-KAPPA * np.abs(np.cos(phases).sum(1))).mean()
    assert pattern_mean() == pytest.approx(mc, rel=0.01)


def test_caustics_average_out_over_time_at_every_seabed_point():
    """The factor at 200 fixed points, averaged over 10 000 random times in three hours: each point's mean is
    1 within 4.5 of its own standard errors (std over time / sqrt(10 000), ~0.009 where the pattern is
    strongest), and the mean over the points within 0.005 of 1."""
    c = Caustics.draw(1, _water("I"), SUN_DIRECTION)
    xy = np.random.default_rng(2).uniform(-50, 50, (200, 2))
    times = np.random.default_rng(3).uniform(0, 10_800, 10_000)
    f = np.stack([c.factor(xy[:, 0], xy[:, 1], np.full(200, -2.0), t) for t in times]).astype(np.float64)
    assert f.std(0).mean() > 0.3  # a real pattern, not a constant
    stderr = f.std(0) / np.sqrt(len(times))
    assert np.all(np.abs(f.mean(0) - 1.0) < 4.5 * stderr)
    assert abs(f.mean() - 1.0) < 0.005
    assert (f >= 0).all()


def test_caustics_on_a_static_seabed_average_to_the_irradiance_without_them(shallow):
    """The stored illumination of a static view, averaged over 300 random times, is the no-caustics one
    within 2.5 % in the median pixel and 10 % in the worst (expected Monte-Carlo error: ~1.5 % one sigma)."""
    water = _water("IB")
    T = _down_pose(shallow, 10.0, 5.0, 1.5)
    c = Caustics.draw(4, water, SUN_DIRECTION)
    at_zero = render_view(shallow, T, K, W, H, water, caustics=c, time_s=0.0)
    base = render_view(shallow, T, K, W, H, water, lamps=light_rig("pair", 0.0))["illumination"]
    times = np.random.default_rng(5).uniform(0, 5000, 300)
    stack = np.stack([render_view(shallow, T, K, W, H, water, caustics=c, time_s=t)["illumination"] for t in times])
    seen = base[..., 1] > 0
    rel = np.abs(stack.mean(0)[..., 1][seen] / base[..., 1][seen] - 1)
    assert np.median(rel) < 0.025 and rel.max() < 0.10
    assert (stack[..., 1].std(0)[seen] / base[..., 1][seen]).mean() > 0.1  # and they do flicker
    assert not np.array_equal(at_zero["rgb"], render_view(shallow, T, K, W, H, water, caustics=c, time_s=0.5)["rgb"])


def test_caustics_stay_on_the_seabed_when_the_camera_moves(shallow):
    """At one time, two views 0.3 m apart see the same caustic factor at the same seabed points."""
    water = _water("IB")
    c = Caustics.draw(4, water, SUN_DIRECTION)
    ratios = []
    for dx in (0.0, 0.3):
        T = _down_pose(shallow, 10.0 + dx, 5.0, 1.5)
        on = render_view(shallow, T, K, W, H, water, caustics=c, time_s=7.0)
        off = render_view(shallow, T, K, W, H, water, lamps=light_rig("pair", 0.0))
        ratios.append((T, on["depth"], on["illumination"][..., 1] / np.maximum(off["illumination"][..., 1], 1e-9)))
    (T0, d0, r0), (T1, _, r1) = ratios
    v, u = np.mgrid[10:H - 10, 10:W - 10]
    z = d0[v, u]
    X = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1).reshape(-1, 3)
    Xw = X @ T0[:3, :3].T + T0[:3, 3]
    Xc1 = (Xw - T1[:3, 3]) @ T1[:3, :3]
    u1 = np.round(K[0, 0] * Xc1[:, 0] / Xc1[:, 2] + K[0, 2]).astype(int)
    v1 = np.round(K[1, 1] * Xc1[:, 1] / Xc1[:, 2] + K[1, 2]).astype(int)
    ok = (u1 >= 0) & (u1 < W) & (v1 >= 0) & (v1 < H)
    a, b = r0[v, u].ravel()[ok], r1[v1[ok], u1[ok]]
    assert ok.mean() > 0.3 and a.std() > 0.05
    assert np.corrcoef(a, b)[0, 1] > 0.9


def test_caustic_contrast_falls_with_depth_and_turbidity():
    clear, turbid = Caustics.draw(0, _water("I"), SUN_DIRECTION), Caustics.draw(0, _water("7C"), SUN_DIRECTION)
    depths = np.array([1.0, 3.0, 6.0, 12.0, 25.0])
    m = clear.contrast(depths)
    assert np.all(np.diff(m) < 0) and m[0] > 0.7 and m[-1] < 0.2
    ratio = turbid.contrast(depths) / m
    assert np.all(ratio < 1) and np.all(np.diff(ratio) < 0) and ratio[2] < 0.25  # 7C: gone by 6 m
    xy = np.random.default_rng(0).uniform(-20, 20, (2000, 2))
    spread = [clear.factor(xy[:, 0], xy[:, 1], np.full(2000, -d), 3.0).std() for d in depths]
    assert np.all(np.diff(spread) < 0)


def test_caustics_leave_the_lamps_light_alone(shallow):
    """With no daylight at all, caustics change nothing: the lamps' term is not modulated."""
    w = _water("IB")
    dark = replace(w, W=w.W * 0.0, B_inf=w.B_inf * 0.0)
    T = _down_pose(shallow, 10.0, 5.0, 1.5)
    lamps = light_rig("pair", 20.0)
    c = Caustics.draw(4, dark, SUN_DIRECTION)
    base = render_view(shallow, T, K, W, H, dark, rng=np.random.default_rng(1), lamps=lamps)
    for t in (0.0, 1.3):
        lit = render_view(shallow, T, K, W, H, dark, rng=np.random.default_rng(1), lamps=lamps, caustics=c, time_s=t)
        assert np.array_equal(lit["rgb"], base["rgb"]) and np.array_equal(lit["illumination"], base["illumination"])


# --- marine snow --------------------------------------------------------------------------------------------

def _snow_view(scene, density, power=20.0, rng=None, seed=2, daylight=0.05, kind="7C", size=(W, H)):
    water = _water(kind, daylight=daylight, gain=1.0)
    T = _down_pose(scene, 10.0, 5.0, 1.5)
    k = CameraRig("down", *size, 10.0).K
    snow = None if density is None else MarineSnow.draw(seed, density)
    return render_view(scene, T, k, *size, water, rng=rng, lamps=light_rig("pair", power), snow=snow, time_s=3.0)


def test_zero_snow_leaves_frames_and_fields_unchanged_bit_for_bit(scene):
    for power in (20.0, 0.0):
        a = _snow_view(scene, None, power, rng=np.random.default_rng(7))
        b = _snow_view(scene, 0.0, power, rng=np.random.default_rng(7))
        for key in ("rgb", "illumination", "backscatter", "clean"):
            assert np.array_equal(a[key], b[key]), key


def test_snow_particles_are_the_same_whatever_the_view_asks_for():
    """Deterministic from the seed, streamed by cube: two overlapping boxes share their particles there."""
    snow = MarineSnow.draw(3, 500.0)
    a = snow.particles(np.array([0.0, 0.0, -5.0]), np.array([2.0, 2.0, -3.0]), 1.0)
    b = snow.particles(np.array([1.0, 1.0, -4.0]), np.array([3.0, 3.0, -2.0]), 1.0)
    inside = lambda p: np.all((p["base"] >= [1.01, 1.01, -3.99]) & (p["base"] <= [1.99, 1.99, -3.01]), 1)  # noqa: E731
    pa = np.sort(a["base"][inside(a)], axis=0)
    pb = np.sort(b["base"][inside(b)], axis=0)
    assert len(pa) > 50 and np.array_equal(pa, pb)
    one = np.all((a["base"] >= [0.5, 0.5, -4.5]) & (a["base"] < [1.5, 1.5, -3.5]), 1)  # a cubic metre inside
    assert one.sum() == pytest.approx(500, abs=4 * np.sqrt(500))  # the density, within 4 Poisson sigma


def test_snow_cubes_kept_from_earlier_frames_give_the_draws_of_a_cold_start():
    """Each cube's particles are kept for the next frames (``snow._CUBES``), keyed by how many size classes the
    view asks of it: a view that asks a cube for fewer classes, then one that asks it for all, must get what a
    cold start gives, array for array; and the cache keeps to its particle budget."""
    from marvo.sim import snow as snow_module

    snow = MarineSnow.draw(5, 300.0)
    lo, hi = np.array([0.0, 0.0, -5.0]), np.array([2.0, 2.0, -3.0])
    snow_module._CUBES.clear()
    cold = snow.particles(lo, hi, 0.5)
    snow_module._CUBES.clear()
    big_only = snow.particles(lo, hi, 0.5, keep=lambda c: np.full(len(c), 1.5e-3))  # the largest class only
    assert 0 < len(big_only["radius"]) < len(cold["radius"]) and big_only["radius"].min() >= 1.0e-3
    warm = snow.particles(lo, hi, 0.5)
    assert snow_module._CUBES.hits == 0  # every cube asked for all classes is drawn anew
    again = snow.particles(lo, hi, 0.5)
    assert snow_module._CUBES.hits > 0
    for got in (warm, again):
        assert all(np.array_equal(got[k], cold[k]) for k in cold)
    small = snow_module._CubeCache(budget=500)
    for key in range(40):
        small.get(key, lambda: {"radius": np.zeros(30)})
    assert small.size <= 500 and small.get(39, lambda: None) is not None and small.hits == 1


def test_snow_is_brighter_with_the_lamps_on(scene):
    water = _water("7C", daylight=0.05, gain=1.0)
    T = _down_pose(scene, 10.0, 5.0, 1.5)
    depth = render_view(scene, T, K, W, H, water)["depth"]
    snow = MarineSnow.draw(2, 3000.0)
    args = (snow, np.array([3.0]), [T], K, W, H, depth, water)
    a_on, s_on = snow_layer(*args, light_rig("pair", 20.0), 1.0)
    a_off, s_off = snow_layer(*args, light_rig("pair", 0.0), 1.0)
    assert np.array_equal(a_on, a_off)  # the same particles
    seen = a_on > 0.05
    assert seen.sum() > 10
    assert np.median(s_on[seen].mean(1) / s_off[seen].mean(1)) > 3
    on, off = _snow_view(scene, 3000.0, 20.0), _snow_view(scene, 3000.0, 0.0)
    bare_on, bare_off = _snow_view(scene, None, 20.0), _snow_view(scene, None, 0.0)
    assert (on["clean"] - bare_on["clean"])[seen].mean() > 3 * (off["clean"] - bare_off["clean"])[seen].mean()


def test_the_count_of_bright_blobs_scales_with_the_density(scene):
    import cv2

    size = (160, 120)
    bare = _snow_view(scene, None, size=size)["clean"].mean(2)
    counts = []
    for density in (500.0, 2000.0):
        diff = _snow_view(scene, density, size=size)["clean"].mean(2) - bare
        n, _ = cv2.connectedComponents((diff > 0.01).astype(np.uint8), connectivity=8)
        counts.append(n - 1)
    assert counts[0] >= 10
    assert 2.5 < counts[1] / counts[0] < 5.0


# --- motion blur --------------------------------------------------------------------------------------------

def _moving(T, v_cam):
    """Poses of a camera translating at ``v_cam`` (camera frame, m/s) through ``T`` at t = 0."""
    def pose(t):
        out = T.copy()
        out[:3, 3] = T[:3, 3] + T[:3, :3] @ (np.asarray(v_cam) * t)
        return out
    return pose


def test_a_static_camera_is_not_blurred(scene):
    T = _down_pose(scene, 10.0, 5.0, 1.5)
    water = _water("3C")
    sharp = render_view(scene, T, K, W, H, water, rng=np.random.default_rng(4))
    held = render_view(scene, T, K, W, H, water, rng=np.random.default_rng(4), exposure_s=0.05, pose_at=lambda t: T)
    assert np.array_equal(sharp["rgb"], held["rgb"])


def test_blur_length_is_speed_times_exposure_over_the_ground_sample_distance(scene):
    """A camera 1 m over the seabed moving 0.5 m/s along image x for 100 ms: the blurred frame is the sharp
    one under a horizontal box of v e / GSD pixels (GSD = range / fx), fitted from the images, within 12 %."""
    from scipy.ndimage import convolve1d

    w, h = 160, 120
    k = CameraRig("down", w, h, 10.0).K
    T = _down_pose(scene, 10.0, 5.0, 1.0)
    sharp = render_view(scene, T, k, w, h)
    blur = render_view(scene, T, k, w, h, exposure_s=0.1, pose_at=_moving(T, (0.5, 0.0, 0.0)))
    gsd = float(np.median(sharp["depth"][sharp["depth"] > 0])) / k[0, 0]
    expected = 0.5 * 0.1 / gsd
    g_sharp, g_blur = sharp["clean"].mean(2), blur["clean"].mean(2)
    errors = {}
    for length in np.arange(1.0, 3 * expected, 0.1):
        n = int(np.ceil(length / 2))
        x = np.arange(-n, n + 1)
        kernel = np.clip(length / 2 + 0.5 - np.abs(x), 0, 1)
        fit = convolve1d(g_sharp, kernel / kernel.sum(), axis=1, mode="nearest")
        errors[length] = np.mean((fit - g_blur)[10:-10, 20:-20] ** 2)
    best = min(errors, key=errors.get)
    assert expected > 4
    assert best == pytest.approx(expected, rel=0.12)


def test_reprojection_blur_matches_the_sub_frame_average(scene):
    """The cheap blur against the exact mean of 12 sub-frame renders (320x240, a lit 3C frame, a camera
    moving 0.47 m/s and turning 0.3 rad/s about its axis, 30 ms): closer to the exact mean than half of what
    the blur changes. (The rest is mostly resampling: the renderer point-samples texture finer than a pixel,
    and sub-frame renders sample it elsewhere, where the remap interpolates.)"""
    from marvo.sim.motion_blur import exposure_average

    w, h = 320, 240
    k = CameraRig("down", w, h, 10.0).K
    T = _down_pose(scene, 10.0, 5.0, 1.2)
    water = _water("3C", daylight=0.3, gain=2.0)
    lamps = light_rig("pair", 20.0)
    base = _moving(T, (0.4, 0.25, 0.0))

    def pose(t):
        out = base(t)
        c, s = np.cos(0.3 * t), np.sin(0.3 * t)
        out[:3, :3] = out[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        return out

    e = 0.03
    approx = render_view(scene, T, k, w, h, water, lamps=lamps, exposure_s=e, pose_at=pose)["clean"]
    exact = exposure_average(lambda dt: render_view(scene, pose(dt), k, w, h, water, lamps=lamps)["clean"], e, 12)
    sharp = render_view(scene, T, k, w, h, water, lamps=lamps)["clean"]
    inner = (slice(8, -8), slice(8, -8))
    change = np.abs(exact - sharp)[inner].mean()
    assert change > 0.01
    assert np.abs(approx - exact)[inner].mean() < 0.5 * change


# --- the dive -----------------------------------------------------------------------------------------------

def test_the_dive_records_the_effects_and_its_fields_invert(tmp_path):
    from marvo.sim.dive import synth_dive

    out = tmp_path / "fx"
    synth_dive(out, seconds=0.4, seed=1, water="3C", resolution=(48, 36), rate=5.0, progress=False, seabed_depth=4.5,
               altitude=1.5, caustics=True, snow=800.0, exposure_ms=12.0)
    record = yaml.safe_load((out / "dive.yaml").read_text())
    args = record["arguments"]
    assert args["caustics"] is True and args["snow"] == 800.0 and args["exposure_ms"] == 12.0
    assert args["seabed_depth"] == 4.5 and record["scene"]["seabed_depth_m"] == 4.5
    assert len(record["effects"]["caustics"]["wavelengths_m"]) == N_WAVES and len(record["effects"]["snow"]["velocity_m_s"]) == 3
    npz = sorted((out / "mav0" / "water0" / "data").glob("*.npz"))[0]
    with np.load(npz) as f:
        assert f["illumination"].shape == (36, 48, 3) and f["backscatter"].shape == (36, 48, 3)


def test_a_dive_at_rest_is_not_blurred(tmp_path):
    """The vehicle hovers for its first second: those frames are the same with a shutter time as without."""
    import cv2

    from marvo.sim.dive import synth_dive

    kwargs = dict(seconds=3.0, seed=2, resolution=(48, 36), rate=2.5, progress=False)
    synth_dive(tmp_path / "sharp", **kwargs)
    synth_dive(tmp_path / "blur", exposure_ms=40.0, **kwargs)
    frames = [sorted((tmp_path / n / "mav0" / "cam0" / "data").glob("*.png")) for n in ("sharp", "blur")]
    same = [np.array_equal(cv2.imread(str(a)), cv2.imread(str(b))) for a, b in zip(*frames)]
    assert same[:3] == [True, True, True] and not same[-1]  # t = 0, 0.4, 0.8 s at rest; t = 2.8 s cruising


@pytest.mark.parametrize("bad, message", [
    ({"snow": -1.0}, "--snow -1.0"), ({"snow": float("nan")}, "--snow"), ({"exposure_ms": -2.0}, "--exposure-ms -2.0"),
    ({"exposure_ms": 500.0}, "--exposure-ms 500.0"), ({"seabed_depth": 1.0}, "--seabed-depth 1.0"),
    ({"seabed_depth": 2.5}, "would rise to"),
])
def test_bad_effect_options_raise_one_line_errors(tmp_path, bad, message):
    from marvo.sim.dive import synth_dive

    with pytest.raises(MarvoError, match=message) as err:
        synth_dive(tmp_path / "d", seconds=0.2, resolution=(32, 24), progress=False, **bad)
    assert "\n" not in str(err.value)


def test_cli_reports_negative_snow_in_one_line(tmp_path, capsys):
    from marvo.cli import main

    assert main(["synth", "dive", str(tmp_path / "d"), "--snow", "-3", "--seconds", "0.2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--snow -3.0" in err and "\n" not in err
