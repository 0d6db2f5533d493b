"""``marvo bench matching``: pose AUC of every matcher on held-out pairs, per water group, plus real
RGB-D frames through the physics; matches per pair, inlier ratio, time per pair, parameter counts.

Protocol (LoFTR's): relative pose from the matches by essential matrix + RANSAC (0.5 px threshold),
error = max(angular rotation error, angular translation error), a failed estimate counts as infinite,
AUC at 5/10/20 degrees. Held-out pairs use seeds from ``HELD_OUT_SEED`` on, which training refuses.
Generated pairs come from the dive simulator (3D relief), not from the planar training source: a
planar scene makes the essential matrix ambiguous (two poses explain the matches), so its pose
errors would measure the ambiguity rather than the matcher.
Results go to ``--json`` and to the ``## Matching`` section of BENCHMARKS.md (unless ``--no-write``).

``--validation`` scores on pairs from ``VALIDATION_SEED`` (inside the training seed range, never a
training run's stream unless asked for) and writes nothing to BENCHMARKS.md: it is for choosing a
checkpoint or a threshold without looking at the held-out split. ``--weights LABEL=PATH`` adds any
exported weights file or Lightning checkpoint as a matcher called LABEL.
"""
from __future__ import annotations

import hashlib
import json as jsonlib
import os
import time
from datetime import datetime, timezone
from pathlib import Path

import cv2
import numpy as np

from marvo.errors import MarvoError
from marvo.geometry import estimate_relative_pose, pose_auc, relative_pose_error, rotation_angle_deg
from marvo.io.atomic import atomic_save_npz, atomic_write_text, write_markdown_section
from marvo.io.progress import progress_bar

GROUPS = {"clear": ("I", "II"), "coastal": ("1C", "3C", "5C"), "turbid": ("7C", "9C")}
MATCHERS = ("orb", "sift", "xfeat", "xfeat-lg", "loftr", "marvo-nophys", "marvo")
KINECT = ("rgbd_slambook/kinect_5frames", (518.0, 519.0, 325.5, 253.5))
SECTION = "## Matching"
#: generated pairs per simulated split in a full run (each split's AUC rests on this many pairs)
PAIRS_PER_SPLIT = 48
#: first seed of the validation pairs (one per water group): below the held-out range, far from the
#: training streams (seed + 1009 x part for small seeds)
VALIDATION_SEED = 999_000


def _uint8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.round(img * 255.0), 0, 255).astype(np.uint8)


def held_out_pairs(split: str, n: int, validation: bool = False):
    """Yield ``n`` held-out pairs of ``split`` (``sim-<group>`` or ``rgbd-real``; ``planar-<group>`` for
    correspondence checks only, see the module docstring); with ``validation`` the generated pairs come
    from ``VALIDATION_SEED`` instead (there are no validation RGB-D frames)."""
    from marvo.matching.pairs import PlanarPairSource
    from marvo.matching.sim_pairs import SimPairSource
    from marvo.matching.train import HELD_OUT_SEED

    kind, group = split.split("-", 1)
    if kind == "rgbd" and validation:
        raise MarvoError("the real RGB-D frames have no validation split; score them in the full benchmark only")
    if kind == "rgbd":
        src = _kinect_source(HELD_OUT_SEED)
        combos = [(i, j) for i in range(len(src.frames)) for j in range(i + 1, len(src.frames))]
        types = [t for g in GROUPS.values() for t in g]
        for k in range(min(n, len(combos))):
            yield src.pair(*combos[k], water_type=types[k % len(types)])
        return
    types = GROUPS[group]
    seed = (VALIDATION_SEED if validation else HELD_OUT_SEED) + list(GROUPS).index(group)
    src = (SimPairSource if kind == "sim" else PlanarPairSource)((320, 240), seed, water_types=types)
    for _ in range(n):
        yield src.sample()


