"""``marvo train matcher``: train ``marvo``, ``marvo-nophys`` or ``loftr`` on pairs made on the fly.

Pairs come from the planar-photograph source, the dive simulator (when ``marvo.sim.render`` is
installed) and any ``--rgbd`` folders rendered underwater. Lightning runs the loop: CPU here, DDP across
``--devices``/``--num-nodes`` and 16-bit mixed precision on GPUs. ``OUT/checkpoints/last.ckpt`` is written
every ``checkpoint_every`` steps and overwritten on resume (Lightning's default would write
``last-v1.ckpt`` beside it, and a second ``--resume`` would restart from the first part's state); at the end the model is exported to
``OUT/<model>-<preset>.pt`` with its config and ``OUT/metrics.csv`` training log.
"""
from __future__ import annotations

import io
import os
import shutil
import sys
from pathlib import Path

import torch

from marvo.errors import MarvoError
from marvo.matching.presets import MODELS, build_config

#: Default steps, batch size and checkpoint period per preset.
SCHEDULES = {
    "tiny": {"steps": 300, "batch_size": 2, "checkpoint_every": 50},
    "small": {"steps": 20000, "batch_size": 1, "checkpoint_every": 50},
    "full": {"steps": 200000, "batch_size": 4, "checkpoint_every": 1000},
    "xfeat": {"steps": 20000, "batch_size": 1, "checkpoint_every": 50},
}
#: Pair streams with these seeds feed training; the benchmark draws from seeds at and above this.
HELD_OUT_SEED = 1_000_000


#: a resumed run's pair stream: seed + this x the number of earlier parts of the run
RESUME_SEED_STRIDE = 1009
#: share of simulator pairs in the stream relative to planar ones
SIM_PAIR_WEIGHT = 1.0
#: each rendered simulator pair is served this many times, alternately as (0, 1) and (1, 0): a render
#: costs ~0.75 s on this CPU (scene and pose sampling dominate), a small-preset step at 160x120 ~0.3 s
SIM_PAIR_REUSE = 4


def build_sources(image_size, seed: int, rgbd: list[str], stage: str):
    """The pair sources and their weights: synthetic first; real RGB-D weighs more when fine-tuning.

    Simulator pairs cost ~0.75 s each on this CPU (planar ones 0.02 s), so each is served
    ``SIM_PAIR_REUSE`` times, swapped every other time.
    """
    from marvo.matching.pairs import PlanarPairSource, RGBDPairSource
    from marvo.matching.sim_pairs import SimPairSource

    if seed >= HELD_OUT_SEED:
        raise MarvoError(f"--seed {seed}: seeds from {HELD_OUT_SEED} on are the benchmark's held-out split; use a smaller seed")
    sources, weights = [PlanarPairSource(image_size, seed)], [1.0]
    if SIM_PAIR_WEIGHT > 0:
        from marvo.sim.scene import SEABEDS

        # every seabed `marvo synth dive --seabed` draws, in turn by scene seed (sand, gravel, reef, mud, seagrass,
        # pipeline, wreck and the mixed one); the benchmark's held-out pairs keep the mixed seabed
        sources.append(SimPairSource(image_size, seed, reuse=SIM_PAIR_REUSE, seabeds=tuple(SEABEDS)))
        weights.append(SIM_PAIR_WEIGHT)
    for folder in rgbd:
        sources.append(RGBDPairSource(folder, image_size, seed))
        weights.append(2.0 if stage == "finetune" else 0.5)
    return sources, weights


def init_heads(model, source) -> list[str]:
    """Load ``source``'s weights into ``model``. Where PARA's physics or head ranges differ between the two
    (weights trained before Eq. 7/8 moved to linear light), PARA's beta, B_inf and z heads keep their fresh
    initialisation: the old heads' outputs mean other quantities there. Returns the heads kept fresh."""
    fresh = {k: v.clone() for k, v in model.state_dict().items()}
    result = model.load_state_dict(source.state_dict(), strict=False)
    # PARA's absolute-intensity paths (field_inputs: absolute) are the only layers the source may lack:
    # they start at zero, so the model starts as the source's
    extra = ("para.cell_fields.", "para.image_fields.")
    if result.unexpected_keys or any(not k.startswith(extra) for k in result.missing_keys):
        bad = (result.unexpected_keys + [k for k in result.missing_keys if not k.startswith(extra)])[0]
        raise MarvoError(f"--init weights do not fit --model/--preset (first mismatch: {bad}); pass weights of the same model and preset")
    heads = tuple(h + "." for h in fresh_heads(model, source))
    if heads:
        model.load_state_dict({**model.state_dict(), **{k: v for k, v in fresh.items() if k.startswith(heads)}})
    return [h.rstrip(".") for h in heads]


