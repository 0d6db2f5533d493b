"""Vehicle lights: inverse-square fall-off on a flat seabed, the lit frame inverts back to the albedo with
the stored fields, the lit water glows, dive.yaml records the options, bad rigs are refused."""
import numpy as np
import pytest
import yaml

from marvo.errors import MarvoError
from marvo.physics.sensor import srgb_to_linear
from marvo.physics.water import sample_water, with_gain
from marvo.sim.camera import CameraRig
from marvo.sim.lights import Lamp, irradiance, light_rig, volume_backscatter
from marvo.sim.pairs import look_pose
from marvo.sim.render import render_view

W, H = 96, 72
K = CameraRig("down", W, H, 10.0).K


def test_fall_off_is_inverse_square_on_a_flat_seabed_in_clear_air():
    """A lamp at the camera aimed straight down lights the point under it with P / h^2 (no water), and
    with water additionally by exp(-beta_D(h) h); off axis the cos^m beam and the incidence cosine act."""
    lamp = Lamp((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), 30.0, 5.0)
    heights = np.array([0.5, 1.0, 2.0, 4.0])
    pts = np.stack([np.zeros(4), np.zeros(4), heights], 1)
    up = np.tile([0.0, 0.0, -1.0], (4, 1))  # the seabed faces the camera
    e = irradiance((lamp,), pts, up)
    np.testing.assert_allclose(e[:, 1] * heights**2, 5.0, rtol=1e-5)
    water = sample_water(np.random.default_rng(0), "3C", nominal_range_m=None)
    ew = irradiance((lamp,), pts, up, water)
    np.testing.assert_allclose(ew / e, np.exp(-water.beta_D(heights) * heights[:, None]), rtol=1e-4)
    # off axis at the half-power angle, on a plane 1 m below: half the beam, the incidence cosine, the distance
    x = np.tan(np.radians(30.0))
    d2 = 1 + x * x
    off = irradiance((lamp,), np.array([[x, 0.0, 1.0]]), np.array([[0.0, 0.0, -1.0]]))[0, 0]
    assert off == pytest.approx(5.0 * 0.5 * (1 / np.sqrt(d2)) / d2, rel=1e-4)


def _lit_view(scene, water_type, altitude, lamps, daylight=1.0, effects=None):
    from dataclasses import replace

    x, y = 10.0, 5.0
    T = look_pose(np.array([x, y, float(scene.height_at(x, y)) + altitude]), 0.4, np.pi / 2 - 0.05)
    water = sample_water(np.random.default_rng(3), water_type, nominal_range_m=None)
    water = with_gain(replace(water, W=water.W * daylight, B_inf=water.B_inf * daylight), 4.0)
    kwargs = {}
    if effects:  # the dive's effects: caustics on the daylight, marine snow in front
        from marvo.sim.caustics import Caustics
        from marvo.sim.render import SUN_DIRECTION
        from marvo.sim.snow import MarineSnow

        kwargs = {"caustics": Caustics.draw(1, water, SUN_DIRECTION), "snow": MarineSnow.draw(1, 3000.0), "time_s": 2.0}
    return render_view(scene, T, K, W, H, water, lamps=lamps, **kwargs), water


@pytest.mark.parametrize("effects", [False, True], ids=["plain", "caustics+snow"])
def test_lit_frame_inverts_back_to_the_albedo_with_the_stored_fields(scene, effects):
    """(I - backscatter) exp(beta_D range) / illumination, from the 8-bit frame and the fields a dive
    stores, gives back the albedo wherever the direct signal is well above the 8-bit steps; with caustics
    (in ``illumination``) and snow (its cover scales ``illumination``, its light joins ``backscatter``) too,
    on a seabed 4 m deep where the caustics show."""
    from marvo.sim.scene import Seafloor

    # with the effects, more daylight for the caustics to modulate and dimmer lamps
    daylight, power = (0.4, 4.0) if effects else (0.1, 20.0)
    ground = Seafloor(5, seabed_depth_m=4.0) if effects else scene
    view, _ = _lit_view(ground, "3C", 1.2, light_rig("pair", power), daylight=daylight, effects=effects)
    if effects:  # the effects are there: the frame is not the one without them
        bare, _ = _lit_view(ground, "3C", 1.2, light_rig("pair", power), daylight=daylight)
        assert np.abs(view["rgb"].astype(float) - bare["rgb"]).mean() > 3.0
    lin = srgb_to_linear(view["rgb"] / 255.0)
    t = np.exp(-view["beta"] * view["range"][..., None])
    direct = view["albedo"] * view["illumination"] * t
    ok = (direct > 0.08) & (lin < 0.95)
    assert ok.mean() > 0.2
    recovered = (lin - view["backscatter"]) / (view["illumination"] * t)
    rel = np.abs(recovered[ok] / view["albedo"][ok] - 1)
    assert np.median(rel) < 0.03 and np.quantile(rel, 0.9) < 0.1