def _source_digest() -> str:
    """Hash of the code that makes pairs: a cached pair is reused only while that code is unchanged."""
    import marvo

    root = Path(marvo.__file__).parent
    h = hashlib.sha1()
    for f in sorted([*root.glob("sim/*.py"), *root.glob("physics/*.py"), root / "matching" / "pairs.py",
                     root / "matching" / "sim_pairs.py"]):
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def cached_pairs(split: str, n: int, cache_dir: Path | None, validation: bool = False):
    """``held_out_pairs`` through an on-disk cache (``$MARVO_CACHE/bench_pairs``, default ~/.cache/marvo),
    keyed by split, count and the pair-making code; one pair in memory at a time."""
    if cache_dir is None:
        yield from held_out_pairs(split, n, validation)
        return
    folder = cache_dir / f"{'val-' if validation else ''}{split}-{n}-{_source_digest()}"
    files = [folder / f"{k:03d}.npz" for k in range(n)]
    if not all(f.is_file() for f in files):
        for k, pair in enumerate(held_out_pairs(split, n, validation)):
            atomic_save_npz(files[k], compressed=False, **{key: np.asarray(v) for key, v in pair.items()})
    for f in files:
        if f.is_file():
            with np.load(f) as z:
                yield {k: (str(z[k]) if k == "water" else z[k]) for k in z.files}


def _kinect_source(seed: int):
    """The real Kinect frames as an ``RGBDPairSource`` at 320x240 (intrinsics from the folder, else KINECT's)."""
    from marvo.matching.pairs import RGBDPairSource

    root = _kinect_root()
    return RGBDPairSource(root, (320, 240), seed, intrinsics=None if (root / "intrinsics.txt").is_file() else KINECT[1])


def _kinect_root() -> Path:
    here = Path(__file__).resolve().parents[3]
    for candidate in (here.parent / "shared" / "data" / KINECT[0], here / "tests" / "data" / "rgbd" / "kinect"):
        if candidate.is_dir():
            return candidate
    raise MarvoError("no RGB-D frames: expected ../shared/data/rgbd_slambook/kinect_5frames or tests/data/rgbd/kinect")


def evaluate_pair(matcher, pair) -> dict:
    """Matches, inliers and pose error of one matcher on one pair."""
    res = matcher.match(_uint8(pair["image0"]), _uint8(pair["image1"]))
    K = pair["K"].astype(np.float64)
    T = pair["T_0to1"].astype(np.float64)
    n = len(res["keypoints0"])
    try:
        est = estimate_relative_pose(res["keypoints0"], res["keypoints1"], K, K, thresh_px=0.5)
    except cv2.error:  # OpenCV's 5-point solver asserts on degenerate sets (e.g. all matches collinear)
        est = None
    if est is None:
        return {"matches": n, "inlier_ratio": 0.0, "error": float("inf"), "err_R": float("inf"), "err_t": float("inf")}
    err_R, err_t = relative_pose_error(T[:3, :3], T[:3, 3], est.R, est.t)
    return {"matches": n, "inlier_ratio": est.num_inliers / max(n, 1), "error": max(err_R, err_t),
            "err_R": err_R, "err_t": err_t}


def time_matcher(matcher, pairs: list, size: tuple[int, int], repeats: int, native: bool = True, threads: int = 1) -> dict:
    """Mean wall and process-CPU seconds per pair of ``size`` (W, H) inputs; with ``native`` learned
    matchers also run at that size, otherwise at their own working size (as shipped). On a shared machine
    wall time grows with the load; CPU time (all threads summed) is the work itself, an upper bound on the
    wall time of one idle core."""
    from marvo.matching.learned import LearnedMatcher

    if isinstance(matcher, LearnedMatcher) and native:
        matcher = LearnedMatcher(matcher.model, resolution=size)
    import torch

    imgs = [(cv2.resize(_uint8(p["image0"]), size), cv2.resize(_uint8(p["image1"]), size)) for p in pairs]
    before = torch.get_num_threads()
    # one thread by default: spinning OpenMP workers on a loaded machine would bill idle waits as CPU
    torch.set_num_threads(threads)
    try:
        matcher.match(*imgs[0])  # warm-up: first-call allocations and lazy imports
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(repeats):
            matcher.match(*imgs[k % len(imgs)])
        return {"wall": (time.perf_counter() - t0) / repeats, "cpu": (time.process_time() - c0) / repeats}
    finally:
        torch.set_num_threads(before)