def fresh_heads(model, source) -> list[str]:
    """PARA's heads that ``init_heads`` keeps fresh when ``model`` starts from ``source``'s weights."""
    if model.para is None or source.para is None:
        return []
    keys = ("physics", "beta_max", "z_min", "z_max")
    if all(model.para.conf[k] == source.para.conf[k] for k in keys):
        return []
    return ["para.beta_head", "para.b_inf_head", "para.z_head"]


def merged_log(out: Path, stage: str = "pretrain", before: Path | None = None) -> Path:
    """``OUT/training_log.csv``: every part of the training log (one per resume) in order, one header, and
    a ``stage`` column (``stage`` for rows that do not name theirs). ``before``, the log of the weights a
    fine-tuning run started from (``<init>.log.csv``), goes first; each stage numbers its steps from 0."""
    import csv

    from marvo.io.atomic import atomic_open

    header, rows = [], []
    parts = ([before] if before is not None and before.is_file() else []) + sorted(out.glob("metrics-part*.csv"))
    for part in parts + [out / "metrics.csv"]:
        if part.is_file():
            with open(part, newline="") as f:
                reader = csv.DictReader(f)
                header += [h for h in (reader.fieldnames or []) if h not in header]
                own = stage if part != before else "pretrain"
                rows += [{**r, "stage": r.get("stage") or own} for r in reader]
    header += [] if "stage" in header else ["stage"]
    with atomic_open(out / "training_log.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=header)
        writer.writeheader()
        writer.writerows(rows)
    return out / "training_log.csv"


#: format tag of the compact training state (``OUT/<model>-<preset>.state.pt``)
STATE_FORMAT = "marvo-train-state/1"


def write_state(ckpt_path: str | Path, dest: str | Path, log_csv: str | Path | None = None, meta: dict | None = None) -> Path:
    """Lightning's ``last.ckpt`` compacted so that a run can resume on a fresh machine from a committed file:
    weights in fp16, the optimiser's moments in bfloat16 (fp16 would flush Adam's second moments, often
    under 1e-8, to zero and blow the next steps up), the training log (zlib-compressed) and ``meta`` (seed,
    stage, init) inside. About 6 bytes per parameter: 12.5 MB for the small preset."""
    import zlib

    from marvo.io.atomic import atomic_write_bytes

    ckpt = _cast_floats(torch.load(Path(ckpt_path), map_location="cpu", weights_only=False), torch.float16, torch.bfloat16)
    log = Path(log_csv).read_bytes() if log_csv is not None and Path(log_csv).is_file() else b""
    payload = {"format": STATE_FORMAT, "lightning": ckpt, "log_csv_zlib": zlib.compress(log, 9), "meta": dict(meta or {})}
    buf = io.BytesIO()
    torch.save(payload, buf)
    atomic_write_bytes(Path(dest), buf.getvalue())
    Path(dest).chmod(0o644)
    return Path(dest)


def _cast_floats(ckpt: dict, weights: torch.dtype, moments: torch.dtype) -> dict:
    """A Lightning checkpoint with its model weights cast to ``weights`` and the optimiser's per-parameter
    tensors (AdamW's moments; scalar step counters stay) to ``moments``, in place."""
    ckpt["state_dict"] = {k: v.to(weights) if v.is_floating_point() else v for k, v in ckpt["state_dict"].items()}
    for opt in ckpt.get("optimizer_states", []):
        for st in opt.get("state", {}).values():
            for k, v in list(st.items()):
                if torch.is_tensor(v) and v.is_floating_point() and v.numel() > 1:
                    st[k] = v.to(moments)
    return ckpt


def read_state(path: str | Path, out: Path, model: str, preset: str) -> dict:
    """Unpack a compact training state into ``OUT/checkpoints/last.ckpt`` (fp32 again) and its log into
    ``OUT/metrics-part000.csv``, so that the run resumes as if it had been trained there. Returns its meta.
    A missing, truncated or foreign file, or one for another model or preset, gives a one-line error."""
    import zlib

    from marvo.io.atomic import atomic_write_bytes

    path = Path(path)
    if not path.is_file():
        raise MarvoError(f"{path}: no such training state; pass OUT/<model>-<preset>.state.pt of a run")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
        ok = isinstance(payload, dict) and payload.get("format") == STATE_FORMAT
    except Exception as e:  # torch raises many types for a corrupt file
        raise MarvoError(f"{path}: cannot read training state ({type(e).__name__}); the file is truncated or corrupt")
    if not ok:
        raise MarvoError(f"{path}: not a MARVO training state ({STATE_FORMAT}); write one with `marvo train matcher`")
    ckpt = payload["lightning"]
    conf = ckpt.get("hyper_parameters", {}).get("model_conf", {})
    if (conf.get("model"), conf.get("preset")) != (model, preset):
        raise MarvoError(f"{path}: a training state of {conf.get('model')} {conf.get('preset')}; pass "
                         f"--model {conf.get('model')} --preset {conf.get('preset')}")
    buf = io.BytesIO()
    torch.save(_cast_floats(ckpt, torch.float32, torch.float32), buf)
    atomic_write_bytes(out / "checkpoints" / "last.ckpt", buf.getvalue())
    log = zlib.decompress(payload.get("log_csv_zlib", zlib.compress(b"")))
    if log:
        atomic_write_bytes(out / "metrics-part000.csv", log)
    return dict(payload.get("meta", {}))


def train_command(model="marvo", preset="small", out="runs/matcher", steps=None, resume=False, devices="auto",
                  num_nodes=1, stage="pretrain", init=None, rgbd=(), seed=0, batch_size=None, resolution=None,
                  resume_from=None, physical_fields=False) -> int:
    """CLI handler of ``marvo train matcher``."""
    import lightning as L
    from lightning.pytorch.callbacks import ModelCheckpoint, TQDMProgressBar
    from lightning.pytorch.loggers import CSVLogger
    from torch.utils.data import DataLoader

    from marvo.matching.training import MatcherTraining, PairStream, pair_to_batch
    from marvo.matching.weights import export_model, load_model

    if model not in MODELS:
        raise MarvoError(f"--model {model!r}: use one of {', '.join(MODELS)}")
    out = Path(out)
    state_meta: dict = {}
    if resume_from is not None:
        if resume:
            raise MarvoError("--resume and --resume-from: give one (--resume-from unpacks a state into --out, then resumes)")
        if (out / "checkpoints" / "last.ckpt").is_file():
            raise MarvoError(f"{out}: already holds a run; resume it with --resume or pass another --out")
        state_meta = read_state(resume_from, out, model, preset)
        # the state's run goes on as it was: same pair-stream seed, stage, origin and training size
        seed, stage = state_meta.get("seed", seed), state_meta.get("stage", stage)
        resolution = tuple(state_meta["image_size"]) if state_meta.get("image_size") else resolution
        resume = True
    conf = build_config(preset, model, image_size=resolution)
    schedule = dict(SCHEDULES[preset])
    steps = int(steps or schedule["steps"])
    if steps <= 0:
        raise MarvoError(f"--steps {steps}: must be positive")
    last = out / "checkpoints" / "last.ckpt"
    if resume and not last.is_file():
        raise MarvoError(f"{last}: nothing to resume; run without --resume first (same --out)")
    if stage in ("finetune", "para") and init is None and not resume:
        raise MarvoError(f"--stage {stage} needs --init CHECKPOINT (a pretrained model) or --resume")

    if resume:  # a resumed run keeps how its fields train, whether or not the flag is given again
        hparams = torch.load(last, map_location="cpu", weights_only=False).get("hyper_parameters", {})
        physical_fields = physical_fields or bool(hparams.get("train_conf", {}).get("physical_fields", False))
    module = MatcherTraining(conf, {"physical_fields": bool(physical_fields)}, stage=stage, max_steps=steps)
    init_meta = state_meta.get("init")
    # a new run loads --init; a --resume that names its --init again only records it
    if init is not None and (not resume or init_meta is None):
        source = load_model(init)
        init_meta = {"file": Path(init).name, "steps": getattr(source, "meta", {}).get("steps"),
                     "fresh_heads": fresh_heads(module.model, source)}
    if init is not None and not resume:
        init_heads(module.model, source)
        if Path(init).with_suffix(".log.csv").is_file():  # the merged log starts with the earlier stage's
            out.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(Path(init).with_suffix(".log.csv"), out / "init.log.csv")
    # a resumed run draws new pairs: the stream restarts with each part, so part k uses seed + k * stride
    # (without this a resume replayed the first pairs of the run)
    part = len(list(out.glob("metrics-part*.csv"))) + int((out / "metrics.csv").is_file()) if resume else 0
    if state_meta.get("stream_seed") is not None:  # the state's log is one file for all its parts
        part = (int(state_meta["stream_seed"]) - seed) // RESUME_SEED_STRIDE + 1
    stream_seed = seed + RESUME_SEED_STRIDE * part
    sources, weights = build_sources(conf["image_size"], stream_seed, list(rgbd), stage)
    bs = int(batch_size or schedule["batch_size"])
    loader = DataLoader(PairStream(sources, weights, stream_seed), batch_size=bs, collate_fn=pair_to_batch, num_workers=0)
    on_gpu = torch.cuda.is_available()
    multi = (devices not in ("auto", "1", 1) and on_gpu) or num_nodes > 1
    trainer = L.Trainer(
        max_steps=steps,
        accelerator="auto",
        devices=devices,
        num_nodes=num_nodes,
        strategy="ddp" if multi else "auto",
        precision="16-mixed" if on_gpu else "32-true",
        logger=CSVLogger(str(out), name="", version=""),
        callbacks=[
            ModelCheckpoint(dirpath=str(out / "checkpoints"), every_n_train_steps=schedule["checkpoint_every"],
                            save_last=True, save_top_k=0, enable_version_counter=False),
            # every step on a terminal; in a log file one line per checkpoint period
            TQDMProgressBar(refresh_rate=1 if sys.stderr.isatty() else schedule["checkpoint_every"]),
        ],
        log_every_n_steps=1,
        enable_model_summary=False,
        gradient_clip_val=1.0,
        deterministic=False,
    )
    if resume and (out / "metrics.csv").is_file():
        # Lightning's CSV logger starts metrics.csv afresh: keep the earlier part of the log beside it
        # (``part`` counted the earlier metrics-part files plus this metrics.csv)
        (out / "metrics.csv").rename(out / f"metrics-part{part - 1:03d}.csv")
    trainer.fit(module, loader, ckpt_path=str(last) if resume else None)
    if trainer.is_global_zero:
        meta = {"model": model, "preset": preset, "steps": int(trainer.global_step), "stage": stage, "seed": seed,
                "init": init_meta,
                "batch_size": bs,
                # one pair per step: the running averages follow the last few pairs; normalise with the
                # pair's own statistics at run time, as in training (marvo.matching.learned)
                "bn_statistics": "batch" if bs == 1 else "running",
                "stream_seed": stream_seed,
                "sources": [type(s).__name__ for s in sources], "threads": torch.get_num_threads(),
                "train_conf": module.train_conf, "host_cpus": os.cpu_count()}
        log = merged_log(out, stage, out / "init.log.csv")
        path = export_model(module.model, out / f"{model}-{preset}.pt", meta, log)
        trainer.save_checkpoint(str(last))  # the final step, whatever the checkpoint period
        state = write_state(last, out / f"{model}-{preset}.state.pt", log,
                            {**{k: meta[k] for k in ("model", "preset", "seed", "stage", "stream_seed", "init")},
                             "image_size": list(conf["image_size"])})
        print(f"exported {path}; training state (for --resume-from on another machine) {state}")
    return 0