def test_lamps_light_the_seabed_and_the_water_in_front_of_it(scene):
    """In turbid water with little daylight the lamps brighten the near seabed and make their own haze;
    the haze is brightest along the rays that pass close to a lamp."""
    dark, _ = _lit_view(scene, "7C", 1.5, light_rig("pair", 0.0), daylight=0.05)  # lamps off
    lit, water = _lit_view(scene, "7C", 1.5, light_rig("pair", 20.0), daylight=0.05)
    assert lit["illumination"].mean() > 5 * dark["illumination"].mean()
    assert lit["backscatter"].mean() > 2 * dark["backscatter"].mean()
    rays = np.array([[-0.3, 0.0, 1.0], [0.0, 0.0, 1.0]])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    haze = volume_backscatter(light_rig("pair", 20.0), rays, np.array([3.0, 3.0]), water)
    assert (haze > 0).all() and haze[0, 1] > haze[1, 1]


def test_lit_haze_table_matches_a_fine_quadrature_of_the_single_scattering_integral():
    """``volume_backscatter`` (a running integral on 64 log-spaced ranges, read between them; 0.003-0.15 % off) against the
    module's integral evaluated directly with 200000 midpoints per ray: pi beta_B sum over lamps of
    P cos^m / d^2 exp(-beta_D(d) d) HG(angle) exp(-beta_D(s) s) ds from S_MIN to the hit."""
    from marvo.sim.lights import HG_G, S_MIN

    water = sample_water(np.random.default_rng(2), "7C", nominal_range_m=None)
    lamps = light_rig("pair", 20.0)
    rays = np.array([[-0.3, 0.1, 1.0], [0.0, 0.0, 1.0], [0.4, -0.3, 1.0]])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    ranges = np.array([0.7, 1.5, 3.3])
    got = volume_backscatter(lamps, rays, ranges, water)
    for ray, r, value in zip(rays, ranges, got):
        edges = np.linspace(S_MIN, r, 200001)
        s = 0.5 * (edges[1:] + edges[:-1])
        total = np.zeros(3)
        for lamp in lamps:
            v = s[:, None] * ray - np.asarray(lamp.position)
            d = np.linalg.norm(v, axis=1)
            cos_beam = np.clip(v @ lamp.axis / d, 0, None)
            cos_angle = -(v @ ray) / d
            hg = (1 - HG_G**2) / (4 * np.pi * (1 + HG_G**2 - 2 * HG_G * cos_angle) ** 1.5)
            light = lamp.power * cos_beam**lamp.exponent / d**2 * hg
            paths = np.exp(-water.beta_D(d) * d[:, None]) * np.exp(-water.beta_D(s) * s[:, None])
            total += (light[:, None] * paths).sum(0) * (edges[1] - edges[0])
        expected = np.pi * water.beta_B * total
        np.testing.assert_allclose(value, expected, rtol=0.005)  # the 24 samples up to the hit it replaced: 0.9-1.5 % off
    # a hit nearer than the first sample has no haze in front of it; open water reads the far end
    near_and_open = volume_backscatter(lamps, rays[:2], np.array([0.01, np.inf]), water)
    assert (near_and_open[0] == 0).all() and (near_and_open[1] > got[1]).all()


@pytest.mark.parametrize("lamp, message", [
    (Lamp((0, 0, 0), (0, 0, -1.0)), "points away from the field of view"),
])
def test_lamp_aimed_away_is_refused(lamp, message):
    from marvo.sim.lights import check_rig

    with pytest.raises(MarvoError, match=message):
        check_rig((lamp,))


def test_bad_light_options_raise_one_line_errors(tmp_path):
    from marvo.sim.dive import synth_dive

    for kwargs, message in [({"lights": "disco"}, "--lights 'disco'"), ({"altitude": 0.0}, "--altitude"),
                            ({"altitude": -1.0}, "--altitude"), ({"daylight": 0.0}, "--daylight"),
                            ({"daylight": 1.5, "lights": "spot"}, "--daylight")]:
        with pytest.raises(MarvoError, match=message) as err:
            synth_dive(tmp_path / "d", seconds=0.2, resolution=(32, 24), progress=False, **kwargs)
        assert "\n" not in str(err.value)
    with pytest.raises(MarvoError, match="half-angle"):
        Lamp((0, 0, 0), (0, 0, 1), 95.0)


def test_lit_dive_records_its_options_and_stores_the_lit_fields(tmp_path):
    from marvo.sim.dive import synth_dive

    out = tmp_path / "lit"
    synth_dive(out, seconds=0.2, seed=1, water="7C", resolution=(32, 24), rate=5.0, progress=False,
               altitude=1.5, lights="spot", lamp_power=30.0, daylight=0.2)
    args = yaml.safe_load((out / "dive.yaml").read_text())["arguments"]
    assert args["altitude"] == 1.5 and args["lights"] == "spot" and args["lamp_power"] == 30.0 and args["daylight"] == 0.2
    assert yaml.safe_load((out / "dive.yaml").read_text())["trajectory"]["altitude_m"] == 1.5
    npz = sorted((out / "mav0" / "water0" / "data").glob("*.npz"))[0]
    with np.load(npz) as f:
        assert f["illumination"].shape == (24, 32, 3) and f["backscatter"].shape == (24, 32, 3)


