"""Shared fixtures of the pgo tests: one thread, small graphs."""
from pathlib import Path

import numpy as np
import pytest
import torch

from marvo.io.posegraph import PoseGraph2D

torch.set_num_threads(1)
DATA = Path(__file__).resolve().parents[1] / "data" / "posegraph"


def chain_graph(thetas_true, noise_theta=0.0, seed=0):
    """A noise-free (or rotation-noisy) odometry chain with one loop closure 0 -> last."""
    from marvo.pgo.generate import dead_reckoning
    from marvo.pgo.se2 import between

    rng = np.random.default_rng(seed)
    n = len(thetas_true)
    truth = np.zeros((n, 3))
    truth[:, 2] = thetas_true
    truth[:, 0] = np.cumsum(np.cos(thetas_true))
    truth[:, 1] = np.cumsum(np.sin(thetas_true))
    edges = np.array([(k, k + 1) for k in range(n - 1)] + [(0, n - 1)])
    meas = between(truth[edges[:, 0]], truth[edges[:, 1]])
    meas[:, 2] += rng.normal(0, noise_theta, len(edges)) if noise_theta else 0.0
    info = np.tile(np.diag([100.0, 100.0, 400.0]), (len(edges), 1, 1))
    return PoseGraph2D(np.arange(n), dead_reckoning(n, edges, meas, truth[0]), edges, meas, info), truth


@pytest.fixture
def square_graph():
    """(graph, truth): 8 poses walking a square, with a loop closure."""
    return chain_graph(np.repeat([0.0, np.pi / 2, np.pi, -np.pi / 2], 2))
