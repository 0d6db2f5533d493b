"""The Physics-Aware Radiance Adapter (PARA, Sec. 4.2) between the CNN encoder and the transformer.

PARA predicts per-cell attenuation ``beta``, veiling light ``B_inf`` and a depth proxy ``z`` from the
coarse features and the image, inverts the simplified formation model (Eq. 7) and turns the result into
the scalar correction mask Gamma (Eq. 8) that re-weights the features: ``F~ = LN(Gamma * F)`` (Eq. 10).
J_hat and Gamma come from ``marvo.physics.formation`` so that training and physics share one model.

Eq. 7 and Eq. 8 work in linear light, where the fields are defined (``B_inf`` is linear radiance,
``beta`` the transmission's exponent): the sRGB input is decoded before the inversion. Gamma is bounded
relative to its own geometric mean over the image (``relative_gamma``): the norm of Eq. 10 divides any
global scale out, so only Gamma's spatial variation acts, and an absolute bound would flatten it wherever
the whole image is far (turbid water, where Gamma from the true fields is 4-70 everywhere).

With ``field_inputs: absolute`` the heads also see the image's linear intensities through layers with no
normalisation (per cell, and as whole-image statistics): phi_sh's batch norms take each image's overall
colour and brightness away, and with them what tells one water from another.
"""
from __future__ import annotations

import math
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from marvo.matching.presets import PARA_DEFAULTS
from marvo.physics.formation import gamma_mask, invert_formation
from marvo.physics.sensor import srgb_to_linear


def relative_gamma(gamma: torch.Tensor, lo: float, hi: float, eps: float) -> torch.Tensor:
    """Gamma ``(B, 1, h, w)`` divided by its geometric mean over each image and clamped to ``[lo, hi]``.

    Values under ``eps`` (a predicted backscatter above the observed intensity makes Eq. 8 negative) are
    read as ``eps`` first, so they end at the lower bound: a cell's features are damped, never erased."""
    g = gamma.clamp(min=eps)
    scale = torch.exp(torch.log(g).mean(dim=(2, 3), keepdim=True))
    return (g / scale).clamp(lo, hi)


#: per-channel statistics of the linear image that PARA's heads see with ``field_inputs: absolute``
ABSOLUTE_STATS = ("mean", "std", "log mean", "10th percentile", "90th percentile")


def absolute_statistics(linear: torch.Tensor) -> torch.Tensor:
    """``(B, 3 * len(ABSOLUTE_STATS))``: each channel's mean, std, mean log and 10th/90th percentiles of a
    linear image ``(B, 3, h, w)``, over the image alone (what no batch norm may take away: the water's colour)."""
    flat = linear.flatten(2)
    q = torch.quantile(flat, torch.tensor([0.1, 0.9], dtype=flat.dtype, device=flat.device), dim=2)  # (2, B, 3)
    stats = [flat.mean(2), flat.std(2), torch.log(flat + 1e-3).mean(2), q[0], q[1]]
    return torch.cat(stats, dim=1)


def bound_gamma(gamma: torch.Tensor, conf: dict[str, Any]) -> torch.Tensor:
    """Eq. 8's raw Gamma ``(B, 1, h, w)`` bounded as a PARA with ``conf`` bounds it (``conf["physics"]``).
    Bounded both ways: Gamma = 0 (J_hat < 0 where predicted backscatter exceeds I) would zero the cell's
    features and make it unmatchable; early in training that is most of the image."""
    if conf["physics"] == "linear":
        return relative_gamma(gamma, conf["gamma_min"], conf["gamma_max"], conf["gamma_eps"])
    return gamma.clamp(conf["gamma_min"], conf["gamma_max"])