def preset_costs(quick: bool) -> dict:
    """Seconds per pair and parameters of each preset's architecture at its working size (random
    weights: the cost does not depend on them)."""
    import torch

    from marvo.matching.learned import LearnedMatcher
    from marvo.matching.para_loftr import PARALoFTR
    from marvo.matching.presets import PRESETS, build_config

    rng = np.random.default_rng(0)
    costs = {}
    for preset in PRESETS:
        if quick and preset == "full":
            continue
        torch.manual_seed(0)
        m = LearnedMatcher(PARALoFTR(build_config(preset, "marvo")))
        W, H = m.size
        pair = [{"image0": rng.random((H, W, 3)), "image1": rng.random((H, W, 3))}]
        costs[preset] = {"size": f"{W}x{H}", "parameters": m.num_parameters(),
                         "seconds": time_matcher(m, pair, (W, H), 1 if preset == "full" else 3)}
    return costs


def load_matchers(names, weights: dict[str, dict] | None = None) -> tuple[dict, dict]:
    """The matchers that load here (``names`` from the registry, then ``weights``: label -> ``{"path":
    weights file or Lightning checkpoint, "threshold": ..., "resolution": (W, H)}``, the last two
    optional); the others with the one-line reason."""
    from marvo.matching import get_matcher
    from marvo.matching.learned import LearnedMatcher
    from marvo.matching.weights import load_model

    loaded, missing = {}, {}
    for name in names:
        try:
            loaded[name] = get_matcher(name)
        except MarvoError as e:
            missing[name] = str(e)
    for label, spec in (weights or {}).items():
        spec = {"path": spec} if isinstance(spec, (str, Path)) else spec
        # a file the user named: its error stops the run
        loaded[label] = LearnedMatcher(load_model(spec["path"]), threshold=spec.get("threshold"),
                                       resolution=spec.get("resolution"), bn_statistics=spec.get("bn"))
    return loaded, missing


def parse_weights(items) -> dict[str, dict]:
    """``--weights LABEL=PATH[,threshold=T][,resolution=WxH]`` options as label -> spec; a malformed
    item is a one-line error."""
    out = {}
    usage = ("write LABEL=PATH[,threshold=T][,resolution=WxH][,bn=batch|running], "
             "e.g. marvo@12k=runs/marvo/checkpoints/last.ckpt,threshold=0.1")
    for item in items or ():
        label, sep, rest = item.partition("=")
        path, *opts = rest.split(",")
        if not sep or not label or not path:
            raise MarvoError(f"--weights {item!r}: {usage}")
        spec: dict = {"path": path}
        for opt in opts:
            key, _, value = opt.partition("=")
            try:
                if key == "threshold":
                    spec["threshold"] = float(value)
                elif key == "bn" and value in ("batch", "running"):
                    spec["bn"] = value
                elif key == "resolution":
                    w, h = value.lower().split("x")
                    spec["resolution"] = (int(w), int(h))
                else:
                    raise ValueError(key)
            except ValueError:
                raise MarvoError(f"--weights {item!r}: bad option {opt!r}; {usage}")
        out[label] = spec
    return out


