import numpy as np
import pytest

from marvo.sim import objects as obj
from marvo.sim.scene import Seafloor


def test_tiles_are_deterministic_per_seed():
    a, b, c = (Seafloor(seed, tile_size_m=2.0).tile(2, -1) for seed in (11, 11, 12))
    assert a.height.tobytes() == b.height.tobytes() and a.albedo.tobytes() == b.albedo.tobytes()
    assert a.height.tobytes() != c.height.tobytes()


def test_ground_is_continuous_across_tile_edges(scene):
    edge = scene.tile_size_m * 3
    y = np.linspace(0.0, scene.tile_size_m, 50)
    eps = 1e-4
    left, right = scene.height_at(np.full_like(y, edge - eps), y), scene.height_at(np.full_like(y, edge + eps), y)
    assert np.abs(left - right).max() < 5e-3


def test_heights_stay_in_the_declared_bounds(scene):
    lo, hi = scene.height_bounds
    for key in [(0, 0), (-3, 2), (7, 7)]:
        h = scene.tile(*key).height
        assert lo <= h.min() and h.max() <= hi


def test_window_matches_point_queries(scene):
    w = scene.window(1.0, 9.0, -3.0, 4.0)
    rows, cols = np.array([5, 100, 250]), np.array([7, 300, 330])
    x, y = w.x0 + cols * w.resolution, w.y0 + rows * w.resolution
    np.testing.assert_allclose(scene.height_at(x, y), w.height[rows, cols], atol=1e-5)


def test_local_slope_bound_holds(scene):
    """Every cell's gradient is below the bound of its block (the bound the ray marcher steps by)."""
    from marvo.sim.scene import SLOPE_BLOCK

    w = scene.window(-8.0, 8.0, -8.0, 8.0)
    gx = np.abs(np.diff(w.height, axis=1))[:-1] / w.resolution
    gy = np.abs(np.diff(w.height, axis=0))[:, :-1] / w.resolution
    grad = np.hypot(gx, gy)
    rows, cols = np.indices(grad.shape)
    bound = w.slope_blocks[rows // SLOPE_BLOCK, cols // SLOPE_BLOCK]
    assert np.all(grad <= bound + 1e-4)
    assert np.median(w.slope_blocks) < 0.5 * w.slope_blocks.max()  # gentle ground gets long steps


def test_scene_holds_rocks_pipes_chains_frames_and_open_sand():
    scene = Seafloor(2)
    kinds = {type(o) for i in range(-3, 3) for j in range(-3, 3) for o in scene.objects_in_cell(i, j)}
    assert {obj.Pipe, obj.Chain, obj.Frame} <= kinds
    assert sum(len(scene.rocks_in_cell(i, 0)) for i in range(-10, 10)) > 5
    x, y = np.meshgrid(np.linspace(-100, 100, 80), np.linspace(-100, 100, 80))
    sand = scene.sandiness(x, y)
    assert (sand > 0.95).mean() > 0.1 and (sand < 0.05).mean() > 0.1


def test_object_top_surfaces():
    X, Y = np.meshgrid(np.linspace(-1, 1, 41), np.linspace(-1, 1, 41))
    pipe = obj.Pipe(-1.0, 0.0, 1.0, 0.0, radius=0.2, za=-10.0, zb=-10.0)
    top = pipe.top(X, Y)
    # crest of the cylinder: axis at z + 0.6 r, top one radius above it
    assert np.nanmax(top) == pytest.approx(-10.0 + 1.6 * 0.2, abs=1e-9)
    assert np.isnan(top[np.abs(Y) > 0.21]).all()
    frame = obj.Frame(0.0, 0.0, 1.2, 0.8, 0.0, 0.1, 0.25, -10.0)
    ft = frame.top(X, Y)
    assert np.isfinite(ft[20, 20])  # the cross beam passes the centre
    assert np.isnan(ft[20, 30])  # inside the rim, off the cross beam: open
    assert np.nanmax(ft) == pytest.approx(-9.75)


def test_tile_cache_is_bounded():
    scene = Seafloor(0, cache_tiles=4, tile_size_m=2.0)
    for i in range(7):
        scene.tile(i, 0)
    assert len(scene._tiles) == 4
