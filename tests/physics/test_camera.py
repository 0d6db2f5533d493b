"""depth_to_range against hand computations and back-projection."""
import numpy as np
import pytest

from marvo.errors import MarvoError
from marvo.physics.camera import depth_to_range


def test_centre_pixel_range_equals_depth_and_corner_by_hand():
    depth = np.full((5, 5), 3.0)
    rng = depth_to_range(depth, fx=2.0, fy=2.0, cx=2.0, cy=2.0)
    assert rng[2, 2] == pytest.approx(3.0)
    # pixel (u=0, v=0): ray slopes (-1, -1), so range = 3 * sqrt(1 + 1 + 1)
    assert rng[0, 0] == pytest.approx(3.0 * np.sqrt(3.0))
    # pixel (u=4, v=2): slopes (1, 0)
    assert rng[2, 4] == pytest.approx(3.0 * np.sqrt(2.0))


def test_range_is_the_norm_of_the_back_projected_point():
    rng_gen = np.random.default_rng(0)
    depth = rng_gen.uniform(0.5, 8.0, (48, 64))
    fx, fy, cx, cy = 481.2, 480.0, 31.5, 23.5
    v, u = np.mgrid[0:48, 0:64]
    points = np.stack([(u - cx) / fx * depth, (v - cy) / fy * depth, depth], axis=-1)
    np.testing.assert_allclose(depth_to_range(depth, fx, fy, cx, cy), np.linalg.norm(points, axis=-1))


def test_negative_fy_gives_the_same_range_and_zero_stays_zero():
    depth = np.random.default_rng(1).uniform(1, 4, (6, 8))
    depth[0, 0] = 0.0
    up = depth_to_range(depth, 481.2, -480.0, 3.5, 2.5)
    np.testing.assert_allclose(up, depth_to_range(depth, 481.2, 480.0, 3.5, 2.5))
    assert up[0, 0] == 0.0 and np.all(up >= depth)


def test_bad_input_raises():
    with pytest.raises(MarvoError, match="single-channel"):
        depth_to_range(np.ones((4, 4, 3)), 1, 1, 0, 0)
    with pytest.raises(MarvoError, match="non-zero"):
        depth_to_range(np.ones((4, 4)), 0.0, 1, 0, 0)
