"""Small graphs and paths shared by the pgo tests (a uniquely named module: conftest names collide)."""
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from marvo.io.posegraph import PoseGraph2D, PoseGraph3D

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


def graph3d(seed=0, n=6):
    rng = np.random.default_rng(seed)
    eul = np.stack([rng.normal(0, 0.05, n), rng.normal(0, 0.05, n), rng.uniform(-3, 3, n)], 1)
    R = Rotation.from_euler("ZYX", eul[:, ::-1])  # yaw, pitch, roll
    t = rng.normal(size=(n, 3))
    poses = np.concatenate([t, R.as_quat()], 1)
    edges = np.array([(k, k + 1) for k in range(n - 1)] + [(0, n - 1), (1, 4)])
    Ri, Rj = R[edges[:, 0]], R[edges[:, 1]]
    rel_t = Ri.inv().apply(t[edges[:, 1]] - t[edges[:, 0]])
    meas = np.concatenate([rel_t, (Ri.inv() * Rj).as_quat()], 1)
    info = np.tile(np.diag([10, 10, 10, 100, 100, 100.0]), (len(edges), 1, 1))
    return PoseGraph3D(np.arange(n), poses, edges, meas, info)
