"""Generated training and benchmark graphs."""
import numpy as np

from marvo.io.posegraph import read_pose_graph, write_g2o
from marvo.pgo.generate import auv_survey_graph, manhattan_graph, random_training_graph, with_rotation_noise
from marvo.pgo.se2 import wrap_angle


def test_generated_graphs_are_valid_files_with_loop_closures(tmp_path):
    rng = np.random.default_rng(0)
    for k, g in enumerate([manhattan_graph(rng, 60, loop_probability=1.0), auv_survey_graph(rng),
                           random_training_graph(rng)]):
        write_g2o(tmp_path / f"{k}.g2o", g)
        back = read_pose_graph(tmp_path / f"{k}.g2o")  # connected, no duplicates, PD information
        assert back.num_edges >= back.num_poses - 1
        if k < 2:
            assert np.any(np.abs(back.edges[:, 0] - back.edges[:, 1]) > 1)  # loop closures


def test_noise_free_dead_reckoning_is_the_truth():
    g = manhattan_graph(np.random.default_rng(1), 40, sigma_xy=1e-12, sigma_theta=1e-12, loop_probability=1.0)
    # on a grid walk every pose lies on integer coordinates with a multiple of 90 degrees
    np.testing.assert_allclose(g.poses[:, :2], np.round(g.poses[:, :2]), atol=1e-9)
    np.testing.assert_allclose(np.sin(2 * g.poses[:, 2]), 0, atol=1e-9)
    assert np.any(np.abs(g.edges[:, 0] - g.edges[:, 1]) > 1)


def test_rotation_noise_variant_changes_only_rotations_by_about_sigma():
    g = manhattan_graph(np.random.default_rng(2), 200, loop_probability=1.0)
    noisy = with_rotation_noise(g, 0.2, np.random.default_rng(0))
    d = wrap_angle(noisy.measurements[:, 2] - g.measurements[:, 2])
    assert 0.15 < d.std() < 0.25
    np.testing.assert_array_equal(noisy.measurements[:, :2], g.measurements[:, :2])
    np.testing.assert_array_equal(noisy.information, g.information)
