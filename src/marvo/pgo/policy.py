"""Running a trained agent on a graph: load the shipped (or a given) policy, roll it out in the
environment and keep the best rotations it visited.

The shipped policy is ``marvo/weights/pgo/policy.pt`` (trained by ``marvo train pgo``; its config and
training log lie beside it).
"""
from __future__ import annotations

import os
from pathlib import Path

import torch

from marvo.errors import MarvoError
from marvo.io.posegraph import PoseGraph2D
from marvo.io.progress import progress_bar
from marvo.pgo.env import PoseGraphEnv
from marvo.pgo.sac import RecurrentSAC

SHIPPED_POLICY = Path(__file__).resolve().parent.parent / "weights" / "pgo" / "policy.pt"


def load_policy(path: str | os.PathLike | None = None) -> tuple[RecurrentSAC, dict]:
    """The agent (encoder + actor loaded) and the policy file's metadata (mode, beta, conf)."""
    path = Path(path) if path is not None else Path(os.environ.get("MARVO_PGO_POLICY", SHIPPED_POLICY))
    if not path.exists():
        raise MarvoError(f"{path}: no PGO policy there; train one with `marvo train pgo --out DIR` and set "
                         "MARVO_PGO_POLICY=DIR/policy.pt, or use --method lm")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
        agent = RecurrentSAC(payload["action_dim"], payload["agent_conf"])
        agent.encoder.load_state_dict(payload["encoder"])
        agent.actor.load_state_dict(payload["actor"])
    except (KeyError, RuntimeError, EOFError) as e:
        raise MarvoError(f"{path}: not a policy written by `marvo train pgo` ({type(e).__name__}); retrain it")
    agent.eval()
    meta = {k: payload[k] for k in ("mode", "beta", "action_dim")}
    return agent, meta


def rl_refine_rotations(graph: PoseGraph2D, agent: RecurrentSAC | None = None, beta: float = 0.5,
                        mode: str = "select", steps: int | None = None, deterministic: bool = True) -> dict:
    """Roll the policy out on ``graph`` from its poses and return ``theta`` (N,) of the lowest OC_log
    visited, with ``oc_log_start``, ``oc_log_best`` and ``steps``.

    ``mode='select'`` needs a policy trained with edge selection; ``mode='cycle'`` runs RL-PGO's cycling
    rotation-only variant, with the policy's rotation gain as its single action.
    """
    if agent is None:
        agent, _ = load_policy()
    # one step per edge up to 500: on a 5000-edge graph that is about 8 s on one core
    steps = steps if steps is not None else min(graph.num_edges, 500)
    env = PoseGraphEnv(graph, beta=beta, max_steps=steps, mode=mode)
    obs, info = env.reset()
    hidden = None
    # disable=None: a bar on a terminal, silent in logs and tests
    with torch.no_grad(), progress_bar(total=steps, desc="rl refine", unit="step", disable=None, leave=False) as bar:
        for _ in range(steps):
            bar.update(1)
            action, hidden = agent.act(obs, hidden, deterministic)
            if mode == "cycle":
                action = action[-1:]  # the rotation gain of the edge-selecting action layout
            obs, _, terminated, truncated, info = env.step(action)
            if terminated or truncated:
                break
    return {"theta": env.best_theta, "oc_log_start": env.oc_start, "oc_log_best": env.best_oc, "steps": env.steps}
