"""``marvo bench vo``: the paper's Table 2 on generated dives, for BENCHMARKS.md (## Visual odometry).

Methods: MARVO (IMU, pressure, loop closures and PGO) with each front end of ``FRONT_ENDS``, each row
named by its front end ("MARVO (orb)", "MARVO (marvo)"), and (full run only) the default front end without
IMU and without pressure; frame-to-frame ORB VO; ORB-SLAM3 monocular and mono-inertial (when pyorbslam3
is installed; its vocabulary is built by ``marvo vocab`` from a separate training dive, since ORBvoc.txt
cannot be downloaded here). Every trajectory is scored after Sim(3) alignment, as in the paper; MARVO's
metric trajectories also after SE(3). Dives (``QUICK_DIVES``, ``FULL_DIVES``): 3 water types x
survey/transect/loop at 320x240, a 7C survey, 9C survey and 9C transect at the simulator's default
640x480, a 7C survey recorded through JPEG at quality 50, and (full run) a lit 9C survey at 1.5 m with every
camera effect and a shallow 3C survey under caustics (``LIT_9C``, ``SHALLOW_3C``); ``--quick`` five of those
kinds of dive, 20 s each.
"""
from __future__ import annotations

import json
import logging
import os
import platform
import re
import tempfile
import time
from pathlib import Path

import numpy as np

from marvo.errors import MarvoError

log = logging.getLogger("marvo.eval")

SECTION = "## Visual odometry"
#: the simulator options of the full run's lit dive: vehicle lamps at 1.5 m, marine snow, forward scattering,
#: auto-exposure and motion blur (`marvo synth dive` flags; docs/simulator.md); ``label`` names the dive
LIT_9C = {"label": "lit 1.5 m", "altitude": 1.5, "lights": "pair", "snow": 200.0, "forward_scatter": 0.7,
          "auto_exposure": True, "exposure_ms": 10.0}
#: ... and of its shallow dive: a seabed 5 m down under the sun's caustics
SHALLOW_3C = {"label": "shallow caustics", "seabed_depth": 5.0, "caustics": True}
#: ... and of its 7C survey recorded as H.264 video at quality 50 (CRF 26; ``synth dive --compression h264``)
H264_7C = {"label": "H.264 q50", "compression": "h264", "quality": 50}
#: (trajectory, water, seconds, resolution[, JPEG quality[, simulator options]]); a dive's seed is its index, so the
#: first nine keep the seeds of the earlier 320x240-only tables; every run has a 9C survey and transect, both
#: resolutions, and a 7C survey recorded through JPEG at quality 50 (``synth dive --compression jpeg``), as a
#: tether or a bandwidth-limited recorder delivers it; the full run also one recorded as H.264 video
FULL_DIVES = ([(traj, water, 60.0, (320, 240)) for water in ("3C", "7C", "9C") for traj in ("survey", "transect", "loop")]
              + [("survey", "7C", 60.0, (640, 480)), ("survey", "9C", 60.0, (640, 480)), ("transect", "9C", 60.0, (640, 480)),
                 ("survey", "7C", 60.0, (320, 240), 50), ("survey", "9C", 60.0, (320, 240), None, LIT_9C),
                 ("survey", "3C", 60.0, (320, 240), None, SHALLOW_3C), ("survey", "7C", 60.0, (320, 240), None, H264_7C)])
QUICK_DIVES = [("survey", "7C", 20.0, (320, 240)), ("survey", "9C", 20.0, (320, 240)), ("transect", "9C", 20.0, (320, 240)),
               ("survey", "7C", 20.0, (640, 480)), ("survey", "7C", 20.0, (320, 240), 50)]
RATE_HZ = 10.0
#: every MARVO row runs one of these front ends and is named after it
FRONT_ENDS = ("orb", "marvo")
#: the row without vision (IMU, pressure and the vehicle model): what each front end adds is measured against it
NO_VISION = "MARVO no vision (IMU, pressure, vehicle model)"


