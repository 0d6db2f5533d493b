"""Model files: export a trained model (weights + config + training log) and load it back, offline.

A weights file is a ``torch.save`` dict ``{"format": 1, "conf": model_conf, "state_dict": fp16 tensors,
"meta": {...}}``; ``<name>.json`` beside it repeats the config and meta for people, and
``<name>.log.csv`` is the training log. Shipped files live in ``marvo/weights/matcher/``.

``conf["image_size"]`` is the size the model was trained at; ``meta["working_size"]`` (optional) the
size the matcher resizes inputs to when it runs, chosen on the validation split, and
``meta["bn_statistics"]`` (``"batch"`` or ``"running"``) which statistics its batch norms use at run
time (``python -m marvo.commands.weights FILE --working-size WxH --bn-statistics batch`` sets them).
"""
from __future__ import annotations

import io
import json
import shutil
from pathlib import Path
from typing import Any

import torch

from marvo.errors import MarvoError
from marvo.io.atomic import atomic_write_bytes, atomic_write_text
from marvo.matching.para_loftr import PARALoFTR

SHIPPED_DIR = Path(__file__).resolve().parent.parent / "weights" / "matcher"
FORMAT = 1


def shipped_path(model: str, preset: str = "small") -> Path:
    """Where the package keeps the weights of ``model`` at ``preset``."""
    return SHIPPED_DIR / f"{model}-{preset}.pt"


def export_model(model: PARALoFTR, path: str | Path, meta: dict[str, Any], log_csv: str | Path | None = None) -> Path:
    """Write ``model`` to ``path`` (fp16 weights: half the size, inference unaffected), its json and log."""
    path = Path(path)
    state = {k: (v.half() if v.is_floating_point() else v) for k, v in model.state_dict().items()}
    buf = io.BytesIO()
    torch.save({"format": FORMAT, "conf": model.conf, "state_dict": state, "meta": meta}, buf)
    atomic_write_bytes(path, buf.getvalue())
    atomic_write_text(path.with_suffix(".json"), json.dumps({"conf": model.conf, "meta": meta}, indent=1, default=str) + "\n")
    if log_csv is not None and Path(log_csv).is_file():
        shutil.copyfile(log_csv, path.with_suffix(".log.csv"))
    for p in (path, path.with_suffix(".json")):
        p.chmod(0o644)  # shipped package data: readable by every user
    return path


def _model_from_lightning(ckpt: dict, path: Path) -> PARALoFTR:
    try:
        conf = ckpt["hyper_parameters"]["model_conf"]
        state = {k[len("model."):]: v for k, v in ckpt["state_dict"].items() if k.startswith("model.")}
    except (KeyError, TypeError):
        raise MarvoError(f"{path}: not a MARVO training checkpoint (no model_conf/state_dict); pass a file "
                         "written by `marvo train matcher`")
    return _build(conf, state, path)


def _build(conf: dict, state: dict, path: Path) -> PARALoFTR:
    if conf.get("use_para") and "physics" not in conf.get("para", {}):
        # written before PARA's physics became linear: those weights learnt Eq. 7/8 on sRGB values
        conf = {**conf, "para": {**conf["para"], "physics": "srgb-absolute"}}
    if conf.get("use_para") and "field_inputs" not in conf.get("para", {}):
        # written before the heads saw the image's absolute intensities (para.PARA's field_inputs)
        conf = {**conf, "para": {**conf["para"], "field_inputs": "normalised"}}
    try:
        model = PARALoFTR(conf)
        model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()})
    except (RuntimeError, KeyError, TypeError, ValueError) as e:
        first = str(e).strip().splitlines()[0][:160]
        raise MarvoError(f"{path}: checkpoint does not fit this version's model ({first}); retrain or reinstall the weights")
    return model.eval()


def load_model(path: str | Path) -> PARALoFTR:
    """A ``PARALoFTR`` in eval mode from an exported weights file or a Lightning checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise MarvoError(f"{path}: weights file missing; train it with `marvo train matcher` or reinstall marvo")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # torch raises many types for a corrupt file
        raise MarvoError(f"{path}: cannot read weights ({type(e).__name__}); the file is corrupt, re-download or retrain")
    if isinstance(ckpt, dict) and "pytorch-lightning_version" in ckpt:
        return _model_from_lightning(ckpt, path)
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT or "conf" not in ckpt:
        raise MarvoError(f"{path}: not a MARVO weights file (format {FORMAT}); export it with `marvo train matcher`")
    model = _build(ckpt["conf"], ckpt["state_dict"], path)
    model.meta = dict(ckpt.get("meta", {}))
    return model


def load_meta(path: str | Path) -> dict[str, Any]:
    """The ``meta`` dict of an exported weights file (steps, model, preset...)."""
    return torch.load(Path(path), map_location="cpu", weights_only=False).get("meta", {})


def export_checkpoint(ckpt_path: str | Path, dest: str | Path, log_csv: str | Path | None = None) -> Path:
    """Export a Lightning training checkpoint (e.g. ``OUT/checkpoints/last.ckpt`` of a run still going)."""
    ckpt_path = Path(ckpt_path)
    if not ckpt_path.is_file():
        raise MarvoError(f"{ckpt_path}: no such checkpoint; pass OUT/checkpoints/last.ckpt of a training run")
    ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    model = _model_from_lightning(ckpt, ckpt_path)
    hp = ckpt.get("hyper_parameters", {})
    conf = hp.get("model_conf", {})
    meta = {"model": conf.get("model"), "preset": conf.get("preset"), "steps": int(ckpt.get("global_step", 0)),
            "stage": hp.get("stage"), "train_conf": hp.get("train_conf"), "from": ckpt_path.name}
    return export_model(model, dest, meta, log_csv)


def set_working_size(path: str | Path, size: tuple[int, int] | None, bn_statistics: str | None = None) -> Path:
    """Record in the weights file ``path`` (and its json) the size it runs at (``None`` goes back to the
    training size) and, if given, its batch norms' run-time statistics (``"batch"`` or ``"running"``).
    The file is rewritten atomically; the weights are untouched."""
    path = Path(path)
    model = load_model(path)  # one-line errors for a missing, corrupt or foreign file
    if not hasattr(model, "meta"):  # a Lightning checkpoint: rewriting it would drop the optimiser state
        raise MarvoError(f"{path}: a training checkpoint; export it first (marvo.matching.weights.export_checkpoint)")
    meta = dict(model.meta)
    if size is None:
        meta.pop("working_size", None)
    else:
        W, H = (int(v) for v in size)
        if W < 32 or H < 32 or W % 8 or H % 8:
            raise MarvoError(f"--working-size {W}x{H}: both sides must be multiples of 8 and at least 32")
        meta["working_size"] = [W, H]
    if bn_statistics is not None:
        if bn_statistics not in ("batch", "running"):
            raise MarvoError(f"--bn-statistics {bn_statistics!r}: use batch or running")
        meta["bn_statistics"] = bn_statistics
    # fp16 -> fp32 on load and back on export is exact, and the log beside the file is left as it is
    return export_model(model, path, meta)