def run_benchmark(quick: bool, matchers=MATCHERS, splits=None, pairs: int | None = None, validation: bool = False,
                  weights: dict[str, dict | str] | None = None, timing: bool = True) -> dict:
    """Every matcher on every split; returns the results dict (the ``--json`` content)."""
    import torch

    # PAIRS_PER_SPLIT generated pairs per water group; the RGB-D split has 5 frames, 10 pairs
    per_split = int(pairs or (2 if quick else PAIRS_PER_SPLIT))
    if per_split <= 0:
        raise MarvoError(f"--pairs {per_split}: must be positive")
    splits = splits or [f"sim-{g}" for g in GROUPS] + ([] if validation else ["rgbd-real"])
    cache = Path(os.environ.get("MARVO_CACHE", "~/.cache/marvo")).expanduser() / "bench_pairs"
    loaded, missing = load_matchers(matchers, weights)
    rows: dict[str, dict[str, list]] = {m: {} for m in loaded}
    timing_pairs = []
    load_before = os.getloadavg()[0]
    for split in splits:
        n = min(10, per_split) if split == "rgbd-real" and quick else (10 if split == "rgbd-real" else per_split)
        for pair in progress_bar(cached_pairs(split, n, cache, validation), total=n, desc=f"bench matching {split}", unit="pair"):
            if len(timing_pairs) < 3:
                timing_pairs.append(pair)
            for name, m in loaded.items():
                rows[name].setdefault(split, []).append(evaluate_pair(m, pair))
    results = {"when": datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"), "quick": quick, "validation": validation,
               "torch_threads": torch.get_num_threads(), "missing": missing, "matchers": {},
               "load_average": round(max(load_before, os.getloadavg()[0]), 1)}
    for name, m in loaded.items():
        entry = {"parameters": m.num_parameters(), "splits": {}}
        for split, evals in rows[name].items():
            errors = np.array([e["error"] for e in evals])
            entry["splits"][split] = {
                "pairs": len(evals),
                "auc": [round(100 * a, 1) for a in pose_auc(errors, (5, 10, 20))],
                "matches": float(np.mean([e["matches"] for e in evals])),
                "inlier_ratio": float(np.mean([e["inlier_ratio"] for e in evals])),
                # medians in degrees (a failed pose counts as infinite): which half of the pose fails
                "median_err_R": float(np.median([e["err_R"] for e in evals])),
                "median_err_t": float(np.median([e["err_t"] for e in evals])),
            }
        if hasattr(m, "model"):
            entry["working_size"] = "x".join(map(str, m.size))
            entry["trained_steps"] = getattr(m.model, "meta", {}).get("steps")
        if timing:
            reps = 1 if quick else 2
            entry["seconds_320x240"] = time_matcher(m, timing_pairs, (320, 240), reps)
            entry["seconds_640x480"] = time_matcher(m, timing_pairs, (640, 480), reps)
            if hasattr(m, "model"):
                entry["seconds_shipped_320x240"] = time_matcher(m, timing_pairs, (320, 240), reps, native=False)
                # the target's setting: all the machine's cores (wall time; meaningful when the load is low)
                entry["seconds_shipped_320x240_all_cores"] = time_matcher(m, timing_pairs, (320, 240), reps + 2,
                                                                          native=False, threads=os.cpu_count() or 1)
        results["matchers"][name] = entry
    if timing:
        results["presets"] = preset_costs(quick)
    return results


def markdown_section(results: dict, command: str) -> str:
    """The ``## Matching`` section of BENCHMARKS.md for ``results``."""
    ms = results["matchers"]
    splits = list(next(iter(ms.values()))["splits"]) if ms else []
    timed = bool(ms) and all("seconds_320x240" in e for e in ms.values())
    kind = "validation" if results.get("validation") else ("quick" if results["quick"] else "full")
    lines = [SECTION, "", f"Measured {results['when']} with `{command}` ({kind} run, "
             f"{results['torch_threads']} torch threads, 2 CPU cores shared with other jobs: load average "
             f"{results.get('load_average', '?')}, so times are upper bounds). Pose AUC@5/10/20 (%) from "
             "essential matrix + RANSAC at 0.5 px (LoFTR's protocol); pairs per split in brackets.", ""]
    lines.append("| matcher | params | " + " | ".join(f"{s} ({ms[next(iter(ms))]['splits'][s]['pairs']})" for s in splits)
                 + (" | s/pair 320x240 wall (CPU), 1 thread | s/pair 640x480 wall (CPU), 1 thread "
                    "| as shipped: working size, s/pair on 320x240 inputs |" if timed else " |"))
    lines.append("|---" * (len(splits) + (5 if timed else 2)) + "|")
    for name, e in ms.items():
        cells = ["/".join(f"{a:.1f}" for a in e["splits"][s]["auc"]) for s in splits]
        row = f"| {name} | {e['parameters'] / 1e6:.2f} M | " + " | ".join(cells) + " |"
        if timed:
            row += (f" {_t(e['seconds_320x240'])} | {_t(e['seconds_640x480'])} | "
                    + (f"{e['working_size']}: {_t(e['seconds_shipped_320x240'])} |" if "seconds_shipped_320x240" in e else "native |"))
        lines.append(row)
    lines += ["", "Matches per pair / RANSAC inlier ratio:", "",
              "| matcher | " + " | ".join(splits) + " |", "|---" * (len(splits) + 1) + "|"]
    for name, e in ms.items():
        lines.append(f"| {name} | " + " | ".join(f"{e['splits'][s]['matches']:.0f} / {e['splits'][s]['inlier_ratio']:.2f}"
                                                   for s in splits) + " |")
    if all("median_err_R" in e["splits"][s] for e in ms.values() for s in splits):
        lines += ["", "Median rotation / translation-direction error (deg; inf: no pose on most pairs):", "",
                  "| matcher | " + " | ".join(splits) + " |", "|---" * (len(splits) + 1) + "|"]
        for name, e in ms.items():
            lines.append(f"| {name} | " + " | ".join(f"{e['splits'][s]['median_err_R']:.1f} / {e['splits'][s]['median_err_t']:.1f}"
                                                       for s in splits) + " |")
    targets = target_lines(results) if timed and not results.get("validation") else []
    if targets:
        lines += ["", "Targets of issue 3, read off the tables above (ties, e.g. 0.0 vs 0.0, count as not beaten):", ""] + targets
    if results.get("presets"):
        lines += ["", "Architecture cost of each preset at its working size (`marvo` with PARA, random weights):", "",
                  "| preset | size | params | s/pair wall (CPU) |", "|---|---|---|---|"]
        for preset, c in results["presets"].items():
            lines.append(f"| {preset} | {c['size']} | {c['parameters'] / 1e6:.2f} M | {_t(c['seconds'])} |")
    for name, why in results.get("missing", {}).items():
        lines += ["", f"Not run: `{name}`: {why}"]
    return "\n".join(lines) + "\n"