def _synth(out: Path, seconds: float, seed: int, water: str, trajectory: str, resolution=(320, 240),
           jpeg_quality: int | None = None, options: dict | None = None) -> Path:
    try:
        from marvo.sim.dive import synth_dive
    except ImportError as err:
        raise MarvoError(f"the dive simulator (marvo.sim.dive) is not available ({err}); it generates the benchmark dives") from err
    extra = {"compression": "jpeg" if jpeg_quality else "none", "quality": jpeg_quality or 85}
    extra.update({k: v for k, v in (options or {}).items() if k != "label"})
    synth_dive(out=str(out), seconds=seconds, seed=seed, water=water, trajectory=trajectory, resolution=resolution,
               rate=RATE_HZ, camera="down", progress=False, **extra)
    return out


def _marvo_variants(quick: bool):
    """MARVO configurations: one row per front end, named after it; the sensor ablations (default front end)
    only in the full run."""
    from marvo.odometry.pipeline import DEFAULT_MATCHER

    runs = [(f"MARVO ({m})", {"matcher": m}) for m in FRONT_ENDS]
    if not quick:
        runs += [(f"MARVO ({DEFAULT_MATCHER}) no IMU", {"matcher": DEFAULT_MATCHER, "use_imu": False}),
                 (f"MARVO ({DEFAULT_MATCHER}) no pressure", {"matcher": DEFAULT_MATCHER, "use_pressure": False}),
                 (NO_VISION, {"use_vision": False})]
    return runs


def run_dive_methods(seq: Path, work: Path, vocabulary: Path | None, quick: bool = False) -> list[dict]:
    """Every method on one dive: one row per method with its metrics and runtime."""
    from marvo.eval.orb_vo import run_orb_vo
    from marvo.eval.trajectory import evaluate_files
    from marvo.eval.report import run_with_report

    rows = []
    for name, kwargs in _marvo_variants(quick):
        out = work / name.replace(" ", "_")
        s = run_with_report(seq, out, progress=False, **kwargs)
        try:
            sim3 = evaluate_files(out / "trajectory.tum", seq, "sim3")
        except MarvoError as err:
            # one failed method must not sink the table: it shows as n/a with the reason logged
            log.warning("%s on %s: not evaluated: %s", name, seq, err)
            rows.append(_failed_row(name, s.get("real_time_factor"), s.get("matcher")))
            continue
        rows.append({"method": name, "ate_sim3_m": sim3["ate_sim3_m"], "ate_se3_m": sim3["ate_se3_m"],
                     "sim3_scale": sim3.get("sim3_scale"), "rpe_deg_per_m": sim3["rpe_rot_deg_per_m"], "drift_pct": sim3["drift_pct"],
                     "path_m": sim3["path_length_m"], "vertical_rmse_m": sim3["vertical_rmse_m"],
                     "rtf": s["real_time_factor"], "backend_p95_ms": s["backend_ms_p95"], "matcher": s["matcher"],
                     "loops": s.get("loops"), "tracked": (s["tracking"]["ok"] + s["tracking"]["degraded"]) / s["frames"],
                     "match_ms_per_frame": s["cost_ms_per_frame"]["match"], "cost_ms_per_frame": s["cost_ms_per_frame"],
                     **_loop_scores(seq, out)})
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


def seabed_transmission(seq: Path, every: int = 30) -> list[float] | None:
    """The share of the seabed's light that reaches the camera, per channel (R, G, B): the median over the seabed
    pixels of ``exp(-beta_D range)`` from the dive's stored ``water0`` fields, over every ``every``-th frame (then
    the median over frames); None for a dive without them. Around 1e-3 the seabed's texture is a fraction of a
    grey level of an 8-bit frame (an albedo contrast of 0.2 x an exposed W of about 5 x 1e-3 = 0.25 levels),
    whatever matches it."""
    files = sorted((Path(seq) / "mav0" / "water0" / "data").glob("*.npz"))[::every]
    per_frame = []
    for f in files:
        with np.load(f) as fields:
            rng, beta = fields["range"], fields["beta"]
        hit = rng > 0
        if hit.any():
            per_frame.append(np.median(np.exp(-beta[hit].astype(float) * rng[hit, None]), axis=0))
    return [float(v) for v in np.median(per_frame, axis=0)] if per_frame else None


