"""``marvo demo``: the whole pipeline on a generated dive, with a report a newcomer can read (``eval.demo``).

Simulates the demo's survey dive, draws its contact sheet, runs the odometry with loop closures and
pose-graph optimisation, evaluates it against the ground truth and writes ``OUT/report.md``.
"""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path


def demo_command(out: str = "demo_out", seconds: float = 20.0, seed: int = 0) -> int:
    """CLI handler of ``marvo demo [--out DIR --seconds S --seed N]``."""
    from marvo.eval.demo import DEMO_OPTIONS, DEMO_RESOLUTION, DEMO_WATER, demo_report
    from marvo.eval.report import run_with_report
    from marvo.io.atomic import atomic_write_text
    from marvo.sim.contact_sheet import write_contact_sheet
    from marvo.sim.dive import synth_dive

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    seq_dir, run_dir = root / "dive", root / "run"
    timings = {}

    print(f"[1/3] simulating a {seconds:g} s lit survey dive in Jerlov {DEMO_WATER} water -> {seq_dir}")
    t0 = time.perf_counter()
    synth_dive(out=str(seq_dir), seconds=seconds, seed=seed, water=DEMO_WATER, trajectory="survey",
               resolution=DEMO_RESOLUTION, rate=10.0, camera="down", overwrite=True, **DEMO_OPTIONS)
    timings["simulate_s"] = time.perf_counter() - t0

    sheet = root / "contact_sheet.png"
    print(f"[2/3] contact sheet -> {sheet}")
    # a frame on the first leg, over the reef's boulders (the middle one falls in the turn)
    write_contact_sheet(str(seq_dir), str(sheet), frame=int(seconds * 10.0) // 4)

    print(f"[3/3] odometry (matcher, IMU, pressure, loop closures, pose-graph optimisation) -> {run_dir}")
    t0 = time.perf_counter()
    summary = run_with_report(str(seq_dir), str(run_dir))
    timings["odometry_s"] = time.perf_counter() - t0

    report = root / "report.md"
    atomic_write_text(report, demo_report(seconds, seed, summary, timings, sheet.name))
    print(f"report -> {report}")
    metrics = summary.get("metrics") or {}
    if metrics:
        print(json.dumps({k: metrics[k] for k in sorted(metrics) if not isinstance(metrics[k], (dict, list))}, indent=1))
    return 0