def target_lines(results: dict) -> list[str]:
    """The issue's targets, each stated as met or missed with the numbers behind it."""
    ms = results["matchers"]
    out = []

    def auc5(name, split):
        return ms[name]["splits"][split]["auc"][0]

    if {"marvo", "loftr"} <= set(ms) and "sim-turbid" in ms["marvo"]["splits"]:
        d = auc5("marvo", "sim-turbid") - auc5("loftr", "sim-turbid")
        out.append(f"- marvo vs loftr (same budget), turbid AUC@5: {auc5('marvo', 'sim-turbid'):.1f} vs "
                   f"{auc5('loftr', 'sim-turbid'):.1f} ({d:+.1f}; target +5): {'met' if d >= 5 else 'MISSED'}.")
    if "marvo" in ms:
        for base in ("orb", "sift", "xfeat", "xfeat-lg"):
            if base not in ms:
                continue
            worse = [sp for sp in ms["marvo"]["splits"] if auc5("marvo", sp) <= auc5(base, sp)]
            verdict = "beats it on every split" if not worse else f"does not beat it on {', '.join(worse)}"
            out.append(f"- marvo vs {base} (AUC@5): {verdict}.")
    if {"marvo", "loftr"} <= set(ms):
        p = ms["marvo"]["parameters"] / ms["loftr"]["parameters"] - 1
        t = ms["marvo"]["seconds_320x240"]["cpu"] / ms["loftr"]["seconds_320x240"]["cpu"] - 1
        out.append(f"- PARA adds {100 * p:.1f} % parameters (target < 5 %: {'met' if p < 0.05 else 'MISSED'}) and "
                   f"{100 * t:+.1f} % CPU time at 320x240 (target < 10 %: {'met' if t < 0.10 else 'MISSED'}).")
        c = ms["marvo"]["seconds_320x240"]["cpu"]
        out.append(f"- marvo (small) run at 320x240: {c:.3f} s CPU per pair on one thread (target <= 0.2 s on 2 cores: "
                   f"{'met' if c <= 0.2 else 'MISSED on one thread'}); the `tiny` preset is the real-time option.")
        shipped = ms["marvo"].get("seconds_shipped_320x240")
        if shipped:
            out.append(f"- marvo as shipped (working size {ms['marvo']['working_size']}) on 320x240 inputs: "
                       f"{shipped['cpu']:.3f} s CPU per pair on one thread ({'met' if shipped['cpu'] <= 0.2 else 'MISSED'}).")
        multi = ms["marvo"].get("seconds_shipped_320x240_all_cores")
        if multi:
            out.append(f"- marvo as shipped on 320x240 inputs with {os.cpu_count()} threads: {multi['wall']:.3f} s wall per pair "
                       f"(target <= 0.2 s on 2 cores: {'met' if multi['wall'] <= 0.2 else 'MISSED'}; under load "
                       f"{results.get('load_average', '?')} this wall time is an upper bound).")
    return out


