"""GNN encoder, replay buffer and recurrent SAC."""
import numpy as np
import torch

from marvo.pgo.env import PoseGraphEnv
from marvo.pgo.gnn import PoseGraphEncoder, batch_observations
from marvo.pgo.replay import SequenceReplayBuffer
from marvo.pgo.sac import RecurrentSAC
from marvo.pgo.train import run_episode


def test_encoder_shapes_and_edge_order_invariance():
    torch.manual_seed(0)
    enc = PoseGraphEncoder()
    rng = np.random.default_rng(0)
    nodes = rng.normal(size=(5, 2)).astype(np.float32)
    links = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [0, 4]])
    edges = rng.normal(size=(5, 8)).astype(np.float32)
    out = enc(batch_observations([nodes, nodes[:3]], [edges, edges[:2]], [links, links[:2]]))
    assert out["state"].shape == (2, enc.state_dim) and out["edge_embeddings"].shape == (7, 32)
    perm = rng.permutation(5)
    out_p = enc(batch_observations([nodes], [edges[perm]], [links[perm]]))
    torch.testing.assert_close(out_p["state"][0], out["state"][0])


def _buffer(env, agent, n=3):
    rng = np.random.default_rng(0)
    buf = SequenceReplayBuffer()
    for _ in range(n):
        buf.add(run_episode(env, agent, rng, random_actions=True))
    return buf, rng


def test_replay_windows_are_padded_and_masked():
    env = PoseGraphEnv(max_steps=5)
    agent = RecurrentSAC(4, {"hidden": 8, "encoder": {"hidden": 8}})
    buf, rng = _buffer(env, agent)
    batch = buf.sample(4, 8, rng)
    lengths = {ep.length for ep in buf.episodes}
    assert batch["actions"].shape == (4, 8, 4) and set(batch["mask"].sum(1).astype(int)) <= lengths
    # masked steps hold no action
    assert np.all(batch["actions"][batch["mask"] == 0] == 0)
    assert all(g[2].shape[0] == 9 for g in batch["graphs"])


def test_tiny_agent_training_step_has_finite_losses_and_moves_targets_slowly():
    torch.manual_seed(0)
    env = PoseGraphEnv(max_steps=6)
    agent = RecurrentSAC(4, {"hidden": 16, "encoder": {"hidden": 8}})
    buf, rng = _buffer(env, agent)
    target_before = [p.clone() for p in agent.target_critics.parameters()]
    online_before = [p.clone() for p in agent.critics.parameters()]
    losses = agent.update(buf.sample(2, 4, rng))
    assert all(np.isfinite(v) for v in losses.values())
    moved_online = sum((p - q).abs().sum().item() for p, q in zip(agent.critics.parameters(), online_before))
    moved_target = sum((p - q).abs().sum().item() for p, q in zip(agent.target_critics.parameters(), target_before))
    assert 0 < moved_target < moved_online
    obs, _ = env.reset(seed=0)
    action, hidden = agent.act(obs)
    assert action.shape == (4,) and np.all(np.abs(action) <= 1) and hidden[0].shape == (1, 1, 16)
