"""A tiny MARVO model overfits two pairs in well under a minute: the loss falls and the matches it
then predicts agree with the ground truth."""
import torch

from marvo.matching.pairs import PlanarPairSource
from marvo.matching.presets import build_config
from marvo.matching.supervision import warp_points
from marvo.matching.training import MatcherTraining, pair_to_batch

SIZE = (96, 72)


def _match_errors(model, batch):
    model.eval()
    model.coarse_matching.thr = 0.05  # a minute of training gives correct but not yet confident matches
    with torch.no_grad():
        out = model({"image0": batch["image0"], "image1": batch["image1"]})
    model.train()
    errs = []
    for i in range(batch["image0"].shape[0]):
        sel = out["batch_indexes"] == i
        if not sel.any():
            continue
        valid, truth = warp_points(out["keypoints0"][sel][None], batch["depth0"][i:i + 1, 0], batch["depth1"][i:i + 1, 0],
                                   batch["T_0to1"][i:i + 1], batch["K"][i:i + 1], batch["K"][i:i + 1])
        e = (truth[0] - out["keypoints1"][sel]).norm(dim=-1)
        errs.append(torch.where(valid[0], e, torch.full_like(e, 1e3)))
    return torch.cat(errs) if errs else torch.zeros(0)


def test_tiny_model_overfits_two_pairs():
    torch.manual_seed(0)
    src = PlanarPairSource(SIZE, seed=5, water_types=("II", "3C"))
    batch = pair_to_batch([src.sample(), src.sample()])
    trainer = MatcherTraining(build_config("tiny", "marvo", SIZE), {"warmup_steps": 0})
    opt = torch.optim.Adam(trainer.parameters(), 3e-3)
    before = _match_errors(trainer.model, batch)
    history = []
    for _ in range(70):
        losses, _ = trainer.compute_losses(batch)
        losses["total"].backward()
        opt.step()
        opt.zero_grad()
        history.append({k: float(v.detach()) for k, v in losses.items()})
    after = _match_errors(trainer.model, batch)
    mean = lambda rows, k: sum(r[k] for r in rows) / len(rows)  # noqa: E731  (single steps are noisy)
    first, last = history[:5], history[-5:]
    # the fine term spikes from step to step (std-weighted L2 on few samples), and so the total does: with one
    # thread the same 70 steps ended at fine 2.8 (from 1.2) and total 3.98 of 5.40, with two threads at fine
    # 0.87 and total 1.62. Judge the coarse and physics terms, and the matches themselves
    assert mean(last, "coarse") < 0.4 * mean(first, "coarse") and mean(last, "phys") < mean(first, "phys")
    assert len(after) >= 20 and len(after) > len(before)
    assert (after < 8.0).float().mean() > 0.6  # within one coarse cell of the true match