def _t(t: dict) -> str:
    return f"{t['wall']:.3f} ({t['cpu']:.3f})"


def bench_matching(quick=False, json=None, no_write=False, benchmarks_path: str | Path = "BENCHMARKS.md",
                   pairs=None, matchers=None, weights=None, validation=False) -> int:
    """CLI handler of ``marvo bench matching [--quick] [--pairs N] [--matchers A,B] [--weights LABEL=PATH]
    [--validation]``; a validation run, or one with ``--weights`` or a ``--matchers`` subset, does not
    write BENCHMARKS.md (its table would not be the benchmark's)."""
    names = MATCHERS if matchers is None else tuple(n.strip() for n in matchers.split(",") if n.strip())
    extra = parse_weights(weights)
    command = "marvo bench matching" + (" --quick" if quick else "") + (f" --pairs {pairs}" if pairs else "") \
        + (f" --matchers {','.join(names)}" if matchers is not None else "") \
        + "".join(f" --weights {w}" for w in weights or ()) + (" --validation" if validation else "")
    results = run_benchmark(quick, matchers=names, pairs=pairs, validation=validation, weights=extra,
                            timing=not validation)
    if not results["matchers"]:
        raise MarvoError("no matcher could be loaded; see `marvo match --help` and install the shipped weights")
    section = markdown_section(results, command)
    print(section)
    if json:
        atomic_write_text(json, jsonlib.dumps(results, indent=1) + "\n")
    official = not (validation or extra or matchers is not None or (pairs and not quick and int(pairs) != PAIRS_PER_SPLIT))
    if not no_write and official:
        write_markdown_section(benchmarks_path, section)
    elif not no_write:
        print("marvo: not written to BENCHMARKS.md (validation, --weights, --matchers or --pairs run)")
    return 0


def rgbd_pose_check(matcher: str = "xfeat-lg", pairs=((0, 1), (1, 2), (2, 3), (3, 4), (0, 2))) -> list[dict]:
    """How well the RGB-D frames' poses agree with a good matcher in clear water: per pair the rotation
    and translation-direction errors of its essential-matrix pose (1 px) and the median offset (px)
    between its matches and where depth + pose send them. A consistent offset is the poses' error."""
    import torch

    from marvo.matching import get_matcher
    from marvo.matching.supervision import warp_points

    src = _kinect_source(0)
    m = get_matcher(matcher)
    t = lambda a: torch.from_numpy(np.asarray(a, np.float32))[None]  # noqa: E731
    rows = []
    for i, j in pairs:
        if j >= len(src.frames):
            continue
        p = src.pair(i, j, water_type="I")
        r = m.match(_uint8(p["image0"]), _uint8(p["image1"]))
        K, T = p["K"].astype(np.float64), p["T_0to1"].astype(np.float64)
        est = estimate_relative_pose(r["keypoints0"], r["keypoints1"], K, K, thresh_px=1.0)
        err_R, err_t = relative_pose_error(T[:3, :3], T[:3, 3], est.R, est.t) if est is not None else (np.inf, np.inf)
        valid, warped = warp_points(t(r["keypoints0"]), t(p["depth0"]), t(p["depth1"]), t(p["T_0to1"]), t(p["K"]), t(p["K"]))
        off = np.median((r["keypoints1"] - warped[0].numpy())[valid[0].numpy()], axis=0)
        rows.append({"pair": f"{i}-{j}", "matches": len(r["keypoints0"]), "turn_deg": rotation_angle_deg(T[:3, :3]), "err_R": err_R, "err_t": err_t,
                     "warp_offset_px": off.tolist()})
    return rows


if __name__ == "__main__":
    import sys

    if sys.argv[1:] != ["--check-rgbd-poses"]:
        sys.exit("usage: python -m marvo.eval.bench_matching --check-rgbd-poses")
    print("pair  matches  turn(deg)  err_R(deg)  err_t(deg)  median warp offset (px)")
    for r in rgbd_pose_check():
        print(f"{r['pair']:5} {r['matches']:7d} {r['turn_deg']:10.1f} {r['err_R']:11.2f} {r['err_t']:11.2f}  "
              f"({r['warp_offset_px'][0]:+.1f}, {r['warp_offset_px'][1]:+.1f})")
