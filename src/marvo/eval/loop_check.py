"""Loop closures against ground truth: how matchable a dive's true revisits are, and how far a run's loop
edges are from the truth (``python -m marvo.commands.loop_check``; docs/odometry.md, "Loop closures").
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from marvo.errors import MarvoError
from marvo.geometry import angle_between_deg, rotation_angle_deg
from marvo.geometry.two_view import translation_given_rotation
from marvo.odometry.loop_closure import LoopConfig, covisibility


def revisit_check(sequence_path, pairs: int = 8, ratios=(0.8, 0.9, 1.0), seed: int = 0) -> list[dict]:
    """How matchable the revisits of a dive with ground truth are: ``pairs`` frame pairs at least
    ``min_time_gap_s`` apart whose true camera positions lie within the candidate radius, matched by ORB at
    each ratio bound, with the direction found by the rotation-held RANSAC of ``verify_loop`` given the
    true rotation. Rows: true distance, and per ratio the matches, inliers and direction error (deg)."""
    from marvo.io.sequence import Sequence
    from marvo.matching import get_matcher
    from marvo.odometry.preprocess import contrast_normalise
    from marvo.odometry.sensors import camera_calibration

    cfg = LoopConfig()
    seq = Sequence.open(sequence_path)
    K = camera_calibration(seq)[0]
    frames = np.arange(0, len(seq), 5)
    t_f = seq.timestamps_ns[frames].astype(np.float64) * 1e-9
    T = seq.groundtruth_camera_poses(t_f)
    cands = [(a, b) for a, b in cKDTree(T[:, :3, 3]).query_pairs(cfg.radius_m) if abs(t_f[b] - t_f[a]) >= cfg.min_time_gap_s]
    if not cands:
        raise MarvoError(f"{sequence_path}: no revisit within {cfg.radius_m} m and {cfg.min_time_gap_s} s apart")
    rng = np.random.default_rng(seed)
    rows, orb = [], get_matcher("orb")
    for k in rng.choice(len(cands), min(pairs, len(cands)), replace=False):
        a, b = sorted(cands[k])
        img_a, img_b = contrast_normalise(seq.image(frames[a])), contrast_normalise(seq.image(frames[b]))
        T_ab = np.linalg.inv(T[a]) @ T[b]
        row = {"frames": (int(frames[a]), int(frames[b])), "distance_m": float(np.linalg.norm(T_ab[:3, 3]))}
        for ratio in ratios:
            m = orb.with_ratio(ratio).match(img_a, img_b)
            t, inl = translation_given_rotation(m["keypoints0"].astype(float), m["keypoints1"].astype(float),
                                                T_ab[:3, :3].T, K, 1.0)
            err = None if t is None else angle_between_deg(-T_ab[:3, :3] @ t, T_ab[:3, 3])
            row[ratio] = (len(m["keypoints0"]), 0 if inl is None else int(inl.sum()), err)
        rows.append(row)
    seq.close()
    return rows


def _loop_edges(graph, times: dict, gap: float) -> list[tuple[int, int, np.ndarray]]:
    """The loop edges of a run's pose graph, ``(a, b, T_ab)`` with a, b vertex positions: the edges whose
    keyframes (``times``: keyframe id -> s) lie ``gap`` or more apart; odometry edges join keyframes closer."""
    from marvo.io.rotations import poses_to_matrices, xyzw_to_wxyz

    ids = [int(v) for v in graph.ids]
    out = []
    for (a, b), m in zip(graph.edges, graph.measurements):
        if abs(times[ids[b]] - times[ids[a]]) >= gap:
            m = np.asarray(m)
            out.append((int(a), int(b), poses_to_matrices(m[None, :3], xyzw_to_wxyz(m[None, 3:7]))[0]))
    return out


def loop_edge_errors(sequence_path, run_dir) -> list[dict]:
    """Each loop edge of a run (``RUN/pose_graph.g2o``, keyframe times and frames from ``RUN/log.jsonl``) against
    the ground truth: rotation error (deg), translation error (m) and direction error (deg; None for a revisit
    under ``LoopConfig.min_baseline_for_direction_m``) of the edge's relative pose, and the share of the older
    keyframe's view that the newer one truly sees (``covisibility``, from the dive's depth)."""
    from marvo.io.posegraph import read_pose_graph
    from marvo.io.sequence import Sequence
    from marvo.odometry.sensors import camera_calibration

    run = Path(run_dir)
    log_rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines() if line.strip()]
    times = {r["keyframe"]: r["t"] for r in log_rows}
    frames = {r["keyframe"]: r["frame"] for r in log_rows}
    graph = read_pose_graph(run / "pose_graph.g2o")
    ids = [int(v) for v in graph.ids]
    seq = Sequence.open(sequence_path)
    try:
        K = camera_calibration(seq)[0]
        # one ground-truth lookup for every keyframe the loops touch
        T_gt = seq.groundtruth_camera_poses([times[i] for i in ids])
        rows = []
        for a, b, T_meas in _loop_edges(graph, times, LoopConfig.min_time_gap_s):
            T_true = np.linalg.inv(T_gt[a]) @ T_gt[b]
            aimed = np.linalg.norm(T_true[:3, 3]) >= LoopConfig.min_baseline_for_direction_m
            depth = seq.depth(frames[ids[a]])
            rows.append({"keyframes": (ids[a], ids[b]),
                         "rotation_error_deg": rotation_angle_deg(T_true[:3, :3].T @ T_meas[:3, :3]),
                         "translation_error_m": float(np.linalg.norm(T_true[:3, 3] - T_meas[:3, 3])),
                         "direction_error_deg": angle_between_deg(T_meas[:3, 3], T_true[:3, 3]) if aimed else None,
                         "covisibility": None if depth is None else covisibility(depth, T_gt[a], T_gt[b], K)})
    finally:
        seq.close()
    return rows


#: a later keyframe is a true revisit when it sees at least this share of an earlier keyframe's view again
REVISIT_COVISIBILITY = 0.5
#: an accepted loop is right when its edge agrees with the truth: rotation within this many degrees ...
CORRECT_LOOP_ROTATION_DEG = 1.0
#: ... and, where the revisit is ``LoopConfig.min_baseline_for_direction_m`` or more apart, direction within
#: this many (the edges' length comes from the estimate and is weak, docs/odometry.md). Judged by its views'
#: overlap instead, a loop 2.7 m across survey legs that measured its pose to 8 mm and 0.2 deg counted as false
#: (9 % of the seabed in common), and loops 7 deg off in direction counted as right.
CORRECT_LOOP_DIRECTION_DEG = 3.0


def loop_precision_recall(sequence_path, run_dir, min_time_gap_s: float | None = None) -> dict:
    """A run's loop closures against the ground truth (poses and depth of a generated dive).

    True revisits: keyframes j that see at least ``REVISIT_COVISIBILITY`` of an earlier keyframe's view
    (``min_time_gap_s`` or more before, the loop search's own gap). Recall: the share of them that got an
    accepted loop. Precision: the share of accepted loops whose edge agrees with the truth
    (``CORRECT_LOOP_ROTATION_DEG``, ``CORRECT_LOOP_DIRECTION_DEG``). Also the median rotation error of the loop edges.
    Precision is None without accepted loops, recall None without true revisits.
    """
    from marvo.io.posegraph import read_pose_graph
    from marvo.io.sequence import Sequence
    from marvo.odometry.sensors import camera_calibration

    gap = LoopConfig.min_time_gap_s if min_time_gap_s is None else min_time_gap_s
    run = Path(run_dir)
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    frames = np.array([r["frame"] for r in rows])
    times = np.array([r["t"] for r in rows])
    seq = Sequence.open(sequence_path)
    try:
        if seq.depth(int(frames[0])) is None:
            raise MarvoError(f"{sequence_path}: no depth0/; loop precision and recall need a generated dive")
        K = camera_calibration(seq)[0]
        T = seq.groundtruth_camera_poses(times)
        depths = [seq.depth(int(f)) for f in frames]
    finally:
        seq.close()
    # candidate pairs within two footprints (the larger altitude), then checked pixel by pixel
    alt = np.array([float(np.median(d[d > 0])) if (d > 0).any() else 0.0 for d in depths])
    reach = 2.0 * alt.max() * max(depths[0].shape) / float(K[0, 0])
    covis = {}
    for i, j in cKDTree(T[:, :3, 3]).query_pairs(reach):
        i, j = min(i, j), max(i, j)
        if times[j] - times[i] >= gap:
            covis[(i, j)] = covisibility(depths[i], T[i], T[j], K)
    revisits = {j for (i, j), c in covis.items() if c >= REVISIT_COVISIBILITY}
    accepted, errors, right = [], [], []
    if (run / "pose_graph.g2o").is_file():
        graph = read_pose_graph(run / "pose_graph.g2o")
        index = {int(r["keyframe"]): n for n, r in enumerate(rows)}
        for a, b, T_meas in _loop_edges(graph, {r["keyframe"]: r["t"] for r in rows}, gap):
            i, j = index[int(graph.ids[a])], index[int(graph.ids[b])]
            T_true = np.linalg.inv(T[i]) @ T[j]
            rot = rotation_angle_deg(T_true[:3, :3].T @ T_meas[:3, :3])
            errors.append(rot)
            accepted.append((min(i, j), max(i, j)))
            aimed = (np.linalg.norm(T_true[:3, 3]) < LoopConfig.min_baseline_for_direction_m
                     or angle_between_deg(T_meas[:3, 3], T_true[:3, 3]) <= CORRECT_LOOP_DIRECTION_DEG)
            if rot <= CORRECT_LOOP_ROTATION_DEG and aimed:
                right.append(accepted[-1])
    closed = {j for _, j in accepted} & revisits
    return {"loops": len(accepted), "correct_loops": len(right), "true_revisits": len(revisits),
            "closed_revisits": len(closed),
            "precision": len(right) / len(accepted) if accepted else None,
            "recall": len(closed) / len(revisits) if revisits else None,
            "median_rotation_error_deg": float(np.median(errors)) if errors else None}


def keyframes_of_log(rows: list[dict]):
    """What the loop search reads of the odometry's keyframes (``KeyframeLog``: ids, times, frames and the
    constraints' older keyframe and median depth, for the overlap gate), from a run's ``log.jsonl`` rows."""
    from types import SimpleNamespace

    constraints = [SimpleNamespace(kf_i=r["constraint_from"], kf_j=r["keyframe"], median_depth=r["median_depth"])
                   for r in rows if r.get("median_depth") is not None and r.get("constraint_from") is not None]
    return SimpleNamespace(ids=[int(r["keyframe"]) for r in rows], times=[float(r["t"]) for r in rows],
                           frames=[int(r["frame"]) for r in rows], constraints=constraints)


def candidate_check(sequence_path, run_dir, cfg=None, min_covisibility: float = 0.2) -> list[dict]:
    """Every loop candidate of a finished run's keyframes (the position gate only) whose views truly share at
    least ``min_covisibility``, matched and verified as the loop search does with the settings of ``cfg`` (an
    ``OdometryConfig``) and the run's matcher: per candidate the keyframes, the true covisibility, the share
    the estimate predicts, the matches, their share within 1 and 3 px of where the true depth and poses put
    them, and whether the loop was verified."""
    from marvo.eval.frontend_check import reprojection_error_px
    from marvo.eval.trajectory import load_trajectory
    from marvo.io.sequence import Sequence
    from marvo.odometry.config import OdometryConfig
    from marvo.odometry.estimator import _thumbnail, load_matcher
    from marvo.odometry.loop_closure import candidate_pairs, loop_matches, scene_distances, verify_loop
    from marvo.odometry.preprocess import preprocessor_for
    from marvo.odometry.sensors import camera_calibration, lens_distortion

    cfg = cfg or OdometryConfig()
    run = Path(run_dir)
    for name in ("keyframes.tum", "log.jsonl", "summary.json"):
        if not (run / name).is_file():
            raise MarvoError(f"{run / name}: missing; --candidates takes the folder of a finished `marvo run`")
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    kf = keyframes_of_log(rows)
    _, T_est = load_trajectory(run / "keyframes.tum")
    matcher = load_matcher(json.loads((run / "summary.json").read_text())["matcher"], cfg.learned)
    if hasattr(matcher, "with_ratio"):
        matcher = matcher.with_ratio(cfg.loops.classical_ratio)
    if getattr(matcher, "encoding", "pair") != "pair":
        matcher = matcher.with_joint_encoding()
    prepare = preprocessor_for(matcher)
    seq = Sequence.open(sequence_path)
    out = []
    try:
        K, lens = camera_calibration(seq)[0], lens_distortion(seq)
        T = seq.groundtruth_camera_poses(np.asarray(kf.times))
        images = [prepare(seq.image(f)) for f in kf.frames]
        thumbs = [_thumbnail(im) for im in images]
        distances = scene_distances(kf, T_est)
        flown = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(T_est[:, :3, 3], axis=0), axis=1))]
        everything = LoopConfig(**{**vars(cfg.loops), "max_candidates": 10**6, "min_predicted_overlap": 0.0})
        for _, i, j in candidate_pairs(T_est[:, :3, 3], np.asarray(kf.times), thumbs, everything):
            depth_i = seq.depth(kf.frames[i])
            covis = covisibility(depth_i, T[i], T[j], K)
            if covis < min_covisibility:
                continue
            distance_i = None if distances is None else float(distances[i])
            args = (images[i], images[j], T_est[i], T_est[j], matcher, K, cfg.loops, lens, float(flown[j] - flown[i]), distance_i)
            found = loop_matches(*args)
            row = {"keyframes": (int(i), int(j)), "covisibility": covis, "predicted_share": None if found is None else found[2],
                   "matches": 0 if found is None else len(found[0]), "within_1px": None, "within_3px": None}
            if found is not None and len(found[0]):
                err = reprojection_error_px(found[0], found[1], depth_i, np.linalg.inv(T[j]) @ T[i], K)
                ok = np.isfinite(err)
                if ok.any():
                    row["within_1px"], row["within_3px"] = float(np.mean(err[ok] < 1.0)), float(np.mean(err[ok] < 3.0))
            row["verified"] = found is not None and verify_loop(*args, matches=found) is not None
            out.append(row)
    finally:
        seq.close()
    return out


def replay_loops(sequence_path, run_dir, out_dir, cfg=None) -> dict:
    """The loop search and pose-graph optimisation of ``marvo run`` again on a finished run's keyframes (a
    ``--no-pgo`` run: ``RUN/keyframes.tum``, ``RUN/log.jsonl``, its matcher from ``RUN/summary.json``), with the
    settings of ``cfg`` (an ``OdometryConfig``: ``loops``, ``pose_graph``, ``learned``), so loop settings can be
    measured without running the odometry again. Writes ``OUT/keyframes.tum``, ``OUT/log.jsonl`` and the pose
    graphs, and returns SE(3) ATE before and after, the loops kept and dropped, precision and recall, and the
    seconds each part took."""
    import shutil
    import time

    from marvo.eval.trajectory import evaluate, load_trajectory
    from marvo.io.sequence import Sequence
    from marvo.odometry.config import OdometryConfig
    from marvo.odometry.estimator import _thumbnail, load_matcher
    from marvo.odometry.loop_closure import detect_loops
    from marvo.odometry.outputs import write_poses_tum
    from marvo.odometry.pose_graph import build_pose_graph, close_loops, write_pose_graphs
    from marvo.odometry.preprocess import preprocessor_for
    from marvo.odometry.sensors import camera_calibration, depth_sensor, lens_distortion

    cfg = cfg or OdometryConfig()
    run, out = Path(run_dir), Path(out_dir)
    for name in ("keyframes.tum", "log.jsonl", "summary.json"):
        if not (run / name).is_file():
            raise MarvoError(f"{run / name}: missing; --replay takes the folder of a finished `marvo run ... --no-pgo`")
    rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
    t, T = load_trajectory(run / "keyframes.tum")
    if len(t) != len(rows):
        raise MarvoError(f"{run}: keyframes.tum has {len(t)} poses, log.jsonl {len(rows)} keyframes; use a finished run")
    summary = json.loads((run / "summary.json").read_text())
    seq = Sequence.open(sequence_path)
    try:
        K = camera_calibration(seq)[0]
        matcher = load_matcher(summary["matcher"], cfg.learned)
        prepare = preprocessor_for(matcher)
        frames = [int(r["frame"]) for r in rows]
        thumbs = [_thumbnail(prepare(seq.image(f))) for f in frames]
        kf = keyframes_of_log(rows)
        t0 = time.perf_counter()
        loops = detect_loops(seq, kf, T, thumbs, matcher, K, cfg.loops, prepare=prepare, lens=lens_distortion(seq))
        t1 = time.perf_counter()
        T_after, info = T, {"rejected_loops": []}
        if loops:
            depth = depth_sensor(seq, cfg.depth)
            kf_z = [depth.z_at(x) for x in kf.times] if depth is not None else None
            T_after, info, loops = close_loops(list(range(len(T))), T, loops, cfg.pose_graph, bool(summary.get("imu")),
                                              kf_z, seq.cam0.T_BS, depth)
        t2 = time.perf_counter()
    finally:
        seq.close()
    out.mkdir(parents=True, exist_ok=True)
    shutil.copy(run / "log.jsonl", out / "log.jsonl")
    write_poses_tum(out / "keyframes.tum", t, T_after)
    write_pose_graphs(out, build_pose_graph([int(r["keyframe"]) for r in rows], T_after, loops, cfg.pose_graph))
    pr = loop_precision_recall(sequence_path, out)
    gt_t, gt_T = load_trajectory(sequence_path)
    before, after = evaluate(t, T, gt_t, gt_T), evaluate(t, T_after, gt_t, gt_T)
    return {"loops": len(loops), "dropped": len(info["rejected_loops"]), "precision": pr["precision"], "recall": pr["recall"],
            "true_revisits": pr["true_revisits"], "path_m": after["path_length_m"],
            "ate_se3_before_m": before["ate_se3_m"], "ate_se3_after_m": after["ate_se3_m"],
            "loops_s": t1 - t0, "pgo_s": t2 - t1, "winner": info.get("winner")}
