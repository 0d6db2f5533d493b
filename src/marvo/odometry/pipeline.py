"""``marvo run``: visual-inertial-barometric odometry on a sequence, streamed frame by frame.

Frames are read one at a time (only the current frame and the keyframe image are held), tracked against
the last keyframe, and keyframes go to the fixed-lag smoother with IMU preintegration, the MARVO visual
factor and the depth factor. At the end, loop closures are searched among the keyframes, the keyframe
pose graph is optimised, and every frame gets a camera pose by interpolation between keyframes.
"""
from __future__ import annotations

import json
import logging
import time
from dataclasses import replace
from pathlib import Path

import gtsam
import numpy as np

from marvo.errors import MarvoError
from marvo.io.atomic import atomic_write_text, remove_stale, writable_dir
from marvo.io.progress import progress_bar
from marvo.io.sequence import Sequence
from marvo.odometry.config import LearnedFrontendConfig, OdometryConfig, config_to_dict, validate_config
from marvo.odometry.frontend import LOST, FrameTrack, FrontendConfig, KeyframeTracker
from marvo.odometry.imu import GyroRotation, preintegrate, preintegration_params, static_initialisation
from marvo.odometry.keyframes import KeyframeLog, make_constraint
from marvo.odometry.outputs import interpolate_poses, write_jsonl, write_poses_tum
from marvo.odometry.preprocess import preprocessor_for
from marvo.odometry.sensors import camera_calibration, depth_sensor, imu_gaps, imu_noise, lens_distortion
from marvo.odometry.smoother import KeyframeEstimate, KeyframeSmoother

log = logging.getLogger("marvo.odometry")

#: The odometry's default matcher: `orb` (on CLAHE frames) until the learned matcher meets the odometry's
#: targets in `marvo bench vo` (docs/odometry.md has the measurements); `--matcher marvo` runs PARA-LoFTR.
DEFAULT_MATCHER = "orb"


#: learned (detector-free) matchers as the odometry runs them: each frame is encoded once and its encoding
#: reused when it becomes the keyframe, and at most ``learned.max_matches`` coarse matches are refined
LEARNED_MATCHERS = ("marvo", "marvo-nophys", "loftr")


def load_matcher(name: str | None, cfg: LearnedFrontendConfig | None = None):
    """The named matcher (default ``DEFAULT_MATCHER``) with the options the odometry runs it with."""
    from marvo.matching import get_matcher

    cfg = cfg or LearnedFrontendConfig()
    name = (name or DEFAULT_MATCHER).lower()
    if name not in LEARNED_MATCHERS:
        return get_matcher(name)
    try:
        return get_matcher(name, encode_separately=True, max_matches=cfg.max_matches)
    except MarvoError as err:
        raise MarvoError(f"{err}; or run the classical front end with --matcher orb") from err


def frontend_config(matcher, cfg: OdometryConfig | None = None) -> FrontendConfig:
    """The front end's settings for ``matcher``: learned matchers match only when a keyframe may be due."""
    cfg = cfg or OdometryConfig()
    if getattr(matcher, "name", "") in LEARNED_MATCHERS:
        return replace(cfg.frontend, max_skipped_frames=cfg.learned.max_skipped_frames)
    return cfg.frontend


class _Faults:
    """One warning per fault: counts them for the summary and log."""

    def __init__(self):
        self.counts: dict[str, int] = {}

    def warn(self, kind: str, message: str, *args) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        log.warning(message, *args)


def _read_frame(seq: Sequence, i: int, faults: _Faults, prepare) -> np.ndarray | None:
    try:
        return prepare(seq.image(i))
    except (MarvoError, OSError, ValueError) as err:
        faults.warn("unreadable_image", "frame %d unreadable (%s); its pose comes from IMU/pressure and its neighbours", i, err)
        return None