class PARA(nn.Module):
    """Physics-Aware Radiance Adapter.

    ``forward(feat, image, z_gt=None)``:
        feat:  (B, C, h, w) encoder features at 1/8 resolution
        image: (B, 3, H, W) sRGB-encoded RGB in [0, 1] (decoded to linear light for Eq. 7 and Eq. 8)
        z_gt:  (B, 1, h, w) ground-truth range in metres (training, as in the paper), or None (test time:
               PARA uses its own proxy)
    returns a dict:
        feat:   (B, C, h, w) F~ = LN(Gamma * F)
        beta:   (B, 3, h, w) in (0, beta_max) 1/m
        B_inf:  (B, 3, h, w) in (0, 1), linear
        z:      (B, 1, h, w) the predicted depth proxy in (z_min, z_max) metres
        gamma:  (B, 1, h, w) the correction mask relative to its geometric mean, in [gamma_min, gamma_max]
        image_c:(B, 3, h, w) the image in linear light, area-averaged to the feature grid
    """

    default_conf: dict[str, Any] = PARA_DEFAULTS
    #: training only (``marvo train matcher --physical-fields``): Gamma is formed from detached fields, so the
    #: matching loss cannot bend beta, B_inf and z away from the physics; no effect at run time
    physical_fields: bool = False

    def __init__(self, feat_dim: int, conf: dict[str, Any] | None = None):
        super().__init__()
        self.conf = {**self.default_conf, **(conf or {})}
        hidden = self.conf["hidden"]
        self.image_norm = nn.BatchNorm2d(3)
        self.shared = nn.Sequential(
            nn.Conv2d(feat_dim + 3, hidden, 3, padding=1, bias=False),
            nn.BatchNorm2d(hidden),
            nn.ReLU(inplace=True),
            nn.Conv2d(hidden, hidden, 3, padding=1, bias=False),
            nn.BatchNorm2d(hidden),
            nn.ReLU(inplace=True),
        )
        self.beta_head = nn.Conv2d(hidden, 3, 1)
        self.b_inf_head = nn.Conv2d(hidden, 3, 1)
        self.z_head = nn.Conv2d(hidden, 1, 1)
        if self.conf["field_inputs"] not in ("absolute", "normalised"):
            raise ValueError(f"PARA field_inputs {self.conf['field_inputs']!r}: use absolute or normalised")
        if self.conf["field_inputs"] == "absolute":
            # The batch norms of phi_sh (and of the backbone) normalise each image, or each pair, with its own
            # statistics, so phi_sh cannot tell a green 9C image from a blue clear one: the shipped heads gave
            # the same beta and B_inf for both (docs/matching.md). These two paths carry the absolute linear
            # intensities, with no normalisation, into the heads' logits: per cell (I and log I) and per
            # image (ABSOLUTE_STATS per channel). Zero at start, so weights without them behave as before.
            self.cell_fields = nn.Conv2d(6, 7, 1)
            self.image_fields = nn.Sequential(nn.Linear(3 * len(ABSOLUTE_STATS), hidden), nn.ReLU(inplace=True),
                                              nn.Linear(hidden, 7))
            for layer in (self.cell_fields, self.image_fields[2]):
                nn.init.zeros_(layer.weight)
                nn.init.zeros_(layer.bias)
        # LN over (C, h, w) of each image: a per-cell LayerNorm over channels alone would divide the scalar
        # Gamma(x) back out of every cell and leave PARA a no-op (see docs/matching.md).
        self.feature_norm = nn.GroupNorm(1, feat_dim)
        if self.conf["physics"] not in ("linear", "srgb-absolute"):
            raise ValueError(f"PARA physics {self.conf['physics']!r}: use linear or srgb-absolute")
        # Start close to plain LoFTR: a small beta makes J_hat ~ I and Gamma ~ 1, and the norm's gain
        # matches the backbone's raw feature scale (std ~2 at init) so the dual-softmax starts as sharp
        # as LoFTR's; with gain 1 and Gamma spread over [0.25, 4], the first runs learned coarse matching
        # markedly slower than LoFTR (docs/matching.md).
        nn.init.constant_(self.beta_head.bias, math.log(0.12 / (self.conf["beta_max"] - 0.12)))  # beta 0.12 1/m
        if self.conf["physics"] == "linear":
            # B_inf 0.1 at first, below most linear intensities: sigmoid(0) = 0.5 exceeds nearly every
            # linear pixel, so Eq. 7 went negative everywhere, Gamma sat at its floor and no gradient passed
            nn.init.constant_(self.b_inf_head.bias, math.log(0.1 / 0.9))
        nn.init.constant_(self.feature_norm.weight, 2.0)

    def predict_fields(self, feat: torch.Tensor, image: torch.Tensor) -> dict[str, torch.Tensor]:
        """beta, B_inf and z on the feature grid, with activations that keep them physical."""
        c = self.conf
        image_c = F.interpolate(image, size=feat.shape[2:], mode="bilinear", align_corners=False, antialias=True)
        shared = self.shared(torch.cat([feat, self.image_norm(image_c)], dim=1))
        logits = torch.cat([self.beta_head(shared), self.b_inf_head(shared), self.z_head(shared)], dim=1)
        linear_c = None
        if c["physics"] == "linear" or c["field_inputs"] == "absolute":
            # area-averaged in linear light, as a sensor's larger pixel integrates
            linear_c = F.interpolate(srgb_to_linear(image), size=feat.shape[2:], mode="area")
        if c["field_inputs"] == "absolute":
            log_c = torch.log(linear_c + 1e-3)
            logits = logits + self.cell_fields(torch.cat([linear_c, log_c], dim=1))
            logits = logits + self.image_fields(absolute_statistics(linear_c))[:, :, None, None]
        if c["physics"] == "linear":
            image_c = linear_c
        beta = c["beta_max"] * torch.sigmoid(logits[:, 0:3])
        b_inf = torch.sigmoid(logits[:, 3:6])
        z = c["z_min"] + (c["z_max"] - c["z_min"]) * torch.sigmoid(logits[:, 6:7])
        return {"beta": beta, "B_inf": b_inf, "z": z, "image_c": image_c}

    def forward(self, feat: torch.Tensor, image: torch.Tensor, z_gt: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        out = self.predict_fields(feat, image)
        z_used = out["z"] if z_gt is None else z_gt
        beta, b_inf = out["beta"], out["B_inf"]
        if self.physical_fields:  # the matcher's gradient stops here: only L_phys and L_photo train the fields
            beta, b_inf, z_used = beta.detach(), b_inf.detach(), z_used.detach()
        j_hat = invert_formation(out["image_c"], z_used, beta, b_inf)
        gamma = bound_gamma(gamma_mask(out["image_c"], j_hat, eps=self.conf["gamma_eps"]), self.conf)
        out.update({"gamma": gamma, "feat": self.feature_norm(gamma * feat)})
        return out
