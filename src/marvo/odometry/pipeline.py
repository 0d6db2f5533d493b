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

import numpy as np

from marvo.errors import MarvoError
from marvo.io.atomic import atomic_write_text, remove_stale, writable_dir
from marvo.io.progress import progress_bar
from marvo.io.sequence import Sequence
from marvo.odometry.config import OdometryConfig, config_to_dict, validate_config
# the matcher the odometry runs by default, and how it runs learned ones, are the estimator's
from marvo.odometry.estimator import DEFAULT_MATCHER, LEARNED_MATCHERS, Faults, Odometry, frontend_config, load_matcher  # noqa: F401
from marvo.odometry.outputs import write_jsonl, write_keyframe_states, write_poses_tum
from marvo.odometry.sensors import camera_calibration, depth_sensor, imu_gaps, imu_noise, lens_distortion

log = logging.getLogger("marvo.odometry")

def run_sequence(sequence_path, out_dir, matcher=None, use_imu: bool | None = None, use_pressure: bool | None = None,
                 use_pgo: bool | None = None, use_vision: bool | None = None, viz: bool = False, progress: bool = True, calibration=(),
                 time_offset_s: float | None = None, config: OdometryConfig | None = None, report=None) -> dict:
    """Run the odometry on ``sequence_path`` and write the run folder ``out_dir``.

    ``report(out, seq, frame_t, frame_T, viz) -> dict`` (``eval.report.run_report``: metrics against ground
    truth, plots) adds to the summary; the odometry itself writes no evaluation. ``config`` holds every
    tunable (default ``OdometryConfig()``); ``matcher``, ``use_imu``, ``use_pressure``, ``use_pgo`` and
    ``use_vision`` override its ``matcher``, ``imu``, ``pressure``, ``pgo`` and ``vision`` when given.

    ``calibration``: files that replace the sequence's own camera or IMU calibration (Kalibr camchain or
    imu YAML, or EuRoC sensor.yaml; ``read_calibration``). ``time_offset_s`` replaces the camera's
    ``timeshift_cam_imu``: a frame stamped t was taken at t + offset on the IMU's clock, and the outputs
    are stamped on that clock.

    Writes trajectory.tum (camera in world for every frame), keyframes.tum, pose_graph.g2o (SE(3)),
    pose_graph_se2.g2o, log.jsonl and summary.json; ``report`` adds metrics.json and plots. Returns the
    summary dict (with what ``report`` added: ``metrics`` when ground truth exists).
    """
    # weights that do not load, or an output folder that cannot be written, stop the run before any frame
    cfg = config or OdometryConfig()
    overrides = {k: v for k, v in (("matcher", matcher), ("imu", use_imu), ("pressure", use_pressure), ("pgo", use_pgo),
                                   ("vision", use_vision)) if v is not None}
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
            summary = _run(seq, sequence_path, out, cfg, matcher_obj, viz, progress, report)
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
RUN_OUTPUTS = ("trajectory.tum", "keyframes.tum", "keyframe_states.csv", "pose_graph.g2o", "pose_graph_se2.g2o", "pose_graph_se2_aside.txt",
               "log.jsonl", "summary.json", "metrics.json", "top_view.png", "depth.png", "error.png")