def run_sequence(sequence_path, out_dir, matcher=None, use_imu: bool | None = None, use_pressure: bool | None = None,
                 use_pgo: bool | None = None, viz: bool = False, progress: bool = True, calibration=(),
                 time_offset_s: float | None = None, config: OdometryConfig | None = None) -> dict:
    """Run the odometry on ``sequence_path`` and write the run folder ``out_dir``.

    ``config`` holds every tunable (default ``OdometryConfig()``); ``matcher``, ``use_imu``, ``use_pressure``
    and ``use_pgo`` override its ``matcher``, ``imu``, ``pressure`` and ``pgo`` when given.

    ``calibration``: files that replace the sequence's own camera or IMU calibration (Kalibr camchain or
    imu YAML, or EuRoC sensor.yaml; ``read_calibration``). ``time_offset_s`` replaces the camera's
    ``timeshift_cam_imu``: a frame stamped t was taken at t + offset on the IMU's clock, and the outputs
    are stamped on that clock.

    Writes trajectory.tum (camera in world for every frame), keyframes.tum, pose_graph.g2o (SE(3)),
    pose_graph_se2.g2o, log.jsonl and summary.json; with ground truth also metrics.json and plots.
    Returns the summary dict (with ``metrics`` when ground truth exists).
    """
    # weights that do not load, or an output folder that cannot be written, stop the run before any frame
    cfg = config or OdometryConfig()
    overrides = {k: v for k, v in (("matcher", matcher), ("imu", use_imu), ("pressure", use_pressure), ("pgo", use_pgo))
                 if v is not None}
    cfg = replace(cfg, **overrides)
    validate_config(cfg)
    out = Path(out_dir)
    created = not out.exists()
    writable_dir(out)
    started = time.time()
    try:
        with Sequence.open(sequence_path) as seq:
            apply_calibration(seq, calibration, time_offset_s)
            matcher_obj = load_matcher(cfg.matcher or None, cfg.learned)
            summary = _run(seq, sequence_path, out, cfg, matcher_obj, viz, progress)
    except BaseException:
        if created and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # a failed run leaves no empty folder behind
        raise
    # outputs an earlier run wrote here and this one did not (metrics.json, plots) would read as this run's
    stale = remove_stale(out, RUN_OUTPUTS, started)
    if stale:
        log.info("removed %s left by an earlier run in %s", ", ".join(stale), out)
    return summary


def apply_calibration(seq: Sequence, files=(), time_offset_s: float | None = None) -> None:
    """Replace ``seq``'s camera and IMU calibration by those in ``files`` (``io.calibration.read_calibration``),
    and its camera-IMU time offset by ``time_offset_s`` when given."""
    from dataclasses import replace

    from marvo.io.calibration import MAX_TIME_OFFSET_S, read_calibration

    for path in files:
        cam, imu = read_calibration(path)
        if cam is not None:
            if tuple(cam.resolution) != tuple(seq.cam0.resolution):
                raise MarvoError(f"{path}: a {cam.width}x{cam.height} calibration, but {seq.root} holds "
                                 f"{seq.cam0.width}x{seq.cam0.height} frames; calibrate at the recorded resolution")
            seq.cam0 = replace(cam, rate_hz=cam.rate_hz or seq.cam0.rate_hz)
        if imu is not None:
            seq.imu_params = imu
    if time_offset_s is not None:
        if not np.isfinite(time_offset_s) or abs(time_offset_s) > MAX_TIME_OFFSET_S:
            raise MarvoError(f"--time-offset {time_offset_s:g}: a camera-IMU offset is seconds, at most "
                             f"{MAX_TIME_OFFSET_S:g} in size; is it in ms?")
        seq.cam0 = replace(seq.cam0, time_offset_s=float(time_offset_s))


def _overlap(t_sensor: np.ndarray, t_camera: np.ndarray) -> float:
    """Share of the camera's time span that a sensor log's span covers (1 for a one-frame sequence inside it)."""
    lo, hi = max(t_sensor[0], t_camera[0]), min(t_sensor[-1], t_camera[-1])
    span = t_camera[-1] - t_camera[0]
    if span <= 0:
        return float(t_sensor[0] <= t_camera[0] <= t_sensor[-1])
    return float(max(hi - lo, 0.0) / span)


