"""The matcher's training step as a Lightning module, and the stream of on-the-fly pairs it learns from.

One step: ground truth from depth + pose (``supervision``), the model's forward with ground-truth range
given to PARA (the paper's protocol; ``marvo-nophys`` uses its own proxy since nothing supervises it),
then ``L = l_match * (L_coarse + L_fine) + l_photo * L_photo + l_phys * L_phys`` with every term logged.
"""
from __future__ import annotations

import math
from typing import Any, Iterator

import lightning as L
import numpy as np
import torch
from torch.utils.data import IterableDataset

from marvo.errors import MarvoError
from marvo.matching.losses import coarse_focal_loss, corrected_image, fine_l2_std_loss, photometric_loss, physics_loss
from marvo.matching.para_loftr import PARALoFTR
from marvo.matching.supervision import coarse_supervision, fine_supervision, warp_points

#: Loss weights and optimiser settings; ``marvo-nophys`` sets ``l_phys`` to 0, ``loftr`` has no PARA terms.
DEFAULT_TRAIN_CONF: dict[str, Any] = {
    "l_match": 1.0,
    "l_photo": 0.2,
    "l_phys": 0.5,
    "z_weight": 0.1,
    "lr": 1e-3,
    "weight_decay": 0.01,
    "warmup_steps": 200,
    "occlusion_rel_tol": 0.05,
    # fine-tuning stage: backbone layers kept frozen ("CNN partly frozen", Sec. 4.5)
    "frozen_in_finetune": ["backbone.conv1", "backbone.bn1", "backbone.layer1", "backbone.layer2"],
    # a backbone that starts from pretrained weights (the xfeat preset) keeps its layers down to 1/8 frozen
    # in every stage: the point of starting from XFeat is its features learnt on real images, which one
    # pair per step of planes and simulator at LR 1e-3 would overwrite (docs/matching.md)
    "frozen_pretrained": ["backbone.xfeat.skip1", "backbone.xfeat.block1", "backbone.xfeat.block2",
                          "backbone.xfeat.block3"],
    "finetune_lr_scale": 0.3,
    # PARA's fields learn from L_phys and L_photo alone: Gamma is formed from them detached (para.PARA)
    "physical_fields": False,
}

_PAIR_KEYS = ("image0", "image1", "depth0", "depth1", "range0", "range1", "beta0", "beta1", "B_inf", "K", "T_0to1")


def pair_to_batch(pairs: list[dict]) -> dict[str, torch.Tensor]:
    """Stack numpy pairs (``pairs`` module layout) into (B, C, H, W) / (B, ...) float tensors."""
    batch: dict[str, Any] = {}
    for key in _PAIR_KEYS:
        arr = np.stack([p[key] for p in pairs]).astype(np.float32)
        t = torch.from_numpy(arr)
        if key.startswith(("image", "beta")):
            t = t.permute(0, 3, 1, 2)
        elif key.startswith(("depth", "range")):
            t = t[:, None]
        elif key == "B_inf":
            t = t[:, :, None, None]
        batch[key] = t.contiguous()
    batch["water"] = [p["water"] for p in pairs]
    return batch


class PairStream(IterableDataset):
    """Endless pairs drawn from several sources with given weights (one RNG, so a seed fixes the stream)."""

    def __init__(self, sources: list, weights: list[float], seed: int = 0):
        self.sources, self.seed = sources, seed
        w = np.asarray(weights, float)
        self.weights = w / w.sum()

    def __iter__(self) -> Iterator[dict]:
        rng = np.random.default_rng([self.seed, 3])
        while True:
            yield self.sources[int(rng.choice(len(self.sources), p=self.weights))].sample()


