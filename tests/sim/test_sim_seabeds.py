"""``marvo synth dive --seabed``: named seabeds, each with the character it is named for, measured on its
baked ground, and dives that start over a structure."""
import hashlib

import numpy as np
import pytest

from marvo.errors import MarvoError
from marvo.sim import objects as obj
from marvo.sim.scene import SEABEDS, Seafloor

CELLS = [(i, j) for i in range(-2, 2) for j in range(-2, 2)]  # 16 x 16 m of 4 m rock cells


def _rocks(scene):
    """Share of the ground under rocks, their count per square metre and median radius."""
    rocks = [r for c in CELLS for r in scene.rocks_in_cell(*c)]
    cover = sum(np.pi * r.rx * r.ry for r in rocks) / (16.0 * 16.0)
    return cover, len(rocks) / (16.0 * 16.0), float(np.median([r.rx for r in rocks])) if rocks else 0.0


def _tile_stats(scene):
    t = scene.tile(0, 0)
    n = scene.samples_per_tile
    xs = scene.resolution_m * np.arange(n)
    X, Y = np.meshgrid(xs, xs)
    relief = t.height - scene.base_height(X, Y)  # ripples and objects over the smooth ground
    albedo = t.albedo.reshape(-1, 3).astype(float) / 255.0
    return relief, albedo.mean(axis=0), t.weights.reshape(-1, 3).mean(axis=0) / 255.0


def test_the_mixed_seabed_is_the_scene_it_was_before_named_seabeds():
    """The default ground is unchanged to the byte (training streams, benches and tests draw it)."""
    s = Seafloor(0)
    h = hashlib.sha256()
    for ij in [(0, 0), (-1, 2), (3, -1)]:
        t = s.tile(*ij)
        for a in (t.height, t.albedo, t.weights):
            h.update(a.tobytes())
    assert h.hexdigest() == "443984b585e6ff7649014274f7f12e409473e067fa08f36d020b66ca2d7bea05"


def test_each_natural_seabed_has_its_character():
    stats = {name: (_rocks(Seafloor(3, seabed=name)), _tile_stats(Seafloor(3, seabed=name)))
             for name in ("mixed", "sand", "gravel", "reef", "mud", "seagrass")}
    (sand_cover, _, _), (sand_relief, sand_albedo, _) = stats["sand"]
    assert sand_cover < 0.01  # open sand: a stone now and then
    assert np.std(sand_relief) > 0.015  # wave ripples (3.5 cm crests)
    (_, gravel_density, gravel_r), (_, _, gravel_weights) = stats["gravel"]
    (reef_cover, _, reef_r), _ = stats["reef"]
    (mixed_cover, mixed_density, _), (_, _, mixed_weights) = stats["mixed"]
    # pebbles, many and small, on ground that is the gravel photograph everywhere
    assert gravel_density > 4.0 and gravel_density > 5 * mixed_density and gravel_r < 0.1
    assert gravel_weights[0] > 0.95 > mixed_weights[0]
    assert reef_cover > max(0.4, 2 * mixed_cover) and reef_r > 2 * gravel_r  # boulders, many
    _, (mud_relief, mud_albedo, mud_weights) = stats["mud"]
    assert mud_albedo.mean() < 0.6 * sand_albedo.mean()  # dark fine sediment
    assert np.std(mud_relief) < 0.5 * np.std(sand_relief)  # no ripples
    assert mud_weights[0] < 0.3  # little of the gravel photograph
    _, (_, grass_albedo, grass_weights) = stats["seagrass"]
    assert grass_weights[1] > 0.6  # the grass photograph over most of the meadow
    assert grass_albedo[1] > grass_albedo[0] and grass_albedo[1] > grass_albedo[2]  # green


def test_a_pipeline_runs_through_its_site_and_the_dive_starts_over_it():
    from marvo.sim.trajectory import make_trajectory

    scene = Seafloor(4, seabed="pipeline")
    x0, y0, heading = scene.site
    u = np.array([np.cos(heading), np.sin(heading)])
    t = np.linspace(-60.0, 60.0, 241)  # 120 m of line: several 24 m object cells and their borders
    px, py = x0 + t * u[0], y0 + t * u[1]
    top = np.array([scene.height_at(np.array([x]), np.array([y]))[0] for x, y in zip(px, py)])
    over = top - scene.base_height(px, py)
    assert np.mean(over > 0.25) > 0.97  # the pipe (radius 0.2-0.4 m, 1.6 radii high) all along the line
    side = top - scene.height_at(px + 3.0 * -u[1], py + 3.0 * u[0])
    assert np.median(side) > 0.2  # 3 m beside it, the bare ground
    traj = make_trajectory("transect", scene, 20.0, 4)
    p = traj.state(np.array([0.0, 10.0]))
    assert np.hypot(p.p[0, 0] - x0, p.p[0, 1] - y0) == pytest.approx(3.0, abs=0.05)  # run-in before the site
    dist = abs(-(p.p[1, 0] - x0) * u[1] + (p.p[1, 1] - y0) * u[0])
    assert dist < 1.0  # 10 s on, the transect still flies along the pipe


def test_a_wreck_lies_at_its_site_and_nowhere_else():
    scene = Seafloor(6, seabed="wreck")
    x0, y0, _ = scene.site
    near = scene._objects_near(x0 - 10, x0 + 10, y0 - 10, y0 + 10)
    assert sum(isinstance(o, obj.Frame) for o in near) >= 5 and any(isinstance(o, obj.Chain) for o in near)
    assert scene._objects_near(x0 + 60, x0 + 80, y0 + 60, y0 + 80) == [] or all(
        isinstance(o, obj.Rock) for o in scene._objects_near(x0 + 60, x0 + 80, y0 + 60, y0 + 80))
    assert Seafloor(6).site is None and Seafloor(6, seabed="reef").site is None


def test_an_unknown_seabed_is_a_one_line_error_and_a_dive_records_its_seabed(tmp_path):
    import yaml

    from marvo.sim.dive import synth_dive

    with pytest.raises(MarvoError, match="--seabed 'coral' is unknown; use one of mixed, sand"):
        Seafloor(0, seabed="coral")
    with pytest.raises(MarvoError, match="--seabed 'coral'"):
        synth_dive(tmp_path / "bad", seconds=0.2, rate=5.0, resolution=(32, 24), progress=False, seabed="coral")
    assert not (tmp_path / "bad").exists()
    synth_dive(tmp_path / "w", seconds=0.2, seed=6, rate=5.0, resolution=(32, 24), progress=False, seabed="wreck")
    info = yaml.safe_load((tmp_path / "w" / "dive.yaml").read_text())
    assert info["arguments"]["seabed"] == "wreck" and info["scene"]["seabed"] == "wreck"
    assert info["scene"]["site_xy_heading"] == pytest.approx(list(Seafloor(6, seabed="wreck").site), abs=1e-4)
    assert set(SEABEDS) == {"mixed", "sand", "gravel", "reef", "mud", "seagrass", "pipeline", "wreck"}
