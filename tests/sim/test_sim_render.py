import numpy as np
import pytest

from marvo.errors import MarvoError
from marvo.physics.camera import depth_to_range
from marvo.physics.water import sample_water
from marvo.sim.camera import CameraRig
from marvo.sim.pairs import look_pose
from marvo.sim.render import cast_view, render_view

W, H = 96, 72
K = CameraRig("down", W, H, 10.0).K


def _pose_over(scene, x, y, altitude, yaw=0.4, tilt=np.pi / 2 - 0.1):
    return look_pose(np.array([x, y, float(scene.height_at(x, y)) + altitude]), yaw, tilt)


def _world_points(depth, T_wc):
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    cam = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
    return cam @ T_wc[:3, :3].T + T_wc[:3, 3], u, v


def test_render_view_contract(scene):
    T = _pose_over(scene, 10.0, 5.0, 2.5)
    water = sample_water(np.random.default_rng(0), "II")
    out = render_view(scene, T, K, W, H, water, rng=np.random.default_rng(1))
    assert out["rgb"].shape == (H, W, 3) and out["rgb"].dtype == np.uint8
    assert out["depth"].shape == (H, W) and out["depth"].dtype == np.float32
    assert out["beta"].shape == (H, W, 3) and out["B_inf"].shape == (3,)
    assert (out["depth"] > 0).all()
    # range is the length along the ray of the z-depth: an independent formula from the physics room
    np.testing.assert_allclose(out["range"], depth_to_range(out["depth"], K[0, 0], K[1, 1], K[0, 2], K[1, 2]), rtol=1e-5)


def test_hits_lie_on_the_ground(scene):
    T = _pose_over(scene, -4.0, 12.0, 3.0, tilt=0.6)
    depth = np.nan_to_num(cast_view(scene, T, K, W, H)["depth"])
    world, _, _ = _world_points(depth, T)
    assert len(world) > 0.5 * W * H
    np.testing.assert_allclose(world[:, 2], scene.height_at(world[:, 0], world[:, 1]), atol=1e-3)


def test_depth_reprojects_into_a_second_view(scene):
    T0 = _pose_over(scene, 20.0, -6.0, 2.5)
    T1 = T0.copy()
    T1[:3, 3] += np.array([0.5, 0.3, 0.1])
    d0 = render_view(scene, T0, K, W, H)["depth"]
    d1 = render_view(scene, T1, K, W, H)["depth"]
    world, _, _ = _world_points(d0, T0)
    cam1 = (world - T1[:3, 3]) @ T1[:3, :3]
    u1 = K[0, 0] * cam1[:, 0] / cam1[:, 2] + K[0, 2]
    v1 = K[1, 1] * cam1[:, 1] / cam1[:, 2] + K[1, 2]
    ui, vi = np.round(u1).astype(int), np.round(v1).astype(int)
    inside = (ui >= 0) & (ui < W) & (vi >= 0) & (vi < H)
    assert inside.mean() > 0.5
    # nearest-pixel lookup: the ground moves at most ~half a pixel, so compare against the ground tilt
    err = np.abs(d1[vi[inside], ui[inside]] - cam1[inside, 2])
    assert np.median(err) < 5e-3 and np.mean(err < 0.03) > 0.95


def test_in_air_rendering_and_water_change_the_image(scene):
    T = _pose_over(scene, 3.0, 3.0, 2.0)
    air = render_view(scene, T, K, W, H, None)
    assert not air["beta"].any() and air["rgb"].std() > 0
    murky = render_view(scene, T, K, W, H, sample_water(np.random.default_rng(0), "9C"))
    np.testing.assert_array_equal(air["depth"], murky["depth"])
    assert np.abs(air["rgb"].astype(int) - murky["rgb"]).mean() > 5


def test_looking_up_sees_open_water(scene):
    T = look_pose(np.array([0.0, 0.0, -5.0]), 0.0, -np.pi / 2 + 0.01)
    out = render_view(scene, T, K, W, H, sample_water(np.random.default_rng(0), "3C"))
    assert not out["depth"].any() and not out["range"].any()