class MatcherTraining(L.LightningModule):
    """Trains a ``PARALoFTR`` (``model_conf``) with the losses of Sec. 4.3 (``train_conf``)."""

    def __init__(self, model_conf: dict[str, Any], train_conf: dict[str, Any] | None = None, stage: str = "pretrain", max_steps: int = 1000):
        super().__init__()
        self.train_conf = {**DEFAULT_TRAIN_CONF, **(train_conf or {})}
        if model_conf.get("model") == "marvo-nophys":
            self.train_conf["l_phys"] = 0.0
        self.save_hyperparameters({"model_conf": model_conf, "train_conf": self.train_conf, "stage": stage, "max_steps": max_steps})
        self.model = PARALoFTR(model_conf)
        self.stage = stage
        self.max_steps = max_steps
        frozen = list(self.train_conf["frozen_in_finetune"]) if stage == "finetune" else []
        if model_conf.get("backbone_type") == "XFeat" and model_conf.get("xfeat", {}).get("pretrained", True):
            frozen += self.train_conf["frozen_pretrained"]
        for name, p in self.model.named_parameters():
            # the adapter stage trains PARA alone, on a matcher it leaves as it is
            outside_para = stage == "para" and not name.startswith("para.")
            if outside_para or any(name.startswith(prefix + ".") for prefix in frozen):
                p.requires_grad_(False)
        if self.model.para is not None:
            self.model.para.physical_fields = bool(self.train_conf["physical_fields"])
        elif stage == "para":
            raise MarvoError("--stage para trains PARA alone, and loftr has none; use --model marvo or marvo-nophys")
        elif self.train_conf["physical_fields"]:
            raise MarvoError("--physical-fields: loftr has no PARA fields; use --model marvo or marvo-nophys")

    def compute_losses(self, batch: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
        """All loss terms for one batch, and the model output."""
        tc, conf = self.train_conf, self.model.conf
        img0 = batch["image0"]
        B, _, H, W = img0.shape
        hw_c = (math.ceil(H / 8), math.ceil(W / 8))
        d0, d1 = batch["depth0"][:, 0], batch["depth1"][:, 0]
        K, T = batch["K"], batch["T_0to1"]
        spv = coarse_supervision(d0, d1, T, K, K, hw_c, hw_c, stride=conf["resolution"][0], rel_tol=tc["occlusion_rel_tol"])
        data = {"image0": img0, "image1": batch["image1"], **{k: spv[k] for k in ("spv_b_ids", "spv_i_ids", "spv_j_ids")}}
        use_gt_z = self.model.para is not None and tc["l_phys"] > 0
        if use_gt_z:
            data["z0"], data["z1"] = batch["range0"], batch["range1"]
        out = self.model(data)
        expec_f_gt = fine_supervision(spv["spv_w_pt0_i"], spv["spv_pt1_i"], out["b_ids"], out["i_ids"], out["j_ids"],
                                      stride_f=conf["resolution"][1], window=conf["fine_window_size"])
        losses = {"coarse": coarse_focal_loss(out["conf_matrix"], spv["conf_matrix_gt"]),
                  "fine": fine_l2_std_loss(out["expec_f"], expec_f_gt)}
        losses["match"] = losses["coarse"] + losses["fine"]
        total = tc["l_match"] * losses["match"]
        if self.model.para is not None:
            z0 = batch["range0"] if use_gt_z else torch.nn.functional.interpolate(out["para0"]["z"], size=(H, W), mode="bilinear")
            z1 = batch["range1"] if use_gt_z else torch.nn.functional.interpolate(out["para1"]["z"], size=(H, W), mode="bilinear")
            pc = self.model.para.conf
            corr0 = corrected_image(img0, out["para0"], z0, pc["physics"])
            corr1 = corrected_image(batch["image1"], out["para1"], z1, pc["physics"])
            pix = _pixel_grid(B, H, W, img0.device)
            v0, _ = warp_points(pix, d0, d1, T, K, K, tc["occlusion_rel_tol"])
            v1, _ = warp_points(pix, d1, d0, torch.linalg.inv(T), K, K, tc["occlusion_rel_tol"])
            losses["photo"] = photometric_loss(corr0, corr1, batch["depth0"], batch["depth1"], T, K,
                                               v0.view(B, 1, H, W), v1.view(B, 1, H, W))
            total = total + tc["l_photo"] * losses["photo"]
            phys = [physics_loss(out[f"para{s}"], batch[f"beta{s}"], batch["B_inf"], batch[f"range{s}"], tc["z_weight"],
                                 pc["beta_max"]) for s in (0, 1)]
            for key in ("phys", "beta", "b_inf", "z"):
                losses[key] = 0.5 * (phys[0][key] + phys[1][key])
            if tc["l_phys"] > 0:
                total = total + tc["l_phys"] * losses["phys"]
        losses["total"] = total
        out["num_gt"] = int(spv["conf_matrix_gt"].sum())
        return losses, out

    def training_step(self, batch, batch_idx):
        losses, out = self.compute_losses(batch)
        for k, v in losses.items():
            self.log(f"train/{k}", v.detach(), prog_bar=k in ("total", "coarse"), batch_size=batch["image0"].shape[0])
        self.log("train/num_gt", float(out["num_gt"]), batch_size=batch["image0"].shape[0])
        return losses["total"]

    def configure_optimizers(self):
        tc = self.train_conf
        lr = tc["lr"] * (tc["finetune_lr_scale"] if self.stage == "finetune" else 1.0)
        params = [p for p in self.model.parameters() if p.requires_grad]
        opt = torch.optim.AdamW(params, lr=lr, weight_decay=tc["weight_decay"])
        warm, total = tc["warmup_steps"], max(self.max_steps, tc["warmup_steps"] + 1)

        def schedule(step):  # linear warm-up, then cosine to 10 %
            if step < warm:
                return (step + 1) / warm
            return 0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * min(1.0, (step - warm) / (total - warm))))

        sched = torch.optim.lr_scheduler.LambdaLR(opt, schedule)
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}


def _pixel_grid(B: int, H: int, W: int, device) -> torch.Tensor:
    ys, xs = torch.meshgrid(torch.arange(H, device=device), torch.arange(W, device=device), indexing="ij")
    return torch.stack([xs, ys], -1).reshape(1, -1, 2).float().expand(B, -1, -1)
