"""``marvo bench vo``: the paper's Table 2 on generated dives, written to BENCHMARKS.md.

Methods: MARVO (default matcher, IMU, pressure, loop closures and PGO), MARVO with ``orb`` as the
matcher, and (full run only) MARVO without IMU and without pressure; frame-to-frame ORB VO; ORB-SLAM3 monocular (when pyorbslam3 is
installed; its vocabulary is built by ``marvo vocab`` from a separate training dive, since ORBvoc.txt
cannot be downloaded here). Every trajectory is scored after Sim(3) alignment, as in the paper; MARVO's
metric trajectories also after SE(3). Dives: ``--quick`` one 20 s survey in 3C water; otherwise 3 water
types x survey/transect/loop, 60 s each.
"""
from __future__ import annotations

import json as jsonlib
import logging
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from marvo.errors import MarvoError
from marvo.io.atomic import atomic_write_text, write_markdown_section

log = logging.getLogger("marvo.eval")

SECTION = "## Visual odometry"
# 7C frames from the simulator are currently blank backscatter at the survey altitude (std < 1/255), so
# the quick check uses 3C, whose frames carry texture; the full run keeps 7C and 9C.
QUICK_DIVES = [("survey", "3C", 20.0)]
FULL_DIVES = [(traj, water, 60.0) for water in ("3C", "7C", "9C") for traj in ("survey", "transect", "loop")]
RESOLUTION = (320, 240)
RATE_HZ = 10.0


def _synth(out: Path, seconds: float, seed: int, water: str, trajectory: str) -> Path:
    try:
        from marvo.sim.dive import synth_dive
    except ImportError as err:
        raise MarvoError(f"the dive simulator (marvo.sim.dive) is not available ({err}); it generates the benchmark dives") from err
    synth_dive(out=str(out), seconds=seconds, seed=seed, water=water, trajectory=trajectory, resolution=RESOLUTION,
               rate=RATE_HZ, camera="down", progress=False)
    return out


def _marvo_variants(quick: bool):
    """MARVO configurations; the sensor ablations only in the full run (each costs a run of the default matcher).

    The "orb instead of the learned matcher" row is left out while ``orb`` is the default (it would repeat
    the first row).
    """
    from marvo.odometry.pipeline import DEFAULT_MATCHER

    runs = [("MARVO", {})]
    if DEFAULT_MATCHER != "orb":
        runs.append(("MARVO orb matcher", {"matcher": "orb"}))
    if not quick:
        runs += [("MARVO no IMU", {"use_imu": False}), ("MARVO no pressure", {"use_pressure": False})]
    return runs


def run_dive_methods(seq: Path, work: Path, vocabulary: Path | None, quick: bool = False) -> list[dict]:
    """Every method on one dive: one row per method with its metrics and runtime."""
    from marvo.eval.orb_vo import run_orb_vo
    from marvo.eval.trajectory import evaluate_files
    from marvo.odometry.pipeline import run_sequence

    rows = []
    for name, kwargs in _marvo_variants(quick):
        out = work / name.replace(" ", "_")
        s = run_sequence(seq, out, progress=False, **kwargs)
        try:
            sim3 = evaluate_files(out / "trajectory.tum", seq, "sim3")
        except MarvoError as err:
            # one failed method must not sink the table: it shows as n/a with the reason logged
            log.warning("%s on %s: not evaluated: %s", name, seq, err)
            rows.append(_failed_row(name, s.get("real_time_factor"), s.get("matcher")))
            continue
        rows.append({"method": name, "ate_sim3_m": sim3["ate_sim3_m"], "ate_se3_m": sim3["ate_se3_m"],
                     "rpe_deg_per_m": sim3["rpe_rot_deg_per_m"], "drift_pct": sim3["drift_pct"],
                     "path_m": sim3["path_length_m"], "vertical_rmse_m": sim3["vertical_rmse_m"],
                     "rtf": s["real_time_factor"], "backend_p95_ms": s["backend_ms_p95"], "matcher": s["matcher"],
                     "loops": s.get("loops")})
    baselines = [("ORB VO (frame-to-frame)", lambda o: run_orb_vo(seq, o))]
    if vocabulary is not None:
        from marvo.eval.orbslam import run_orbslam3

        baselines.append(("ORB-SLAM3 mono", lambda o: run_orbslam3(seq, o, vocabulary)))
        baselines.append(("ORB-SLAM3 mono-inertial", lambda o: run_orbslam3(seq, o, vocabulary, inertial=True)))
    for name, fn in baselines:
        tum = work / (name.split()[0] + ("-inertial" if "inertial" in name else "") + ".tum")
        try:
            info = fn(tum)
            m = evaluate_files(tum, seq, "sim3")
        except MarvoError as err:
            log.warning("%s on %s: not evaluated: %s", name, seq, err)
            rows.append(_failed_row(name, None, "orb"))
            continue
        rows.append({"method": name, "ate_sim3_m": m["ate_sim3_m"], "ate_se3_m": None, "rpe_deg_per_m": m["rpe_rot_deg_per_m"],
                     "drift_pct": m["drift_pct"], "path_m": m["path_length_m"], "vertical_rmse_m": None,
                     "rtf": info["real_time_factor"], "backend_p95_ms": None, "matcher": "orb"})
    return rows


