"""Recurrent Soft Actor-Critic (Haarnoja et al. 2018) over GNN-encoded pose graphs.

Twin critics with target copies (Polyak averaging), a tanh-squashed Gaussian actor, automatic entropy
tuning (target entropy = -action_dim), LSTM history in the actor and in each critic. The GNN encoder is
trained through the critic loss; the actor sees its output detached (as in SAC-AE), and the target
critics use a target copy of the encoder.
"""
from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from marvo.pgo.gnn import PoseGraphEncoder, batch_observations

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


class RecurrentActor(nn.Module):
    """LSTM over states -> tanh-Gaussian action."""

    def __init__(self, state_dim: int, action_dim: int, hidden: int):
        super().__init__()
        self.lstm = nn.LSTM(state_dim, hidden, batch_first=True)
        self.head = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 2 * action_dim))

    def forward(self, states: torch.Tensor, hidden=None, deterministic: bool = False):
        """states [B x T x S] -> actions [B x T x A] in (-1, 1), log_prob [B x T], new hidden."""
        out, hidden = self.lstm(states, hidden)
        mean, log_std = self.head(out).chunk(2, -1)
        log_std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
        pre = mean if deterministic else mean + log_std.exp() * torch.randn_like(mean)
        action = torch.tanh(pre)
        # log-density of the squashed Gaussian, with the numerically stable tanh Jacobian
        normal_lp = (-0.5 * ((pre - mean) / log_std.exp()) ** 2 - log_std - 0.5 * np.log(2 * np.pi)).sum(-1)
        jac = (2 * (np.log(2.0) - pre - nn.functional.softplus(-2 * pre))).sum(-1)
        return action, normal_lp - jac, hidden


class RecurrentCritic(nn.Module):
    """LSTM over states, then Q from [history, action]."""

    def __init__(self, state_dim: int, action_dim: int, hidden: int):
        super().__init__()
        self.lstm = nn.LSTM(state_dim, hidden, batch_first=True)
        self.head = nn.Sequential(nn.Linear(hidden + action_dim, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def history(self, states: torch.Tensor) -> torch.Tensor:
        return self.lstm(states)[0]

    def q(self, history: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([history, actions], -1)).squeeze(-1)


class RecurrentSAC(nn.Module):
    """The agent: encoder, actor, twin critics, targets, entropy temperature and their optimisers."""

    default_conf = {"hidden": 64, "gamma": 0.95, "tau": 0.01, "lr": 3e-4, "init_alpha": 0.2,
                    "encoder": {}}

    def __init__(self, action_dim: int, conf: dict | None = None):
        super().__init__()
        self.conf = {**self.default_conf, **(conf or {})}
        c = self.conf
        self.action_dim = action_dim
        self.encoder = PoseGraphEncoder(c["encoder"])
        s = self.encoder.state_dim
        self.actor = RecurrentActor(s, action_dim, c["hidden"])
        self.critics = nn.ModuleList(RecurrentCritic(s, action_dim, c["hidden"]) for _ in range(2))
        self.target_encoder = copy.deepcopy(self.encoder).requires_grad_(False)
        self.target_critics = copy.deepcopy(self.critics).requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.tensor(float(np.log(c["init_alpha"]))))
        self.target_entropy = -float(action_dim)
        self.critic_opt = torch.optim.Adam(list(self.encoder.parameters()) + list(self.critics.parameters()), lr=c["lr"])
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=c["lr"])
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=c["lr"])

    @torch.no_grad()
    def act(self, observation, hidden=None, deterministic: bool = False):
        """One step: a gymnasium GraphInstance -> (action (A,) numpy, new LSTM hidden)."""
        data = batch_observations([observation.nodes], [observation.edges], [observation.edge_links])
        state = self.encoder(data)["state"].unsqueeze(1)
        action, _, hidden = self.actor(state, hidden, deterministic)
        return action[0, 0].numpy(), hidden

    def _encode_windows(self, encoder, graphs) -> torch.Tensor:
        """B windows of L + 1 observations -> states [B x (L + 1) x S]."""
        nodes, edges, links = [], [], []
        for n, l, feats in graphs:
            for f in feats:
                nodes.append(n), edges.append(f), links.append(l)
        states = encoder(batch_observations(nodes, edges, links))["state"]
        return states.view(len(graphs), -1, states.shape[-1])

    def update(self, batch: dict) -> dict:
        """One gradient step of critics, actor and temperature on a replay batch; returns the losses."""
        c = self.conf
        actions = torch.as_tensor(batch["actions"])
        rewards = torch.as_tensor(batch["rewards"])
        term = torch.as_tensor(batch["terminated"])
        mask = torch.as_tensor(batch["mask"])
        denom = mask.sum().clamp_min(1.0)
        alpha = self.log_alpha.exp().detach()

        states = self._encode_windows(self.encoder, batch["graphs"])  # [B, L+1, S]
        with torch.no_grad():
            target_states = self._encode_windows(self.target_encoder, batch["graphs"])
            next_actions, next_lp, _ = self.actor(states.detach())
            q_next = torch.min(*[tc.q(tc.history(target_states), next_actions) for tc in self.target_critics])
            soft_next = q_next[:, 1:] - alpha * next_lp[:, 1:]
            target = rewards + c["gamma"] * (1.0 - term) * soft_next
        critic_loss = 0.0
        for critic in self.critics:
            q = critic.q(critic.history(states)[:, :-1], actions)
            critic_loss = critic_loss + (((q - target) ** 2) * mask).sum() / denom
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()

        detached = states.detach()[:, :-1]
        new_actions, log_prob, _ = self.actor(detached)
        histories = [cr.history(detached).detach() for cr in self.critics]
        q_new = torch.min(*[cr.q(h, new_actions) for cr, h in zip(self.critics, histories)])
        actor_loss = (((alpha * log_prob - q_new)) * mask).sum() / denom
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()

        alpha_loss = -((self.log_alpha * (log_prob.detach() + self.target_entropy)) * mask).sum() / denom
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()

        with torch.no_grad():
            for online, target in ((self.encoder, self.target_encoder), (self.critics, self.target_critics)):
                for p, tp in zip(online.parameters(), target.parameters()):
                    tp.mul_(1.0 - c["tau"]).add_(c["tau"] * p)
        return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item(), "alpha_loss": alpha_loss.item(),
                "alpha": alpha.item(), "entropy": (-(log_prob.detach() * mask).sum() / denom).item()}
