"""The pose-graph refinement environment (gymnasium id ``marvo/PoseGraphSE2-v0``).

State: the current SE(2) poses of one graph. Observation: a ``gymnasium.spaces.Graph`` whose edge
features are the residuals of every edge (``EDGE_FEATURES`` lists them) and whose node features are
``NODE_FEATURES``. Reward: the decrease of OC_log, divided by the episode's initial OC_log so that
graphs of any size give rewards of the same scale. An episode ends when OC_log falls below ``1e-3`` of
its start (terminated) or after ``max_steps`` steps (truncated).

Two action modes:
- ``select`` (MARVO, the paper's Sec. 6.3): action ``(r, g_x, g_y, g_theta)`` in [-1, 1]^4. ``r`` picks
  an edge by rank of its OC_log term (-1 the worst, +1 the best); the other three are gains in [0, 1]
  (``(g + 1) / 2``) and the edge's moved pose gets the retraction ``X <- X Exp(-g * e)`` with ``e`` the
  edge residual, so a gain of 1 closes that edge. The moved pose is j of edge (i, j), or i when j is
  pose 0 (pose 0 is the gauge and never moves).
- ``cycle`` (RL-PGO's released code): edges are visited in order, the action is one rotation gain and
  only the angle of the moved pose changes.
OC_log depends on the angles only; the translation part of the retraction changes the translation
features, and translations are re-solved by linear least squares when the agent is done.
"""
from __future__ import annotations

from typing import Callable

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from marvo.io.posegraph import PoseGraph2D
from marvo.pgo.se2 import compose, edge_residuals, exp_map, log_map, between, log_weights, orientation_terms

EDGE_FEATURES = ("sin_rot_residual", "cos_rot_residual_minus_1", "rot_residual", "trans_residual_x",
                 "trans_residual_y", "log_weight", "is_loop_closure", "term_share")
NODE_FEATURES = ("bias", "degree_over_10")
CONVERGED_FRACTION = 1e-3


class PoseGraphEnv(gym.Env):
    """Refine the rotations of an SE(2) pose graph one edge retraction at a time."""

    metadata = {"render_modes": []}

    def __init__(self, graphs: PoseGraph2D | Callable[[np.random.Generator], PoseGraph2D] | None = None,
                 beta: float = 0.5, max_steps: int = 50, mode: str = "select"):
        if mode not in ("select", "cycle"):
            raise ValueError(f"mode {mode!r}: use 'select' or 'cycle'")
        if graphs is None:
            from marvo.pgo.generate import random_training_graph

            graphs = random_training_graph
        self.graphs = graphs
        self.beta = float(beta)
        self.max_steps = int(max_steps)
        self.mode = mode
        self.observation_space = spaces.Graph(
            node_space=spaces.Box(-np.inf, np.inf, (len(NODE_FEATURES),), np.float32),
            edge_space=spaces.Box(-np.inf, np.inf, (len(EDGE_FEATURES),), np.float32))
        self.action_space = spaces.Box(-1.0, 1.0, (4 if mode == "select" else 1,), np.float32)
        self.graph: PoseGraph2D | None = None

    # -- episode --
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        graph = options.get("graph") if options else None
        if graph is None:
            graph = self.graphs if isinstance(self.graphs, PoseGraph2D) else self.graphs(self.np_random)
        self.graph = graph
        self.poses = np.array(graph.poses, float, copy=True)
        self.weights = log_weights(graph.measurements, self.beta)
        self.is_loop = (np.abs(graph.edges[:, 0] - graph.edges[:, 1]) != 1).astype(np.float32)
        degree = np.bincount(graph.edges.reshape(-1), minlength=graph.num_poses)
        self.node_features = np.stack([np.ones(graph.num_poses), degree / 10.0], 1).astype(np.float32)
        norms = np.linalg.norm(graph.measurements[:, :2], axis=1)
        self.t_scale = float(max(norms.mean(), 1e-9))
        self.steps = 0
        self.oc = self._oc()
        self.oc_start = max(self.oc, 1e-12)
        self.best_oc, self.best_theta = self.oc, self.poses[:, 2].copy()
        return self._observation(), self._info()

    def step(self, action):
        a = np.clip(np.asarray(action, float).reshape(-1), -1.0, 1.0)
        g = self.graph
        terms = self.weights * orientation_terms(self.poses[:, 2], g.edges, g.measurements[:, 2])
        if self.mode == "select":
            rank = int(round((a[0] + 1.0) / 2.0 * (g.num_edges - 1)))
            k = int(np.argsort(-terms, kind="stable")[rank])
            gains = (a[1:4] + 1.0) / 2.0
        else:
            k = self.steps % g.num_edges
            gains = np.array([0.0, 0.0, (a[0] + 1.0) / 2.0])
        self.poses = self._retract_edge(k, gains)
        self.steps += 1
        oc_new = self._oc()
        reward = (self.oc - oc_new) / self.oc_start
        self.oc = oc_new
        if oc_new < self.best_oc:
            self.best_oc, self.best_theta = oc_new, self.poses[:, 2].copy()
        terminated = oc_new < CONVERGED_FRACTION * self.oc_start
        truncated = self.steps >= self.max_steps
        return self._observation(), float(reward), bool(terminated), bool(truncated), self._info()

    # -- internals --
    def _retract_edge(self, k: int, gains: np.ndarray) -> np.ndarray:
        g = self.graph
        i, j = int(g.edges[k, 0]), int(g.edges[k, 1])
        z = g.measurements[k]
        if j != 0:
            moved, e = j, log_map(between(z, between(self.poses[i], self.poses[j])))
        else:
            # the reversed edge (j -> i) measures Z^-1; its residual is the one pose i must cancel
            moved, e = i, log_map(compose(z, between(self.poses[j], self.poses[i])))
        out = self.poses.copy()
        out[moved] = compose(out[moved], exp_map(-gains * e))
        return out

    def _oc(self) -> float:
        g = self.graph
        return float(np.sqrt(np.sum(self.weights * orientation_terms(self.poses[:, 2], g.edges, g.measurements[:, 2]))))

    def _observation(self) -> spaces.GraphInstance:
        g = self.graph
        e = edge_residuals(self.poses, g.edges, g.measurements)
        terms = self.weights * orientation_terms(self.poses[:, 2], g.edges, g.measurements[:, 2])
        share = terms / max(terms.sum(), 1e-12) * g.num_edges
        feats = np.stack([np.sin(e[:, 2]), np.cos(e[:, 2]) - 1.0, e[:, 2], e[:, 0] / self.t_scale,
                          e[:, 1] / self.t_scale, self.weights, self.is_loop, share], 1).astype(np.float32)
        return spaces.GraphInstance(nodes=self.node_features, edges=feats, edge_links=g.edges)

    def _info(self) -> dict:
        return {"oc_log": self.oc, "oc_log_start": self.oc_start, "steps": self.steps}


gym.register(id="marvo/PoseGraphSE2-v0", entry_point="marvo.pgo.env:PoseGraphEnv")
