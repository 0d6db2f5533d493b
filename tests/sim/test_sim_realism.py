"""Image realism of the renders against the real-photo targets (docs/simulator.md, "Realism").

Local contrast is the std of (gray - GaussianBlur(gray, sigma 4 px)) in 8-bit levels, the measure
behind the EUVP table. The targets are set for 320x240 frames with fx = 240 at 3 m altitude (1.25 cm
pixels); here the centre 160x120 of such a frame is rendered (fx kept at 240): the same pixel footprint,
a quarter of the work. Scaling fx down instead would double the footprint and average out the 1-5 cm
grain the targets are about.
"""
import numpy as np
import pytest
import torch

from marvo.physics.water import sample_water, water_group
from marvo.sim.realism import down_views, local_contrast
from marvo.sim.render import through_water
from marvo.sim.scene import Seafloor

torch.set_num_threads(1)
WIDTH, HEIGHT, FOCAL = 160, 120, 240.0
K = np.array([[FOCAL, 0.0, WIDTH / 2], [0.0, FOCAL, HEIGHT / 2], [0.0, 0.0, 1.0]])
# docs/simulator.md targets at 3 m altitude: p50 local contrast per water group, and in air
TARGET = {"air": 12.0, "clear": 8.0, "coastal": 5.0, "turbid": 2.5}


@pytest.fixture(scope="module")
def views():
    places = ((-30.0, -20.0), (-10.0, 20.0), (10.0, 0.0), (30.0, -10.0))
    return down_views(Seafloor(0), places, K, WIDTH, HEIGHT, 3.0)


def test_sand_and_rocks_have_grain_scale_contrast_in_air(views):
    contrast = [local_contrast(through_water(geo, radiance)["rgb"]) for geo, radiance in views]
    assert min(contrast) > 0.7 * TARGET["air"] and np.median(contrast) >= TARGET["air"]


def test_underwater_frames_keep_contrast_and_sit_near_middle_grey(views):
    rng = np.random.default_rng(3)
    contrast = {"clear": [], "coastal": [], "turbid": []}
    for name in ("I", "II", "1C", "5C", "7C", "9C"):
        for _ in range(2):
            water = sample_water(rng, name)
            for geo, radiance in views:
                rgb = through_water(geo, radiance, water, rng)["rgb"]
                assert rgb.mean(axis=(0, 1)).max() <= 0.7 * 255  # locked exposure: never near saturation
                assert 0.2 * 255 < rgb.mean() < 0.6 * 255
                contrast[water_group(name)].append(local_contrast(rgb))
    for group, values in contrast.items():
        assert np.median(values) >= TARGET[group], (group, np.round(values, 1))
    assert np.median(contrast["clear"]) > np.median(contrast["coastal"]) > np.median(contrast["turbid"])


def test_frame_statistics_read_colour_clipping_and_darkness_off_a_known_frame():
    """A frame of known parts: a saturated white quarter, a black quarter, a green-blue half (OpenCV's 8-bit
    Lab, so a* < 0 for green and b* < 0 for blue) and no texture but the edges between them."""
    from marvo.sim.realism import frame_statistics

    rgb = np.zeros((40, 40, 3), np.uint8)
    rgb[:20, :20] = 255  # saturated
    rgb[20:, :] = (20, 140, 160)  # the water's green-blue
    s = frame_statistics(rgb)
    assert s["saturated"] == pytest.approx(0.25) and s["dark"] == pytest.approx(0.25)
    assert s["a"] < -10 and s["b"] < -5  # the median pixel is the green-blue half
    grey = frame_statistics(np.full((40, 40, 3), 128, np.uint8))
    assert grey["a"] == pytest.approx(0, abs=1) and grey["b"] == pytest.approx(0, abs=1)
    assert grey["contrast"] == pytest.approx(0) and grey["saturated"] == grey["dark"] == 0
    assert s["contrast"] > 10  # the edges


def test_the_direct_share_falls_with_turbidity_and_a_lit_dive_uses_its_stored_backscatter(tmp_path):
    from marvo.errors import MarvoError
    from marvo.sim.dive import synth_dive
    from marvo.sim.realism import direct_share

    kw = dict(seconds=0.2, seed=4, resolution=(64, 48), rate=5.0, progress=False)
    share = {}
    for w in ("3C", "7C", "9C"):
        synth_dive(tmp_path / w, water=w, **kw)
        share[w] = direct_share(tmp_path / w, every=1)["median"]
    assert 1.0 > share["3C"] > share["7C"] > share["9C"] > 0.0, share
    # lamps at 1.5 m: the lit water's haze (stored as backscatter) is in the frame; without it the share
    # would count the haze as seabed signal
    synth_dive(tmp_path / "lit", water="9C", lights="pair", altitude=1.5, daylight=0.05, **kw)
    lit = direct_share(tmp_path / "lit", every=1)
    assert 0.0 < lit["median"] < 0.9 and lit["frames"] == 2
    with pytest.raises(MarvoError, match="dive.yaml: not found"):
        direct_share(tmp_path)


def test_lighting_table_rows_name_their_camera_and_the_forward_view_sees_the_water_column(tmp_path):
    """A forward row's dives are rendered by the forward camera (dive.yaml says so), its rows are labelled
    apart from the down ones, and its frames hold water above the seabed: a wider spread of brightness
    between the image's top and bottom than the down view's over the same water."""
    import yaml

    from marvo.sim.realism import LIGHTINGS, lighting_table

    chosen = tuple(entry for entry in LIGHTINGS if entry[0] in ("daylight", "forward, daylight"))
    rows = lighting_table(tmp_path, [], waters=("3C",), seeds=(0,), seconds=0.4, lightings=chosen)
    assert set(rows) == {"coastal, daylight", "coastal, forward, daylight"}
    assert all(len(v) == 2 for v in rows.values())
    assert yaml.safe_load((tmp_path / "3C-forward-daylight-0" / "dive.yaml").read_text())["arguments"]["camera"] == "forward"

    def top_minus_bottom(folder):
        import cv2

        frame = cv2.imread(str(sorted((tmp_path / folder / "mav0" / "cam0" / "data").glob("*.png"))[0]), 0)
        h = frame.shape[0]
        return abs(float(frame[: h // 4].mean()) - float(frame[-h // 4:].mean()))

    assert top_minus_bottom("3C-forward-daylight-0") > 2 * top_minus_bottom("3C-daylight-0") + 5
