"""Named model presets (hloc-style ``confs``): ``tiny`` for tests and real time, ``small`` the shipped
size (about 2.1 M parameters at 320x240), ``full`` kornia's published LoFTR size at 640x480.

A preset is the full model configuration in kornia's LoFTR layout plus our keys: ``image_size`` (W, H)
the matcher resizes inputs to, ``para`` (PARA's widths and activation ranges) and the coarse-matching
training options. ``build_config(preset, model)`` returns a deep copy with PARA switched on or off.
"""
from __future__ import annotations

import copy
from typing import Any

from marvo.errors import MarvoError

MODELS = ("marvo", "marvo-nophys", "loftr")

#: PARA's widths and activation ranges (``marvo.matching.para.PARA``); every preset starts from these
PARA_DEFAULTS = {
    "hidden": 64,  # width of phi_sh
    # 1/m: beta_D(range) of Jerlov 7C reaches 18.7 1/m at 1 m range, 12.7 at the 99th percentile of 9C
    # draws; L_phys clips the rarer targets above (closer than ~1 m in the most turbid water)
    "beta_max": 20.0,
    "z_min": 0.2,  # metres; the depth proxy's range covers AUV camera ranges (1-10 m) with margin
    "z_max": 15.0,
    # Gamma relative to its geometric mean over the image, clamped to [gamma_min, gamma_max]: J_hat / I
    # explodes on dark pixels and goes negative where the predicted backscatter exceeds I; a zero Gamma
    # would erase those cells' features
    "gamma_min": 0.25,
    "gamma_max": 4.0,
    "gamma_eps": 1e-3,
    # "linear": Eq. 7/8 on the decoded image and Gamma relative (para.relative_gamma); "srgb-absolute":
    # Eq. 7/8 on sRGB values and Gamma clamped as it is, as the first shipped weights were trained
    "physics": "linear",
    # "absolute": the heads also see the image's own linear intensities, per cell and as whole-image
    # statistics, through layers with no normalisation; "normalised": they see phi_sh alone, whose batch
    # norms (with each image's or pair's own statistics) remove the image's overall colour and brightness,
    # which is what tells one water from another (docs/matching.md)
    "field_inputs": "absolute",
}


def _preset(initial: int, dims: list[int], nlayers: int, nhead: int, fine_layers: int, size, pad_min: int, para_hidden: int = 64) -> dict[str, Any]:
    return {
        "backbone_type": "ResNetFPN",
        "resolution": (8, 2),
        "fine_window_size": 5,
        "fine_concat_coarse_feat": True,
        "resnetfpn": {"initial_dim": initial, "block_dims": dims},
        "coarse": {
            "d_model": dims[2],
            "d_ffn": dims[2],
            "nhead": nhead,
            "layer_names": ["self", "cross"] * nlayers,
            "attention": "linear",
            "temp_bug_fix": True,
        },
        "match_coarse": {
            "thr": 0.2,
            "border_rm": 1,
            "match_type": "dual_softmax",
            "dsmax_temperature": 0.1,
            "skh_iters": 3,
            "skh_init_bin_score": 1.0,
            "skh_prefilter": True,
            "train_coarse_percent": 0.3,
            "train_pad_num_gt_min": pad_min,
        },
        "fine": {
            "d_model": dims[0],
            "d_ffn": dims[0],
            "nhead": nhead,
            "layer_names": ["self", "cross"] * fine_layers,
            "attention": "linear",
        },
        "image_size": size,
        "para": {**PARA_DEFAULTS, "hidden": para_hidden},
        "use_para": True,
    }


PRESETS: dict[str, dict[str, Any]] = {
    "tiny": _preset(16, [16, 32, 64], 1, 4, 1, (160, 120), 8, para_hidden=16),
    "small": _preset(32, [32, 64, 128], 3, 8, 1, (320, 240), 64, para_hidden=48),
    "full": _preset(128, [128, 196, 256], 4, 8, 1, (640, 480), 200),
    # XFeat's pretrained CNN (1/8 features, 64-d) under small's transformers (para_loftr.XFeatFPN)
    "xfeat": {**_preset(32, [32, 64, 128], 3, 8, 1, (320, 240), 64, para_hidden=48),
              "backbone_type": "XFeat", "xfeat": {"pretrained": True}},
}


def build_config(preset: str, model: str = "marvo", image_size: tuple[int, int] | None = None) -> dict[str, Any]:
    """The model configuration of ``preset`` for ``model`` (``loftr`` has no PARA)."""
    if preset not in PRESETS:
        raise MarvoError(f"unknown preset {preset!r}; use one of {', '.join(PRESETS)}")
    if model not in MODELS:
        raise MarvoError(f"unknown model {model!r}; use one of {', '.join(MODELS)}")
    conf = copy.deepcopy(PRESETS[preset])
    conf["use_para"] = model != "loftr"
    conf["preset"] = preset
    conf["model"] = model
    if image_size is not None:
        conf["image_size"] = tuple(image_size)
    return conf
