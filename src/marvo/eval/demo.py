"""The demo's dive and its report (``marvo demo``, ``commands.demo``): the whole pipeline on a generated dive.

Steps: simulate a short lawnmower survey in turbid coastal water, lit by the vehicle's lamps over a reef
(camera, depth, water fields, IMU, pressure, ground truth), draw a contact sheet of the data, run the visual-inertial-barometric odometry
with pose-graph optimisation, evaluate it against the ground truth, and write ``OUT/report.md``.
The demo renders at 320x240 so it finishes in a few minutes on a laptop CPU; ``marvo synth dive`` and
``marvo run`` take any resolution.
"""
from __future__ import annotations

import json

DEMO_WATER = "7C"
DEMO_RESOLUTION = (320, 240)
#: how the demo's vehicle flies and lights its survey (``synth_dive`` options, as ``marvo synth dive`` flags
#: ``--altitude 1.5 --lights pair --daylight 0.2 --snow 100 --seabed reef``): 1.5 m over a rock reef with its own
#: lamp pair, a fifth of the daylight reaching it and marine snow, the lamp rows of docs/simulator.md's realism
#: table; under daylight alone at 3 m the 7C frames were a flat olive field (local contrast p50 2.9 against
#: 5.0 with the lamps)
DEMO_OPTIONS = {"altitude": 1.5, "lights": "pair", "daylight": 0.2, "snow": 100.0, "seabed": "reef"}


def demo_report(seconds: float, seed: int, summary: dict, timings: dict, sheet: str) -> str:
    """``OUT/report.md`` of a demo run: the dive, the timings (``simulate_s``, ``odometry_s``), the contact
    sheet ``sheet`` (a file name beside the report), the metrics and the run summary."""
    metrics = summary.get("metrics") or {}
    lines = [
        "# MARVO demo report",
        "",
        f"Generated survey dive: {seconds:g} s, seed {seed}, Jerlov {DEMO_WATER} water, "
        f"{DEMO_RESOLUTION[0]}x{DEMO_RESOLUTION[1]} camera at 10 Hz, IMU 200 Hz, pressure; "
        f"{DEMO_OPTIONS['altitude']:g} m over a {DEMO_OPTIONS['seabed']} seabed under the vehicle's lamp "
        f"{DEMO_OPTIONS['lights']}, {DEMO_OPTIONS['daylight']:g} of the daylight, marine snow.",
        f"Front end: {summary.get('matcher') or 'n/a'}. Simulation took {timings['simulate_s']:.1f} s, "
        f"odometry {timings['odometry_s']:.1f} s.",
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
