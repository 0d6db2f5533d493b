"""The gymnasium environment."""
import gymnasium as gym
import numpy as np
import pytest

from marvo.pgo.env import EDGE_FEATURES, PoseGraphEnv
from marvo.pgo.generate import manhattan_graph


def _toy(square_graph):
    graph, truth = square_graph
    poses = truth.copy()
    poses[4, 2] += 0.5  # one pose turned wrong: edges (3, 4) and (4, 5) disagree
    return graph.with_poses(poses)


def test_registered_and_observation_in_its_space(square_graph):
    env = gym.make("marvo/PoseGraphSE2-v0", graphs=_toy(square_graph), max_steps=5).unwrapped
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs.edges.shape == (8, len(EDGE_FEATURES)) and info["oc_log"] > 0


def test_a_step_that_fixes_the_worst_edge_earns_positive_reward(square_graph):
    env = PoseGraphEnv(_toy(square_graph), beta=0.5, max_steps=5)
    env.reset(seed=0)
    # worst edge by rank (-1), half-way retraction on every tangent coordinate
    _, reward, _, _, info = env.step(np.array([-1.0, 0.0, 0.0, 0.0]))
    assert reward > 0 and info["oc_log"] < info["oc_log_start"]
    # an uncorrected ("zero gain") step changes nothing
    _, reward, _, _, _ = env.step(np.array([-1.0, -1.0, -1.0, -1.0]))
    assert reward == pytest.approx(0.0, abs=1e-12)


def test_cycle_mode_rotates_only_and_episode_truncates(square_graph):
    env = PoseGraphEnv(_toy(square_graph), max_steps=4, mode="cycle")
    env.reset(seed=0)
    before = env.poses.copy()
    done = [env.step(np.array([0.0]))[3] for _ in range(4)]  # edges 0..3 in order; edge 3 is (3, 4)
    moved = np.flatnonzero(np.any(env.poses != before, axis=1))
    assert env.action_space.shape == (1,) and list(moved) == [4]
    np.testing.assert_array_equal(env.poses[:, :2], before[:, :2])
    assert done == [False, False, False, True]


def test_pose_zero_never_moves_and_theta_stays_wrapped():
    env = PoseGraphEnv(lambda rng: manhattan_graph(rng, 30, sigma_theta=0.3), max_steps=40)
    env.reset(seed=1)
    p0 = env.poses[0].copy()
    rng = np.random.default_rng(0)
    for _ in range(40):
        env.step(rng.uniform(-1, 1, 4))
    np.testing.assert_array_equal(env.poses[0], p0)
    assert np.all(np.abs(env.poses[:, 2]) <= np.pi)
