"""Sequence replay buffer for the recurrent agent (our own; skrl is not a dependency of this project).

Stores whole episodes. All steps of an episode share one graph, so its node features and edge links are
stored once and only the per-step edge features, actions, rewards and terminal flags per step. Samples
are windows of ``seq_len`` consecutive steps (shorter episodes are padded and masked); the LSTMs start
each window from a zero state (no burn-in), which keeps windows independent.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass
class Episode:
    """One episode: ``nodes (N, Fn)``, ``edge_links (M, 2)``, ``edge_features (T + 1, M, Fe)`` (the
    observation before each step and after the last), ``actions (T, A)``, ``rewards (T,)``,
    ``terminated (T,)``."""

    nodes: np.ndarray
    edge_links: np.ndarray
    edge_features: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray

    @property
    def length(self) -> int:
        return int(len(self.actions))


class SequenceReplayBuffer:
    """FIFO of episodes, sampled as fixed-length windows."""

    def __init__(self, capacity_episodes: int = 2000):
        self.episodes: deque[Episode] = deque(maxlen=capacity_episodes)

    def __len__(self) -> int:
        return len(self.episodes)

    def add(self, episode: Episode) -> None:
        if episode.length == 0:
            return
        if episode.edge_features.shape[0] != episode.length + 1:
            raise ValueError("edge_features needs one observation more than there are actions")
        self.episodes.append(episode)

    def sample(self, batch_size: int, seq_len: int, rng: np.random.Generator) -> dict:
        """A batch of windows.

        Returns ``graphs``: list of B (nodes, edge_links, edge_features (L + 1, M, Fe)); ``actions [B x L x A]``,
        ``rewards [B x L]``, ``terminated [B x L]``, ``mask [B x L]`` (1 on real steps), numpy arrays.
        """
        picks = rng.integers(0, len(self.episodes), batch_size)
        act_dim = self.episodes[0].actions.shape[1]
        actions = np.zeros((batch_size, seq_len, act_dim), np.float32)
        rewards = np.zeros((batch_size, seq_len), np.float32)
        terminated = np.zeros((batch_size, seq_len), np.float32)
        mask = np.zeros((batch_size, seq_len), np.float32)
        graphs = []
        for b, k in enumerate(picks):
            ep = self.episodes[int(k)]
            start = int(rng.integers(0, max(ep.length - seq_len, 0) + 1))
            stop = min(start + seq_len, ep.length)
            n = stop - start
            feats = ep.edge_features[start:stop + 1]
            if n < seq_len:
                # padding repeats the last observation; the mask removes it from every loss
                feats = np.concatenate([feats, np.repeat(feats[-1:], seq_len - n, 0)])
            graphs.append((ep.nodes, ep.edge_links, feats))
            actions[b, :n] = ep.actions[start:stop]
            rewards[b, :n] = ep.rewards[start:stop]
            terminated[b, :n] = ep.terminated[start:stop]
            mask[b, :n] = 1.0
        return {"graphs": graphs, "actions": actions, "rewards": rewards, "terminated": terminated, "mask": mask}
