"""``marvo demo``: the whole pipeline on a generated dive, with a report a newcomer can read.

Steps: simulate a short lawnmower survey in turbid coastal water (camera, depth, water fields, IMU,
pressure, ground truth), draw a contact sheet of the data, run the visual-inertial-barometric odometry
with pose-graph optimisation, evaluate it against the ground truth, and write ``OUT/report.md``.
The demo renders at 320x240 so it finishes in a few minutes on a laptop CPU; ``marvo synth dive`` and
``marvo run`` take any resolution.
"""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path

from marvo.io.atomic import atomic_write_text

DEMO_WATER = "7C"
DEMO_RESOLUTION = (320, 240)

log = logging.getLogger("marvo.demo")


def run_demo(out: str = "demo_out", seconds: float = 20.0, seed: int = 0) -> int:
    from marvo.eval.report import run_with_report
    from marvo.sim.contact_sheet import write_contact_sheet
    from marvo.sim.dive import synth_dive

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    seq_dir, run_dir = root / "dive", root / "run"
    timings = {}

    print(f"[1/3] simulating a {seconds:g} s survey dive in Jerlov {DEMO_WATER} water -> {seq_dir}")
    t0 = time.perf_counter()
    synth_dive(out=str(seq_dir), seconds=seconds, seed=seed, water=DEMO_WATER, trajectory="survey",
               resolution=DEMO_RESOLUTION, rate=10.0, camera="down", overwrite=True)
    timings["simulate_s"] = time.perf_counter() - t0

    sheet = root / "contact_sheet.png"
    print(f"[2/3] contact sheet -> {sheet}")
    write_contact_sheet(str(seq_dir), str(sheet))

    print(f"[3/3] odometry (matcher, IMU, pressure, loop closures, pose-graph optimisation) -> {run_dir}")
    t0 = time.perf_counter()
    summary = run_with_report(str(seq_dir), str(run_dir))
    timings["odometry_s"] = time.perf_counter() - t0

    report = root / "report.md"
    atomic_write_text(report, _report(seconds, seed, summary, timings, sheet.name))
    print(f"report -> {report}")
    metrics = summary.get("metrics") or {}
    if metrics:
        print(json.dumps({k: metrics[k] for k in sorted(metrics) if not isinstance(metrics[k], (dict, list))}, indent=1))
    return 0


def _report(seconds: float, seed: int, summary: dict, timings: dict, sheet: str) -> str:
    metrics = summary.get("metrics") or {}
    lines = [
        "# MARVO demo report",
        "",
        f"Generated survey dive: {seconds:g} s, seed {seed}, Jerlov {DEMO_WATER} water, "
        f"{DEMO_RESOLUTION[0]}x{DEMO_RESOLUTION[1]} camera at 10 Hz, IMU 200 Hz, pressure.",
        f"Simulation took {timings['simulate_s']:.1f} s, odometry {timings['odometry_s']:.1f} s.",
        "",
        f"![contact sheet]({sheet})",
        "",
        "## Odometry against ground truth",
        "",
        "| metric | value |",
        "|---|---|",
    ]
    for key in sorted(metrics):
        val = metrics[key]
        if isinstance(val, float):
            lines.append(f"| {key} | {val:.4g} |")
        elif isinstance(val, (int, str)):
            lines.append(f"| {key} | {val} |")
    lines += ["", "## Run summary", "", "```", json.dumps({k: v for k, v in summary.items() if k != "metrics"},
                                                        indent=1, default=str), "```", ""]
    lines.append("Outputs: `run/trajectory.tum`, `run/keyframes.tum`, `run/pose_graph.g2o`, `run/log.jsonl`, "
                 "`run/metrics.json` and the plots in `run/`.")
    return "\n".join(lines) + "\n"