def test_a_folder_holding_a_sequence_is_refused_unless_overwritten(tmp_path):
    """A second dive into the same folder would leave the first one's frames beside its own."""
    from marvo.sim.dive import synth_dive

    out = tmp_path / "seq"
    synth_dive(out, seconds=0.4, seed=1, resolution=(32, 24), rate=5.0, progress=False)
    with pytest.raises(MarvoError, match="already holds a sequence"):
        synth_dive(out, seconds=0.2, seed=2, resolution=(32, 24), rate=5.0, progress=False)
    synth_dive(out, seconds=0.2, seed=2, resolution=(32, 24), rate=5.0, progress=False, overwrite=True)
    frames = list((out / "mav0" / "cam0" / "data").glob("*.png"))
    assert len(frames) == 2  # 0.2 s at 5 Hz, none of the first dive's 3 left


def test_a_jpeg_recorded_dive_is_the_same_render_through_libjpeg_with_its_fields_untouched(tmp_path):
    """--compression jpeg: each frame is the uncompressed dive's frame encoded and decoded at --quality (an
    independent cv2 round trip here), its 8x8 block edges show, and the water fields are the same."""
    import cv2

    from marvo.sim.dive import synth_dive

    kwargs = dict(seconds=0.4, seed=2, water="7C", resolution=(96, 72), rate=5.0, progress=False)
    synth_dive(tmp_path / "raw", **kwargs)
    synth_dive(tmp_path / "jpg", compression="jpeg", quality=30, **kwargs)
    assert yaml.safe_load((tmp_path / "jpg" / "dive.yaml").read_text())["arguments"]["compression"] == "jpeg"
    assert yaml.safe_load((tmp_path / "jpg" / "dive.yaml").read_text())["arguments"]["quality"] == 30
    frames = lambda name: sorted((tmp_path / name / "mav0" / "cam0" / "data").glob("*.png"))  # noqa: E731
    boundary, inside = [], []
    for raw, jpg in zip(frames("raw"), frames("jpg")):
        bgr = cv2.imread(str(raw), cv2.IMREAD_COLOR)
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 30])
        assert np.array_equal(cv2.imread(str(jpg), cv2.IMREAD_COLOR), cv2.imdecode(buf, cv2.IMREAD_COLOR))
        for path, store in ((jpg, boundary), (raw, inside)):
            g = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE).astype(float)
            step = np.abs(np.diff(g, axis=1))
            store.append(step[:, 7::8].mean() / step[:, 3::8].mean())  # across block edges / inside blocks
    assert np.mean(boundary) > 1.2 * np.mean(inside)
    for a, b in zip(*(sorted((tmp_path / n / "mav0" / "water0" / "data").glob("*.npz")) for n in ("raw", "jpg"))):
        with np.load(a) as fa, np.load(b) as fb:
            assert all(np.array_equal(fa[k], fb[k]) for k in fa.files)
    with pytest.raises(MarvoError, match="--quality 0"):
        synth_dive(tmp_path / "bad", compression="jpeg", quality=0, **kwargs)


def test_the_kept_haze_table_follows_the_water(scene):
    """The lit haze's table is kept between frames by camera, rig and water: the same view in the same water
    renders the same haze again, another water gets its own (not the first one's), and a gain (auto-exposure)
    scales the haze without a new table."""
    from dataclasses import replace

    from marvo.sim.render import _HAZE_TABLES

    first, water = _lit_view(scene, "7C", 1.5, light_rig("pair", 20.0), daylight=0.05)
    clearer = replace(water, beta_B=water.beta_B * 0.5)
    lamps = light_rig("pair", 20.0)
    T = look_pose(np.array([10.0, 5.0, float(scene.height_at(10.0, 5.0)) + 1.5]), 0.4, np.pi / 2 - 0.05)
    again = render_view(scene, T, K, W, H, water, lamps=lamps)
    other = render_view(scene, T, K, W, H, clearer, lamps=lamps)
    np.testing.assert_array_equal(again["backscatter"], first["backscatter"])
    lamp_haze = first["backscatter"] - render_view(scene, T, K, W, H, water, lamps=light_rig("pair", 0.0))["backscatter"]
    other_haze = other["backscatter"] - render_view(scene, T, K, W, H, clearer, lamps=light_rig("pair", 0.0))["backscatter"]
    assert 0.3 < other_haze.mean() / lamp_haze.mean() < 0.7  # half the scattering, about half the lit haze
    kept = set(_HAZE_TABLES)
    brighter = render_view(scene, T, K, W, H, with_gain(water, 2.0), lamps=lamps)
    assert set(_HAZE_TABLES) == kept  # the gain needs no new table (a new one would change the keys, full or not)
    np.testing.assert_allclose(brighter["backscatter"] - render_view(scene, T, K, W, H, with_gain(water, 2.0),
                               lamps=light_rig("pair", 0.0))["backscatter"], 2.0 * lamp_haze, rtol=1e-4, atol=1e-7)