def _loop_scores(seq: Path, out: Path) -> dict:
    """The run's loops against the ground truth (``eval.loop_check.loop_precision_recall``)."""
    from marvo.eval.loop_check import loop_precision_recall

    try:
        pr = loop_precision_recall(seq, out)
    except MarvoError as err:  # a dive without depth: the loops go unscored, the row stays
        log.warning("loops of %s not scored: %s", out, err)
        return {"loop_precision": None, "loop_recall": None, "true_revisits": None, "loop_rotation_error_deg": None}
    return {"loop_precision": pr["precision"], "loop_recall": pr["recall"], "true_revisits": pr["true_revisits"],
            "loop_rotation_error_deg": pr["median_rotation_error_deg"]}


def _loops_cell(r: dict) -> str:
    """``N`` loops, with precision and recall against the true revisits where they were scored."""
    if r.get("loops") is None:
        return "n/a"
    if r.get("true_revisits") is None:
        return str(r["loops"])
    return f"{r['loops']} (P {_fmt(r.get('loop_precision'), '.2f')}, R {_fmt(r.get('loop_recall'), '.2f')} of {r['true_revisits']})"


def _loop_status(precisions: list, recalls: list) -> str:
    """Met only where measured: precision 1 on every dive with loops, recall >= 0.8 on every dive with revisits."""
    if not precisions and not recalls:
        return "not measured"
    if not all(p == 1.0 for p in precisions) or not all(r >= 0.8 for r in recalls):
        return "MISSED"
    return "met" if recalls else "precision met, recall not measured (no dive revisits a place)"


def _failed_row(name: str, rtf, matcher) -> dict:
    return {"method": name, "ate_sim3_m": None, "ate_se3_m": None, "rpe_deg_per_m": None, "drift_pct": None,
            "path_m": None, "vertical_rmse_m": None, "rtf": rtf, "backend_p95_ms": None, "matcher": matcher}


def _fmt(v, spec=".3f"):
    return "n/a" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)


def _pct(r):
    return 100 * r["ate_se3_m"] / r["path_m"] if r and r.get("ate_se3_m") is not None and r.get("path_m") else None


def front_end_note() -> str:
    """Which weights and settings the learned MARVO rows ran: the shipped weights' file and training steps,
    and the odometry's ``learned`` settings (every other setting is ``marvo config show``'s default)."""
    from marvo.matching.weights import shipped_path
    from marvo.odometry.config import LearnedFrontendConfig
    from marvo.odometry.estimator import LEARNED_MATCHERS

    cfg = LearnedFrontendConfig()
    notes = []
    for name in FRONT_ENDS:
        if name not in LEARNED_MATCHERS:
            continue
        path = shipped_path(name)
        meta_file = path.with_suffix(".json")
        meta = json.loads(meta_file.read_text()).get("meta", {}) if meta_file.is_file() else {}
        notes.append(f"MARVO ({name}) runs the shipped `{path.name}` ({meta.get('steps', '?')} steps, "
                     f"{meta.get('stage', '?')}) with `learned.encoding: {cfg.encoding}`, `anchor_reuse: {cfg.anchor_reuse}`, "
                     f"`max_matches: {cfg.max_matches}`, `min_ratio_sigma: {cfg.min_ratio_sigma}`")
    return "; ".join(notes) + ("; " if notes else "") + "every other setting is the default (`marvo config show`)."


