"""`marvo train pgo`: checkpoints, resume, the policy file."""
import csv

import pytest
import torch

from marvo.errors import MarvoError
from marvo.pgo.policy import load_policy
from marvo.pgo.train import train

TINY = {"episode_steps": 5, "warmup_steps": 10, "batch_size": 2, "seq_len": 4, "checkpoint_every": 10,
        "agent": {"hidden": 8, "encoder": {"hidden": 8}}}


def test_train_checkpoints_and_resumes(tmp_path):
    first = train(tmp_path, steps=20, conf=TINY, progress=False)
    # whole episodes of at most 5 steps: training stops at the first episode end at or past 20
    assert 20 <= first["step"] < 25 and (tmp_path / "checkpoint.pt").exists()
    rows = list(csv.DictReader(open(tmp_path / "train_log.csv")))
    assert int(rows[-1]["step"]) == first["step"] and all(abs(float(r["critic_loss"])) < 1e6 for r in rows[-2:])
    resumed = train(tmp_path, steps=30, resume=True, conf=TINY, progress=False)
    assert 30 <= resumed["step"] < 35
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert ckpt["step"] == resumed["step"] and len(ckpt["log"]) > len(rows)
    agent, meta = load_policy(tmp_path / "policy.pt")
    assert meta == {"mode": "select", "beta": 0.5, "action_dim": 4}


def test_resume_needs_a_checkpoint_and_the_same_beta(tmp_path):
    with pytest.raises(MarvoError, match="no checkpoint"):
        train(tmp_path, steps=10, resume=True, conf=TINY, progress=False)
    train(tmp_path, steps=10, conf=TINY, progress=False)
    with pytest.raises(MarvoError, match="same --beta"):
        train(tmp_path, steps=20, beta=0.0, resume=True, conf=TINY, progress=False)