def _failed_row(name: str, rtf, matcher) -> dict:
    return {"method": name, "ate_sim3_m": None, "ate_se3_m": None, "rpe_deg_per_m": None, "drift_pct": None,
            "path_m": None, "vertical_rmse_m": None, "rtf": rtf, "backend_p95_ms": None, "matcher": matcher}


def _fmt(v, spec=".3f"):
    return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)


def markdown_section(results: list[dict], command: str, quick: bool) -> str:
    """The BENCHMARKS.md section: mean over dives per method, then every dive."""
    methods = list(dict.fromkeys(r["method"] for d in results for r in d["rows"]))
    lines = [SECTION, "", f"Measured by `{command}` on {platform.node() or 'this machine'} "
             f"({time.strftime('%Y-%m-%d')}), {len(results)} generated dive(s) at {RESOLUTION[0]}x{RESOLUTION[1]}, "
             f"{RATE_HZ:g} Hz camera, 200 Hz IMU, pressure. ATE after Sim(3) alignment (as the paper's Table 2); "
             "SE(3) ATE for the metric MARVO runs; RPE over 1 m segments; drift KITTI-style over 10-50 % of the path.",
             "", "| method | ATE Sim(3) (m) | ATE SE(3) (m) | RPE (deg/m) | drift (%) | real-time factor | back end p95 (ms) |",
             "|---|---|---|---|---|---|---|"]
    for m in methods:
        rows = [r for d in results for r in d["rows"] if r["method"] == m]

        def mean(key):
            vals = [r[key] for r in rows if r[key] is not None and np.isfinite(r[key])]
            return float(np.mean(vals)) if vals else None

        lines.append(f"| {m} | {_fmt(mean('ate_sim3_m'))} | {_fmt(mean('ate_se3_m'))} | {_fmt(mean('rpe_deg_per_m'))} | "
                     f"{_fmt(mean('drift_pct'), '.2f')} | {_fmt(mean('rtf'), '.2f')} | {_fmt(mean('backend_p95_ms'), '.1f')} |")
    lines += [""] + target_lines(results)
    lines += ["", "Per dive:", "", "| dive | path (m) | method | ATE Sim(3) | ATE SE(3) | vertical RMSE | drift % | loops |", "|---|---|---|---|---|---|---|---|"]
    for d in results:
        for r in d["rows"]:
            lines.append(f"| {d['dive']} | {_fmt(r['path_m'], '.1f')} | {r['method']} | {_fmt(r['ate_sim3_m'])} | "
                         f"{_fmt(r['ate_se3_m'])} | {_fmt(r['vertical_rmse_m'])} | {_fmt(r['drift_pct'], '.2f')} | "
                         f"{_fmt(r.get('loops'), 'd')} |")
    if quick:
        lines += ["", "(`--quick`: one short dive; the full run uses 9 dives of 60 s.)"]
    return "\n".join(lines) + "\n"