def markdown_section(results: list[dict], command: str, quick: bool) -> str:
    """The BENCHMARKS.md section: mean over dives per method, then every dive."""
    methods = list(dict.fromkeys(r["method"] for d in results for r in d["rows"]))
    sizes = sorted({w for d in results for w in d["dive"].split() if re.fullmatch(r"\d+x\d+", w)})
    lines = [SECTION, "", f"Measured by `{command}` on {platform.node() or 'this machine'} "
             f"({time.strftime('%Y-%m-%d')}), {len(results)} generated dive(s) at {', '.join(sizes) or 'n/a'}, "
             f"{RATE_HZ:g} Hz camera, 200 Hz IMU, pressure. Each MARVO row names its front end (matcher). "
             f"{front_end_note()} "
             "ATE after Sim(3) alignment (as the paper's Table 2), with its scale (the factor that aligns the estimate "
             "with the truth: over 1, the estimate is short; the metric error it leaves to the SE(3) ATE); SE(3) ATE "
             "for the metric MARVO runs; RPE over "
             "1 m segments; drift KITTI-style over 10-50 % of the path; tracked: share of frames ok or degraded; "
             "match: matcher ms per frame of the dive (frames skipped while no keyframe is due cost none).",
             "", "| method | ATE Sim(3) (m) | ATE SE(3) (m) | RPE (deg/m) | drift (%) | tracked | match (ms/frame) | real-time factor | back end p95 (ms) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for m in methods:
        rows = [r for d in results for r in d["rows"] if r["method"] == m]

        def mean(key):
            vals = [r[key] for r in rows if r.get(key) is not None and np.isfinite(r[key])]
            return float(np.mean(vals)) if vals else None

        lines.append(f"| {m} | {_fmt(mean('ate_sim3_m'))} | {_fmt(mean('ate_se3_m'))} | {_fmt(mean('rpe_deg_per_m'))} | "
                     f"{_fmt(mean('drift_pct'), '.2f')} | {_fmt(mean('tracked'), '.2f')} | {_fmt(mean('match_ms_per_frame'), '.0f')} | "
                     f"{_fmt(mean('rtf'), '.2f')} | {_fmt(mean('backend_p95_ms'), '.1f')} |")
    lines += [""] + target_lines(results)
    lines += ["", "Per dive (loops: accepted, with precision P and recall R of the true revisits, keyframes that see "
              "half an earlier keyframe's view again 15 s or more later; `eval.loop_check.loop_precision_recall`):", "",
              "| dive | path (m) | method | ATE Sim(3) | Sim(3) scale | ATE SE(3) | ATE SE(3) % | vertical RMSE | drift % | tracked | loops |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for d in results:
        for r in d["rows"]:
            lines.append(f"| {d['dive']} | {_fmt(r['path_m'], '.1f')} | {r['method']} | {_fmt(r['ate_sim3_m'])} | "
                         f"{_fmt(r.get('sim3_scale'))} | {_fmt(r['ate_se3_m'])} | {_fmt(_pct(r), '.2f')} | {_fmt(r['vertical_rmse_m'])} | {_fmt(r['drift_pct'], '.2f')} | "
                         f"{_fmt(r.get('tracked'), '.2f')} | {_loops_cell(r)} |")
    if quick:
        lines += ["", "(`--quick`: 20 s dives; the full run uses 60 s dives.)"]
    return "\n".join(lines) + "\n"


def target_lines(results: list[dict]) -> list[str]:
    """The odometry's targets read off the rows: the learned front end's SE(3) ATE % of the path on 7C surveys
    (<= 0.5 %) and 9C dives (>= 90 % tracked, <= 3 %), never worse than the orb front end on the same dive, ratio
    to ORB-SLAM3, timings."""
    def row(d, method):
        return next((r for r in d["rows"] if r["method"] == method), None)

    out = []
    learned = next((f"MARVO ({m})" for m in FRONT_ENDS if m != "orb"), None)
    for method in [f"MARVO ({m})" for m in FRONT_ENDS]:
        pct = [(d["dive"], _pct(row(d, method))) for d in results if "survey 7C" in d["dive"] and "JPEG" not in d["dive"]]
        pct = [(n, p) for n, p in pct if p is not None]
        if pct:
            out.append(f"- {method}, SE(3) ATE on 7C surveys: {', '.join(f'{p:.2f} % ({n})' for n, p in pct)} "
                       f"(target <= 0.5 %): {'met' if max(p for _, p in pct) <= 0.5 else 'MISSED'}.")
        nine = [(d, row(d, method)) for d in results if " 9C " in f" {d['dive']} " and "loop" not in d["dive"]]
        nine = [(d, r) for d, r in nine if r is not None and r.get("tracked") is not None]
        if nine:
            ok = all(r["tracked"] >= 0.9 and (_pct(r) or np.inf) <= 3.0 for _, r in nine)
            cells = ", ".join(f"{d['dive']}: {100 * r['tracked']:.0f} % tracked, {_fmt(_pct(r), '.2f')} %"
                              + (f" (seabed transmission G {d['seabed_transmission'][1]:.1e})" if d.get("seabed_transmission") else "")
                              for d, r in nine)
            out.append(f"- {method} on 9C surveys and transects: {cells} (target >= 90 % tracked and <= 3 %): "
                       f"{'met' if ok else 'MISSED'}.")
    if learned:
        pairs = [(d["dive"], a, b) for d in results for a, b in [(row(d, learned), row(d, "MARVO (orb)"))] if a and b]

        def scale(r):
            return f" (scale {r['sim3_scale']:.3f})" if r.get("sim3_scale") is not None else ""

        worse = [f"{name} ({_fmt(_pct(a), '.2f')} vs {_fmt(_pct(b), '.2f')} %; Sim(3) ATE {_fmt(a['ate_sim3_m'])} m{scale(a)} "
                 f"vs {_fmt(b['ate_sim3_m'])} m{scale(b)})" for name, a, b in pairs
                 if a.get("ate_se3_m") is not None and b.get("ate_se3_m") is not None and a["ate_se3_m"] > b["ate_se3_m"]]
        out.append(f"- {learned} no worse than MARVO (orb) (SE(3) ATE, same dive): "
                   + ("met on every dive." if not worse else f"MISSED on {len(worse)} dive(s): {'; '.join(worse)}."))
        shaped = [(a["ate_sim3_m"] <= b["ate_sim3_m"]) for _, a, b in pairs
                  if a.get("ate_sim3_m") is not None and b.get("ate_sim3_m") is not None]
        if shaped:
            out.append(f"- {learned} Sim(3) ATE (the path's shape, without its metric scale) no worse than MARVO (orb)'s "
                       f"on {sum(shaped)} of {len(shaped)} dives (read beside the line above, not a target of its own).")
        rtf = [r["rtf"] for d in results for r in [row(d, learned)] if r and r.get("rtf") is not None]
        mms = [r["match_ms_per_frame"] for d in results for r in [row(d, learned)] if r and r.get("match_ms_per_frame") is not None]
        if rtf:
            out.append(f"- {learned} real-time factor {min(rtf):.2f}-{max(rtf):.2f} (target >= 1) and matcher cost "
                       f"{min(mms):.0f}-{max(mms):.0f} ms per frame (target <= 100 ms).")
    blind = [(d, row(d, NO_VISION)) for d in results]
    blind = [(d, b) for d, b in blind if b is not None and b.get("ate_se3_m") is not None]
    if blind:
        cells = []
        for d, b in blind:
            seen = ", ".join(f"{m} {_fmt(_pct(r), '.2f')} %" for m in FRONT_ENDS for r in [row(d, f"MARVO ({m})")] if r)
            tr = d.get("seabed_transmission")
            cells.append(f"{d['dive']}: no vision {_fmt(_pct(b), '.2f')} %, {seen}"
                         + (f", seabed transmission G {tr[1]:.1e}" if tr else ""))
        out.append("- What the images add (SE(3) ATE % with and without vision): " + "; ".join(cells) + ".")
    for method in [f"MARVO ({m})" for m in FRONT_ENDS]:
        scored = [(d["dive"], r) for d in results for r in [row(d, method)] if r and r.get("true_revisits") is not None]
        if scored:
            prec = [r["loop_precision"] for _, r in scored if r.get("loop_precision") is not None]
            rec = [(n, r["loop_recall"]) for n, r in scored if r.get("loop_recall") is not None]
            out.append(f"- {method} loops: precision {'n/a (no loop accepted)' if not prec else f'{min(prec):.2f} at worst'} "
                       f"(target 1.00 on every dive), recall "
                       + (", ".join(f"{v:.2f} ({n})" for n, v in rec) if rec else "n/a (no true revisit)")
                       + " (target >= 0.80): " + _loop_status(prec, [v for _, v in rec]) + ".")
    base_method = f"MARVO ({FRONT_ENDS[0]})"
    for base in ("ORB-SLAM3 mono", "ORB-SLAM3 mono-inertial"):
        ratios = [a["ate_sim3_m"] / b["ate_sim3_m"] for d in results for a, b in [(row(d, base_method), row(d, base))]
                  if a and b and a["ate_sim3_m"] is not None and b["ate_sim3_m"]]
        if ratios:
            out.append(f"- {base_method} / {base} Sim(3) ATE: median {np.median(ratios):.2f}, worst {max(ratios):.2f} over "
                       f"{len(ratios)} dives" + (" (target <= 0.4)." if base == "ORB-SLAM3 mono" else "."))
    p95 = [r["backend_p95_ms"] for d in results for r in d["rows"] if r["method"].startswith("MARVO (") and r["backend_p95_ms"] is not None]
    if p95:
        out.append(f"- back-end update p95 per dive and front end: {min(p95):.1f}-{max(p95):.1f} ms (target <= 5 ms).")
    try:
        load = ", ".join(f"{v:.1f}" for v in os.getloadavg())
        out.append(f"- load average (1, 5, 15 min) when the table was written: {load} on {os.cpu_count()} CPUs; "
                   "timings above that are upper bounds.")
    except OSError:
        pass
    return out


def run_bench(quick: bool = False, progress_json: str | Path | None = None, resume: bool = False) -> list[dict]:
    """Every method on every dive of ``QUICK_DIVES`` or ``FULL_DIVES`` (the ``--json`` content): one
    ``{dive, rows}`` per dive, generated into a temporary folder that is removed afterwards.

    ``progress_json``: the results so far are written there (atomically) after each dive; with ``resume`` the
    dives it already holds are kept and not run again (the dives are regenerated from their seeds, so a run
    resumed on another machine scores the same dives)."""
    from marvo.io.atomic import atomic_write_text

    dives = QUICK_DIVES if quick else FULL_DIVES
    names = [_dive_name(n, dive) for n, dive in enumerate(dives)]
    left_out = set()
    try:
        import av  # noqa: F401
    except ImportError:  # a dive recorded as video needs PyAV; the others run without it (with their own seeds)
        left_out = {name for dive, name in zip(dives, names) if (_dive_spec(dive)[5] or {}).get("compression") == "h264"}
        if left_out:
            log.warning("PyAV not installed: %s left out (pip install 'marvo[video]')", ", ".join(sorted(left_out)))
    results = _resumed(progress_json, names) if resume else []
    done = {r["dive"] for r in results}
    if all(name in done or name in left_out for name in names):
        return results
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
        for n, (dive, name) in enumerate(zip(dives, names)):
            if name in done:
                print(f"marvo bench vo: dive {n + 1}/{len(dives)}: {name}: kept from {progress_json}")
                continue
            if name in left_out:
                continue
            traj, water, seconds, size, quality, options = _dive_spec(dive)
            print(f"marvo bench vo: dive {n + 1}/{len(dives)}: {name}")
            seq = _synth(tmp / f"dive{n}", seconds, n, water, traj, size, quality, options)
            results.append({"dive": name, "seabed_transmission": seabed_transmission(seq),
                            "rows": run_dive_methods(seq, tmp / f"runs{n}", vocabulary, quick)})
            # in the bench's dive order, whatever was resumed
            results.sort(key=lambda r: names.index(r["dive"]))
            if progress_json:
                atomic_write_text(progress_json, json.dumps(results, indent=2) + "\n")
    return results


def _dive_spec(dive: tuple) -> tuple:
    """A ``FULL_DIVES`` / ``QUICK_DIVES`` entry as (trajectory, water, seconds, size, JPEG quality or None,
    simulator options or None)."""
    traj, water, seconds, size, *recording = dive
    return (traj, water, seconds, size, recording[0] if recording else None,
            recording[1] if len(recording) > 1 else None)


def _dive_name(n: int, dive: tuple) -> str:
    traj, water, seconds, size, quality, options = _dive_spec(dive)
    label = (options or {}).get("label")
    return (f"{traj} {water} {seconds:g}s seed {n} {size[0]}x{size[1]}" + (f" JPEG q{quality}" if quality else "")
            + (f" {label}" if label else ""))


def _resumed(path, names: list[str]) -> list[dict]:
    """The dives of an earlier run's results file that this run would score (a one-line error if unreadable)."""
    if not path:
        raise MarvoError("--resume needs --json FILE: the results file of the run to resume")
    path = Path(path)
    if not path.is_file():
        return []
    try:
        old = json.loads(path.read_text())
        kept = [r for r in old if r["dive"] in names and isinstance(r["rows"], list)]
    except (ValueError, TypeError, KeyError) as err:
        raise MarvoError(f"{path}: not a `marvo bench vo --json` results file ({err}); remove it or pick another file") from err
    return kept
