"""``marvo train matcher``: train ``marvo``, ``marvo-nophys`` or ``loftr`` on pairs made on the fly.

Pairs come from the planar-photograph source, the dive simulator (when ``marvo.sim.render`` is
installed) and any ``--rgbd`` folders rendered underwater. Lightning runs the loop: CPU here, DDP across
``--devices``/``--num-nodes`` and 16-bit mixed precision on GPUs. ``OUT/checkpoints/last.ckpt`` is written
every ``checkpoint_every`` steps and overwritten on resume (Lightning's default would write
``last-v1.ckpt`` beside it, and a second ``--resume`` would restart from the first part's state); at the end the model is exported to
``OUT/<model>-<preset>.pt`` with its config and ``OUT/metrics.csv`` training log.
"""
from __future__ import annotations

import os
from pathlib import Path

import torch

from marvo.errors import MarvoError
from marvo.matching.presets import MODELS, build_config

#: Default steps, batch size and checkpoint period per preset.
SCHEDULES = {
    "tiny": {"steps": 300, "batch_size": 2, "checkpoint_every": 50},
    "small": {"steps": 20000, "batch_size": 1, "checkpoint_every": 50},
    "full": {"steps": 200000, "batch_size": 4, "checkpoint_every": 1000},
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
        sources.append(SimPairSource(image_size, seed, reuse=SIM_PAIR_REUSE))
        weights.append(SIM_PAIR_WEIGHT)
    for folder in rgbd:
        sources.append(RGBDPairSource(folder, image_size, seed))
        weights.append(2.0 if stage == "finetune" else 0.5)
    return sources, weights


def merged_log(out: Path) -> Path:
    """``OUT/training_log.csv``: every part of the training log (one per resume) in order, one header."""
    parts = sorted(out.glob("metrics-part*.csv")) + [out / "metrics.csv"]
    rows, header = [], []
    import csv

    for part in parts:
        if part.is_file():
            with open(part, newline="") as f:
                reader = csv.DictReader(f)
                header += [h for h in (reader.fieldnames or []) if h not in header]
                rows += list(reader)
    from marvo.io.atomic import atomic_open

    with atomic_open(out / "training_log.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=header)
        writer.writeheader()
        writer.writerows(rows)
    return out / "training_log.csv"


def train_command(model="marvo", preset="small", out="runs/matcher", steps=None, resume=False, devices="auto",
                  num_nodes=1, stage="pretrain", init=None, rgbd=(), seed=0, batch_size=None, resolution=None) -> int:
    """CLI handler of ``marvo train matcher``."""
    import lightning as L
    from lightning.pytorch.callbacks import ModelCheckpoint, TQDMProgressBar
    from lightning.pytorch.loggers import CSVLogger
    from torch.utils.data import DataLoader

    from marvo.matching.training import MatcherTraining, PairStream, pair_to_batch
    from marvo.matching.weights import export_model, load_model

    if model not in MODELS:
        raise MarvoError(f"--model {model!r}: use one of {', '.join(MODELS)}")
    conf = build_config(preset, model, image_size=resolution)
    schedule = dict(SCHEDULES[preset])
    steps = int(steps or schedule["steps"])
    if steps <= 0:
        raise MarvoError(f"--steps {steps}: must be positive")
    out = Path(out)
    last = out / "checkpoints" / "last.ckpt"
    if resume and not last.is_file():
        raise MarvoError(f"{last}: nothing to resume; run without --resume first (same --out)")
    if stage == "finetune" and init is None and not resume:
        raise MarvoError("--stage finetune needs --init CHECKPOINT (a pretrained model) or --resume")

    module = MatcherTraining(conf, stage=stage, max_steps=steps)
    if init is not None and not resume:
        module.model.load_state_dict(load_model(init).state_dict())
    # a resumed run draws new pairs: the stream restarts with each part, so part k uses seed + k * stride
    # (without this a resume replayed the first pairs of the run)
    part = len(list(out.glob("metrics-part*.csv"))) + int((out / "metrics.csv").is_file()) if resume else 0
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
            TQDMProgressBar(refresh_rate=1),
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
                "batch_size": bs,
                # one pair per step: the running averages follow the last few pairs; normalise with the
                # pair's own statistics at run time, as in training (marvo.matching.learned)
                "bn_statistics": "batch" if bs == 1 else "running",
                "stream_seed": stream_seed,
                "sources": [type(s).__name__ for s in sources], "threads": torch.get_num_threads(),
                "train_conf": module.train_conf, "host_cpus": os.cpu_count()}
        path = export_model(module.model, out / f"{model}-{preset}.pt", meta, merged_log(out))
        print(f"exported {path}")
    return 0