def target_lines(results: list[dict]) -> list[str]:
    """Issue 4's targets read off the rows: ATE % of path on 7C surveys, ratio to ORB-SLAM3, timings."""
    def row(d, method):
        return next((r for r in d["rows"] if r["method"] == method), None)

    out = []
    pct = [100 * r["ate_se3_m"] / r["path_m"] for d in results if "survey 7C" in d["dive"]
           for r in [row(d, "MARVO")] if r and r["ate_se3_m"] is not None and r["path_m"]]
    if pct:
        out.append(f"- SE(3) ATE of MARVO on 7C survey dives: {', '.join(f'{p:.2f}' for p in pct)} % of the path "
                   f"(target < 1 %): {'met' if max(pct) < 1 else 'MISSED'}.")
    for base in ("ORB-SLAM3 mono", "ORB-SLAM3 mono-inertial"):
        ratios = [a["ate_sim3_m"] / b["ate_sim3_m"] for d in results for a, b in [(row(d, "MARVO"), row(d, base))]
                  if a and b and a["ate_sim3_m"] is not None and b["ate_sim3_m"]]
        if ratios:
            out.append(f"- MARVO / {base} Sim(3) ATE: median {np.median(ratios):.2f}, worst {max(ratios):.2f} over "
                       f"{len(ratios)} dives" + (" (target <= 0.4)." if base == "ORB-SLAM3 mono" else "."))
    p95 = [r["backend_p95_ms"] for d in results for r in [row(d, "MARVO")] if r and r["backend_p95_ms"] is not None]
    rtf = [r["rtf"] for d in results for r in [row(d, "MARVO")] if r and r["rtf"] is not None]
    if p95:
        out.append(f"- back-end update p95 per dive: {min(p95):.1f}-{max(p95):.1f} ms (target <= 5 ms); real-time "
                   f"factor of the default pipeline {min(rtf):.2f}-{max(rtf):.2f} (target >= 1).")
    try:
        load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
        out.append(f"- load average (1, 5, 15 min) when the table was written: {load} on {os.cpu_count()} CPUs; "
                   "timings above that are upper bounds.")
    except OSError:
        pass
    return out


def bench_vo(quick=False, json=None, no_write=False, benchmarks_path: str | Path = "BENCHMARKS.md") -> int:
    """CLI handler of ``marvo bench vo [--quick] [--json F] [--no-write]``."""
    logging.basicConfig(level=logging.WARNING, format="marvo: %(levelname)s: %(message)s")
    dives = QUICK_DIVES if quick else FULL_DIVES
    results = []
    with tempfile.TemporaryDirectory(prefix="marvo_bench_vo_") as tmp:
        tmp = Path(tmp)
        vocabulary = None
        try:
            import pyorbslam3  # noqa: F401

            from marvo.eval.vocabulary import _frames_of, build_vocabulary, orb_descriptors, write_vocabulary

            train = _synth(tmp / "vocab_dive", 10.0 if quick else 60.0, 1000, "3C", "survey")
            desc, owners = orb_descriptors(_frames_of(train, 200))
            vocabulary = tmp / "ORBvoc.txt"
            write_vocabulary(vocabulary, build_vocabulary(desc, owners, 10, 3 if quick else 4), 10, 3 if quick else 4)
        except ImportError:
            log.warning("pyorbslam3 not installed: ORB-SLAM3 left out (pip install 'marvo[orbslam]')")
        for n, (traj, water, seconds) in enumerate(dives):
            name = f"{traj} {water} {seconds:g}s seed {n}"
            print(f"marvo bench vo: dive {n + 1}/{len(dives)}: {name}")
            seq = _synth(tmp / f"dive{n}", seconds, n, water, traj)
            results.append({"dive": name, "rows": run_dive_methods(seq, tmp / f"runs{n}", vocabulary, quick)})
    command = "marvo bench vo" + (" --quick" if quick else "")
    section = markdown_section(results, command, quick)
    print(section)
    if json:
        atomic_write_text(json, jsonlib.dumps(results, indent=2) + "\n")
    if not no_write:
        write_markdown_section(benchmarks_path, section)
    return 0