#: every file a run may write into its folder
RUN_OUTPUTS = ("trajectory.tum", "keyframes.tum", "pose_graph.g2o", "pose_graph_se2.g2o", "pose_graph_se2_aside.txt",
               "log.jsonl", "summary.json", "metrics.json", "top_view.png", "depth.png", "error.png")


def _run(seq: Sequence, sequence_path, out: Path, cfg: OdometryConfig, matcher_obj, viz, progress) -> dict:
    use_imu, use_pressure, use_pgo = cfg.imu, cfg.pressure, cfg.pgo
    K, T_bs, width, height = camera_calibration(seq)
    lens = lens_distortion(seq)
    faults = _Faults()
    n_frames = len(seq)
    if n_frames == 0:
        raise MarvoError(f"{sequence_path}: the sequence has no camera frames; check cam0/data.csv")
    # the frames on the IMU's clock (Kalibr's timeshift_cam_imu): every output is stamped on it
    offset_ns = int(round(float(getattr(seq.cam0, "time_offset_s", 0.0)) * 1e9))
    frame_ns = seq.timestamps_ns.astype(np.int64) + offset_ns
    times = frame_ns.astype(np.float64) * 1e-9

    noise = imu_noise(seq) if use_imu else None
    if use_imu and noise is None:
        faults.warn("missing_imu", "%s has no IMU log: running without IMU (visual-barometric, scale from pressure only)", sequence_path)
    covered = _overlap(seq.imu[:, 0] * 1e-9, times) if noise is not None else 1.0
    if covered < 0.5:
        faults.warn("imu_not_overlapping", "%s: the IMU log covers %.0f %% of the camera's time span (wrong time "
                    "unit or clock?): running without IMU", sequence_path, 100 * covered)
        noise = None
    depth = depth_sensor(seq, cfg.depth) if use_pressure else None
    if use_pressure and depth is None:
        faults.warn("missing_pressure", "%s has no pressure log: running without the depth factor", sequence_path)
    covered = _overlap(depth.t, times) if depth is not None else 1.0
    if covered < 0.5:
        faults.warn("pressure_not_overlapping", "%s: the pressure log covers %.0f %% of the camera's time span "
                    "(wrong time unit or clock?): running without the depth factor", sequence_path, 100 * covered)
        depth = None
    if noise is not None:
        for a, b in imu_gaps(seq.imu, noise.rate_hz):
            faults.warn("imu_gap", "IMU gap of %.2f s at t=%.2f s: the state is propagated across it with grown covariance", b - a, a)
    if depth is not None:
        for a, b in depth.spike_events():
            faults.warn("pressure_spike", "pressure spike at t=%.2f-%.2f s: readings ignored (Huber-robust depth factor)", a, b)

    prepare = preprocessor_for(matcher_obj)
    tracker = KeyframeTracker(matcher_obj, K, width, height, frontend_config(matcher_obj, cfg), lens=lens)
    smoother = KeyframeSmoother(T_bs, preintegration_params(noise) if noise is not None else None,
                                depth.lever_arm if depth is not None else None, cfg.smoother)
    kf = KeyframeLog(constraint_cfg=cfg.constraints)
    frame_state = np.full(n_frames, LOST, dtype=object)
    thumbs = []
    gyro = GyroRotation(seq.imu) if noise is not None else None
    R_bs = T_bs[:3, :3]
    R_bi = noise.T_BS[:3, :3] if noise is not None else np.eye(3)  # body <- IMU axes

    t_wall = time.perf_counter()
    bar = progress_bar(total=n_frames, desc="marvo run", unit="frame", disable=not progress, dynamic_ncols=True)
    lost_run = False
    k = -1
    skipped: list[int] = []  # frames not matched since the last match: they take its tracking state
    last_state = None
    matched = 0
    cost_s = {"read": 0.0, "match": 0.0, "two_view": 0.0, "backend": 0.0}  # wall seconds per stage
    for i in range(n_frames):
        t = float(times[i])
        last = i == n_frames - 1
        if k >= 0 and not last and not tracker.wants_match(t, last_state):
            skipped.append(i)
            bar.update(1)
            continue
        t_read = time.perf_counter()
        image = _read_frame(seq, i, faults, prepare)
        cost_s["read"] += time.perf_counter() - t_read
        if k < 0:
            if image is not None:
                k = 0
                _initialise(smoother, seq, noise, depth, T_bs, t, faults)
                tracker.set_keyframe(image, t, k)
                if gyro is not None:
                    gyro.reset(t, smoother.estimates[0].bias.gyroscope())
                kf.add(k, i, t, FrameTrack(state="ok"), None, smoother)
                thumbs.append(_thumbnail(image))
                frame_state[i] = "ok"
            bar.update(1)
            continue
        R_prior = None
        if gyro is not None:
            # gyro rotation keyframe -> frame, in camera axes as the tracker wants it (X_frame = R X_kf + t)
            R_b = R_bi @ gyro.advance(t) @ R_bi.T
            R_prior = (R_bs.T @ R_b @ R_bs).T
        t_track = time.perf_counter()
        track = tracker.track(image, R_prior) if image is not None else FrameTrack(state=LOST)
        matched += image is not None
        cost_s["match"] += track.match_ms * 1e-3
        cost_s["two_view"] += time.perf_counter() - t_track - track.match_ms * 1e-3
        frame_state[i] = track.state
        frame_state[skipped] = track.state
        skipped.clear()
        last_state = track.state
        if track.state == LOST and not lost_run:
            faults.warn("tracking_lost", "visual tracking lost at t=%.2f s (frame %d): IMU and pressure carry the state", t, i)
        elif track.state != LOST and lost_run:
            log.info("visual tracking re-initialised at t=%.2f s (frame %d)", t, i)
        lost_run = track.state == LOST
        if tracker.keyframe_due(track, t) or (last and image is not None) or (last and t > kf.times[-1]):
            k += 1
            pim = None
            if noise is not None:
                pim = smoother.new_preintegration()
                preintegrate(pim, seq.imu, kf.times[-1], t)
            # the track is against the tracker's keyframe, which is older than k - 1 after an unreadable frame
            ref = tracker.kf_id
            u_pred = _predicted_camera_motion(smoother, pim, T_bs) if pim is not None and ref == k - 1 else None
            cons = make_constraint(track, ref, k, kf, K, tracker.cfg, u_predicted=u_pred)
            z = depth.z_at(t) if depth is not None else None
            t0 = time.perf_counter()
            smoother.add_keyframe(k, t, pim, [cons] if cons is not None else [], z_meas=z,
                                  z_sigma=depth.sigma if depth is not None else 0.05)
            backend_ms = (time.perf_counter() - t0) * 1e3
            cost_s["backend"] += backend_ms * 1e-3
            kf.add(k, i, t, track, cons, smoother, backend_ms=backend_ms)
            if image is not None:
                tracker.set_keyframe(image, t, k, last_track=track)
                if gyro is not None:
                    gyro.reset(t, smoother.estimates[k].bias.gyroscope())
            thumbs.append(_thumbnail(image) if image is not None else None)
        elapsed = time.perf_counter() - t_wall
        # refresh=False: the bar redraws at its own mininterval (one line per 10 s in a log file)
        bar.set_postfix(rtf=f"{(t - times[0]) / max(elapsed, 1e-9):.2f}", kf=k + 1, state=track.state, refresh=False)
        bar.update(1)
    bar.close()
    if k < 0:
        raise MarvoError(f"{sequence_path}: no camera frame could be read; check cam0/data/")
    t_loops = time.perf_counter()
    loops, pgo_info, frame_T = _close_loops_and_write(out, seq, kf, smoother, T_bs, thumbs, matcher_obj, K, prepare,
                                                      depth, times, frame_ns, cfg, lens)
    cost_s["loops_pgo_and_outputs"] = time.perf_counter() - t_loops
    wall_s = time.perf_counter() - t_wall

    duration = float(times[-1] - times[0]) if n_frames > 1 else 0.0
    backend = np.array(kf.backend_ms) if kf.backend_ms else np.zeros(1)
    states = {s: int(np.sum(frame_state == s)) for s in ("ok", "degraded", "lost")}
    summary = {
        "sequence": str(sequence_path), "frames": n_frames, "keyframes": len(kf.ids),
        "matcher": getattr(matcher_obj, "name", cfg.matcher or DEFAULT_MATCHER), "imu": noise is not None, "pressure": depth is not None,
        "pgo": pgo_info, "loops": len(loops), "wall_s": wall_s, "duration_s": duration,
        "real_time_factor": duration / max(wall_s, 1e-9),
        "backend_ms_p50": float(np.percentile(backend, 50)), "backend_ms_p95": float(np.percentile(backend, 95)),
        "tracking": states, "faults": faults.counts, "matched_frames": matched,
        "camera": {"distortion_model": seq.cam0.distortion_model if lens is not None else "none",
                   "distortion": [float(v) for v in seq.cam0.distortion] if lens is not None else [],
                   "time_offset_s": offset_ns * 1e-9},
        "cost_ms_per_frame": {key: 1e3 * v / n_frames for key, v in cost_s.items()},
        "config": config_to_dict(cfg),
    }
    if seq.groundtruth is not None:
        from marvo.eval.report import write_run_report  # eval sits above odometry: imported only here, at the end

        try:
            summary["metrics"] = write_run_report(out, seq)
        except MarvoError as err:
            # e.g. a 1-frame sequence, or ground truth that does not overlap the frames: the run stands
            faults.warn("no_metrics", "no metrics.json: %s", err)
    elif viz:
        from marvo.eval.report import plot_run

        summary["plots"] = plot_run(out, times, frame_T)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def _close_loops_and_write(out: Path, seq: Sequence, kf: KeyframeLog, smoother: KeyframeSmoother, T_bs, thumbs,
                           matcher, K, prepare, depth, times, frame_ns, cfg: OdometryConfig, lens=None):
    """Loop closures and pose-graph optimisation over the keyframes, then the trajectory files.

    Returns (loops, what the PGO did, every frame's camera pose (N,4,4)).
    """
    from marvo.odometry.loop_closure import detect_loops
    from marvo.odometry.pose_graph import build_pose_graph, optimise_pose_graph, write_pose_graphs

    kf_T_cam = np.array([(smoother.estimates[j].pose.compose(gtsam.Pose3(T_bs))).matrix() for j in kf.ids])
    kf_t = np.array(kf.times)
    loops, pgo_info = [], {"method": None}
    if cfg.pgo and len(kf.ids) > 2:
        loops = detect_loops(seq, kf, kf_T_cam, thumbs, matcher, K, cfg=cfg.loops, prepare=prepare, lens=lens)
        if loops:
            graph = build_pose_graph(kf.ids, kf_T_cam, loops, cfg.pose_graph)
            kf_T_cam, pgo_info = optimise_pose_graph(graph, _kf_depths(depth, kf_t), T_bs, depth)
    # the written graph holds the final estimates, so RL-PGO starts from what this run reports
    write_pose_graphs(out, build_pose_graph(kf.ids, kf_T_cam, loops, cfg.pose_graph))
    frame_T = interpolate_poses(kf_t, kf_T_cam, times)
    # the frames' own integer times, written exactly (keyframe times are frame times)
    write_poses_tum(out / "trajectory.tum", times, frame_T, frame_ns)
    write_poses_tum(out / "keyframes.tum", kf_t, kf_T_cam, frame_ns[np.clip(np.searchsorted(times, kf_t), 0, len(times) - 1)])
    write_jsonl(out / "log.jsonl", kf.rows)
    return loops, pgo_info, frame_T


