"""Generated planar pose graphs for training and benchmarks: Manhattan worlds, AUV lawn-mower surveys,
and noisy variants of real graphs (extra rotation noise, like M3500a/b/c).

Every generator returns a ``PoseGraph2D`` whose initial guess is dead reckoning: the measurements
composed along a breadth-first spanning tree from vertex 0, as an odometry front end would give.
"""
from __future__ import annotations

from collections import deque

import numpy as np

from marvo.io.posegraph import PoseGraph2D
from marvo.pgo.se2 import between, compose, inverse, wrap_angle


def dead_reckoning(num_poses: int, edges: np.ndarray, measurements: np.ndarray,
                   pose0: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) poses composed along a BFS spanning tree from vertex 0 (odometry edges come first)."""
    adjacency: list[list[tuple[int, int]]] = [[] for _ in range(num_poses)]
    # odometry edges (|i - j| = 1) first, so the tree follows the trajectory where it can
    order = np.argsort(np.abs(edges[:, 0] - edges[:, 1]) != 1, kind="stable")
    for k in order:
        a, b = edges[k]
        adjacency[a].append((b, k))
        adjacency[b].append((a, k))
    poses = np.zeros((num_poses, 3))
    if pose0 is not None:
        poses[0] = pose0
    done = np.zeros(num_poses, bool)
    done[0] = True
    queue = deque([0])
    while queue:
        a = queue.popleft()
        for b, k in adjacency[a]:
            if done[b]:
                continue
            z = measurements[k]
            poses[b] = compose(poses[a], z if edges[k, 0] == a else inverse(z))
            done[b] = True
            queue.append(b)
    return poses


def _graph_from_truth(truth: np.ndarray, pairs: list[tuple[int, int]], rng: np.random.Generator,
                      sigma_xy: float, sigma_theta: float, name: str) -> PoseGraph2D:
    edges = np.array(pairs, np.int64)
    clean = between(truth[edges[:, 0]], truth[edges[:, 1]])
    noise = rng.normal(0.0, 1.0, clean.shape) * np.array([sigma_xy, sigma_xy, sigma_theta])
    meas = compose(clean, noise)
    info = np.tile(np.diag([1 / sigma_xy**2, 1 / sigma_xy**2, 1 / sigma_theta**2]), (len(edges), 1, 1))
    n = len(truth)
    return PoseGraph2D(np.arange(n, dtype=np.int64), dead_reckoning(n, edges, meas, truth[0]), edges, meas,
                       info, source=name)


def manhattan_graph(rng: np.random.Generator, num_poses: int = 60, sigma_xy: float = 0.05,
                    sigma_theta: float = 0.05, loop_probability: float = 0.5,
                    turn_probability: float = 0.3) -> PoseGraph2D:
    """A robot on a unit grid (M3500-like): unit steps, 90-degree turns, loop closures on revisits."""
    truth = np.zeros((num_poses, 3))
    for k in range(1, num_poses):
        heading = truth[k - 1, 2]
        if rng.random() < turn_probability:
            heading = wrap_angle(heading + rng.choice([-np.pi / 2, np.pi / 2]))
        truth[k] = (np.round(truth[k - 1, 0] + np.cos(heading)), np.round(truth[k - 1, 1] + np.sin(heading)), heading)
    pairs = [(k - 1, k) for k in range(1, num_poses)]
    cells: dict[tuple[int, int], list[int]] = {}
    for k in range(num_poses):
        cell = (int(truth[k, 0]), int(truth[k, 1]))
        for earlier in cells.get(cell, []):
            if k - earlier > 1 and rng.random() < loop_probability:
                pairs.append((earlier, k))
        cells.setdefault(cell, []).append(k)
    return _graph_from_truth(truth, pairs, rng, sigma_xy, sigma_theta, "manhattan")


def auv_survey_graph(rng: np.random.Generator, lanes: int = 4, poses_per_lane: int = 12,
                     lane_spacing: float = 2.0, step: float = 1.0, sigma_xy: float = 0.05,
                     sigma_theta: float = 0.03, loop_probability: float = 0.5) -> PoseGraph2D:
    """A lawn-mower survey: parallel lanes in alternating directions, loop closures between poses of
    neighbouring lanes that image the same seafloor (closer than 1.5 lane spacings)."""
    truth = []
    for lane in range(lanes):
        y = lane * lane_spacing
        heading = 0.0 if lane % 2 == 0 else np.pi
        xs = np.arange(poses_per_lane) * step
        if lane % 2:
            xs = xs[::-1]
        truth.extend((x, y, heading) for x in xs)
    truth = np.array(truth)
    truth[:, 2] = wrap_angle(truth[:, 2] + rng.normal(0, 0.02, len(truth)))
    n = len(truth)
    pairs = [(k - 1, k) for k in range(1, n)]
    lane_of = np.arange(n) // poses_per_lane
    for j in range(n):
        for i in range(j):
            if j - i > 1 and lane_of[j] - lane_of[i] == 1 and np.linalg.norm(truth[i, :2] - truth[j, :2]) < 1.5 * lane_spacing \
                    and rng.random() < loop_probability / 3:
                pairs.append((i, j))
    return _graph_from_truth(truth, pairs, rng, sigma_xy, sigma_theta, "auv-survey")


def random_training_graph(rng: np.random.Generator) -> PoseGraph2D:
    """A training graph of varied kind, size, noise and loop-closure probability."""
    sigma_theta = float(rng.uniform(0.02, 0.2))
    sigma_xy = float(rng.uniform(0.02, 0.1))
    loops = float(rng.uniform(0.2, 0.9))
    if rng.random() < 0.5:
        return manhattan_graph(rng, int(rng.integers(20, 80)), sigma_xy, sigma_theta, loops)
    return auv_survey_graph(rng, int(rng.integers(2, 6)), int(rng.integers(6, 16)), float(rng.uniform(1.0, 3.0)),
                            1.0, sigma_xy, sigma_theta, loops)


def with_rotation_noise(graph: PoseGraph2D, sigma: float, rng: np.random.Generator) -> PoseGraph2D:
    """A variant with extra N(0, sigma^2) noise on every relative rotation (as M3500a/b/c add to M3500),
    the information unchanged and the initial guess re-made by dead reckoning."""
    meas = np.array(graph.measurements, copy=True)
    meas[:, 2] = wrap_angle(meas[:, 2] + rng.normal(0.0, sigma, len(meas)))
    poses = dead_reckoning(graph.num_poses, graph.edges, meas, graph.poses[0])
    return PoseGraph2D(graph.ids, poses, graph.edges, meas, graph.information, source=f"{graph.source}+rot{sigma:g}")