@pytest.mark.parametrize("bad", [dict(K=np.eye(2)), dict(width=0), dict(T_wc=np.full((4, 4), np.nan))])
def test_bad_inputs_raise_one_line_errors(scene, bad):
    args = dict(T_wc=_pose_over(scene, 0.0, 0.0, 2.0), K=K, width=W, height=H)
    args.update(bad)
    with pytest.raises(MarvoError) as e:
        render_view(scene, args["T_wc"], args["K"], args["width"], args["height"])
    assert "\n" not in str(e.value)


def _mean_depth_in_child(args):
    scene_seed, T = args
    from marvo.sim.scene import Seafloor

    return float(render_view(Seafloor(scene_seed), T, CameraRig("down", 160, 128, 10.0).K, 160, 128)["depth"].mean())


def test_rendering_works_in_forked_workers():
    """A DataLoader-style forked worker must not wait on the parent's (absent) ray-casting threads."""
    import multiprocessing

    from marvo.sim.scene import Seafloor

    T = look_pose(np.array([2.0, 1.0, -12.5]), 0.2, 1.45)
    here = _mean_depth_in_child((8, T))  # the parent uses its thread pool first
    assert float(Seafloor(8).height_at(2.0, 1.0)) < -12.5
    with multiprocessing.get_context("fork").Pool(1) as pool:
        there = pool.map(_mean_depth_in_child, [(8, T)], chunksize=1)[0]
    assert there == pytest.approx(here, rel=1e-6)


def test_a_forward_view_has_no_false_horizon_at_the_ray_cut(scene):
    """A camera 2.5 m up looking 3 deg below the horizontal: rays that meet the seabed beyond the ray caster's
    20 m cut still cross the water to it (``background_ranges``: the range to the seabed's level, >= 20 m),
    rays above the horizontal see open water, and the far seabed's rays its mean radiance through the water.
    So the image has no step at the cut, where the seabed's direct signal used to stop and its backscatter
    jump to open water's (3C green: 63 % -> 100 % of B_inf; a step 7x the largest between seabed rows)."""
    from marvo.sim.render import MAX_RANGE_M, OPEN_WATER_RANGE_M

    T = _pose_over(scene, 10.0, 5.0, 2.5, tilt=np.radians(3.0))
    geo = cast_view(scene, T, K, W, H)
    missed = ~np.isfinite(geo["range"])
    assert missed.any() and (~missed).any()
    rays = np.stack(np.meshgrid(np.arange(W), np.arange(H)), -1).reshape(-1, 2)
    d = (np.c_[(rays - K[:2, 2]) / np.diag(K)[:2], np.ones(len(rays))] @ T[:3, :3].T).reshape(H, W, 3)
    down = missed & (d[..., 2] < 0)
    assert down.any() and (missed & (d[..., 2] > 0)).any()
    level = float(np.median(geo["window"].height))
    expect = (level - T[2, 3]) / d[..., 2] * np.linalg.norm(d, axis=2)
    np.testing.assert_allclose(geo["water_range"][down], np.clip(expect[down], MAX_RANGE_M, OPEN_WATER_RANGE_M), rtol=1e-4)
    assert (geo["water_range"][missed & (d[..., 2] > 0)] == OPEN_WATER_RANGE_M).all()
    # the image: along the middle column, from the last seabed row up, no step larger than the largest
    # step between seabed rows below it
    water = sample_water(np.random.default_rng(0), "3C")
    clean = render_view(scene, T, K, W, H, water)["clean"][:, W // 2, 1]
    hit_rows = np.flatnonzero(np.isfinite(geo["range"][:, W // 2]))
    top = hit_rows.min()
    steps_below = np.abs(np.diff(clean[top:top + 8]))
    assert abs(clean[top - 1] - clean[top]) <= 2.0 * steps_below.max() + 1e-3