def _run(seq: Sequence, sequence_path, out: Path, cfg: OdometryConfig, matcher_obj, viz, progress, report) -> dict:
    """``run_sequence``'s loop: the sequence-level sensor checks, then the logs and the frames fed to
    ``Odometry``, then the reports."""
    camera_calibration(seq)  # a calibration no camera has stops the run here, naming the file
    n_frames = len(seq)
    if n_frames == 0:
        raise MarvoError(f"{sequence_path}: the sequence has no camera frames; check cam0/data.csv")
    faults = Faults()
    # the frames on the IMU's clock (Kalibr's timeshift_cam_imu): every output is stamped on it
    times = (seq.timestamps_ns.astype(np.int64) + seq.cam0.time_offset_ns).astype(np.float64) * 1e-9

    noise = imu_noise(seq) if cfg.imu else None
    if cfg.imu and noise is None:
        faults.warn("missing_imu", "%s has no IMU log: running without IMU (visual-barometric, scale from pressure only)", sequence_path)
    covered = _overlap(seq.imu[:, 0] * 1e-9, times) if noise is not None else 1.0
    if covered < 0.5:
        faults.warn("imu_not_overlapping", "%s: the IMU log covers %.0f %% of the camera's time span (wrong time "
                    "unit or clock?): running without IMU", sequence_path, 100 * covered)
        noise = None
    depth = depth_sensor(seq, cfg.depth) if cfg.pressure else None
    if cfg.pressure and depth is None:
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
    odo = Odometry(cfg, seq.cam0, imu=noise, pressure=seq.pressure_params if depth is not None else None,
                   matcher=matcher_obj, image_source=seq.image, lens=lens_distortion(seq), faults=faults)
    # offline: the whole logs first, so every keyframe sees the readings around it
    if noise is not None:
        odo.step(imu=(seq.imu[:, 0], seq.imu[:, 1:4], seq.imu[:, 4:7]))
    if depth is not None:
        odo.step(pressure=(seq.pressure[:, 0], seq.pressure[:, 1]))

    bar = progress_bar(total=n_frames, desc="marvo run", unit="frame", disable=not progress, dynamic_ncols=True)
    t_wall = time.perf_counter()
    interrupted = None
    try:
        for i, t_ns in enumerate(seq.timestamps_ns):
            est = odo.step(frame=(int(t_ns), lambda i=i: seq.image(i)))
            elapsed = time.perf_counter() - t_wall
            # refresh=False: the bar redraws at its own mininterval (one line per 10 s in a log file)
            bar.set_postfix(rtf=f"{(times[i] - times[0]) / max(elapsed, 1e-9):.2f}", kf=est.keyframe + 1,
                            state=est.state, refresh=False)
            bar.update(1)
    except KeyboardInterrupt:
        # an interrupted run keeps its work: the frames so far get poses and the reports are written (without
        # loop closures, which would keep the user waiting), then the interrupt goes on to the caller
        interrupted = len(odo.frame_t)
        odo.cfg = replace(odo.cfg, pgo=False)
        log.warning("interrupted at frame %d of %d: writing the trajectory of the frames so far", interrupted, n_frames)
    bar.close()
    if odo.k < 0:
        if interrupted is not None:
            raise KeyboardInterrupt
        raise MarvoError(f"{sequence_path}: no camera frame could be read; check cam0/data/")
    result = odo.finish()
    t_out = time.perf_counter()
    write_outputs(out, result, cfg)
    summary = {"sequence": str(sequence_path), **result.summary}
    out_s = time.perf_counter() - t_out
    summary["cost_ms_per_frame"]["outputs"] = 1e3 * out_s / n_frames
    summary["wall_s"] += out_s  # the wall time counts the reports too
    summary["real_time_factor"] = summary["duration_s"] / max(summary["wall_s"], 1e-9)
    summary["camera"] = {"distortion_model": seq.cam0.distortion_model if odo.lens is not None else "none",
                         "distortion": [float(v) for v in seq.cam0.distortion] if odo.lens is not None else [],
                         "time_offset_s": odo.offset_ns * 1e-9}
    summary["config"] = config_to_dict(odo.cfg)  # as it ran: an interrupt switches the loop search off
    if report is not None:
        try:
            summary.update(report(out, seq, result.frame_t, result.frame_T, viz))
        except MarvoError as err:
            # e.g. a 1-frame sequence, or ground truth that does not overlap the frames: the run stands
            faults.warn("no_metrics", "no metrics.json: %s", err)
    summary["faults"] = faults.counts
    if interrupted is not None:
        summary["interrupted_at_frame"] = interrupted
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    if interrupted is not None:
        raise KeyboardInterrupt
    return summary


def write_outputs(out: Path, result, cfg: OdometryConfig) -> None:
    """The run folder's trajectory files, pose graphs and keyframe log from ``Odometry.finish``'s result."""
    from marvo.odometry.pose_graph import build_pose_graph, write_pose_graphs

    # the written graph holds the final estimates, so RL-PGO starts from what this run reports
    write_pose_graphs(out, build_pose_graph(result.kf_ids, result.kf_T, result.loops, cfg.pose_graph))
    # the frames' own integer times, written exactly (keyframe times are frame times)
    write_poses_tum(out / "trajectory.tum", result.frame_t, result.frame_T, result.frame_ns)
    kf_ns = result.frame_ns[np.asarray(result.kf_frames, int)]
    write_poses_tum(out / "keyframes.tum", result.kf_t, result.kf_T, kf_ns)
    write_jsonl(out / "log.jsonl", result.log_rows)
    if result.kf_states is not None:
        write_keyframe_states(out / "keyframe_states.csv", kf_ns, result.kf_states)