def _predicted_camera_motion(smoother: KeyframeSmoother, pim, T_bs: np.ndarray) -> np.ndarray:
    """IMU-predicted position of the new keyframe's camera in the last keyframe's camera (metres)."""
    prev = smoother.estimates[smoother.last_keyframe]
    nav = pim.predict(gtsam.NavState(prev.pose, prev.velocity), prev.bias)
    Tbs = gtsam.Pose3(T_bs)
    return np.asarray(prev.pose.compose(Tbs).between(nav.pose().compose(Tbs)).translation())


def _kf_depths(depth, kf_t):
    if depth is None:
        return None
    return [depth.z_at(t) for t in kf_t]


def _thumbnail(image: np.ndarray) -> np.ndarray:
    """A 32x24 zero-mean unit-norm grayscale thumbnail: the appearance descriptor for loop candidates."""
    import cv2

    g = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    small = cv2.resize(g, (32, 24), interpolation=cv2.INTER_AREA).astype(np.float32).ravel()
    small -= small.mean()
    return small / max(float(np.linalg.norm(small)), 1e-6)


def _initialise(smoother: KeyframeSmoother, seq: Sequence, noise, depth, T_bs, t: float, faults: _Faults) -> None:
    """First keyframe: attitude and gyro bias from a still IMU window, position z from pressure."""
    bias = gtsam.imuBias.ConstantBias()
    moving = False
    if noise is not None:
        init = static_initialisation(seq.imu, t, R_bi=noise.T_BS[:3, :3])
        if not init.low_motion:
            faults.warn("no_static_window", "no still IMU window near t=%.2f s: gravity taken from the stillest second (%.2f-%.2f s)",
                        t, *init.window)
        R_wb = init.R_wb
        # a still window's mean gyro is the bias; a moving one's is mostly the turn rate, so the bias
        # then starts at zero and is left to the smoother (with a wider prior)
        if init.low_motion:
            bias = gtsam.imuBias.ConstantBias(np.zeros(3), init.gyro_bias)
        else:
            moving = True
    else:
        # without an IMU the body is assumed level at the start: there is no gravity to tell otherwise
        R_wb = np.eye(3)
    z = depth.z_at(t, half_window=0.5) if depth is not None else None
    p = np.array([0.0, 0.0, 0.0 if z is None else z])
    if z is not None:
        p[2] -= (R_wb @ depth.lever_arm)[2]
    est = KeyframeEstimate(t=t, pose=gtsam.Pose3(gtsam.Rot3(R_wb), p), velocity=np.zeros(3), bias=bias)
    smoother.initialise(0, est, z_meas=z, z_sigma=depth.sigma if depth is not None else 0.05, moving=moving)


def run_command(sequence, out, matcher=None, no_imu=False, no_pressure=False, no_pgo=False, viz=False,
                calibration=(), time_offset=None, config=None) -> int:
    """CLI handler of ``marvo run``: ``--config`` settings, with the flags given on the command line over them."""
    from marvo.odometry.config import read_config

    logging.basicConfig(level=logging.INFO, format="marvo: %(levelname)s: %(message)s")
    cfg = read_config(config) if config is not None else None
    summary = run_sequence(sequence, out, matcher=matcher, use_imu=False if no_imu else None,
                           use_pressure=False if no_pressure else None, use_pgo=False if no_pgo else None, viz=viz,
                           calibration=calibration or (), time_offset_s=time_offset, config=cfg)
    msg = (f"{summary['frames']} frames, {summary['keyframes']} keyframes, {summary['loops']} loops, "
           f"real-time factor {summary['real_time_factor']:.2f}, back end p95 {summary['backend_ms_p95']:.1f} ms")
    if "metrics" in summary:
        m = summary["metrics"]
        from marvo.eval.trajectory import format_metrics

        msg += f"; {format_metrics(m)}"
    print(f"marvo run: {msg}; outputs in {out}")
    return 0
