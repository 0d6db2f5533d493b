"""``marvo run`` end to end on small exact dives (flat textured floor, 160x120), with faults injected."""
import json
import logging

import numpy as np
import pytest
import torch

from marvo.cli import main
from marvo.io.trajectory import read_tum
from marvo.eval.report import run_with_report as run_sequence  # the run and its evaluation

from odometry.planar_dive import write_dive

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def clean_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("dive")
    seq = write_dive(root / "seq", seconds=7.0)
    out = root / "out"
    rc = main(["run", str(seq), "--out", str(out), "--matcher", "orb"])
    return seq, out, rc


def test_run_writes_a_pose_per_frame_and_beats_error_bound(clean_run):
    seq, out, rc = clean_run
    assert rc == 0
    t, xyz, q = read_tum(out / "trajectory.tum")
    frames = len(list((seq / "mav0" / "cam0" / "data").glob("*.png")))
    assert len(t) == frames == 70
    assert np.all(np.isfinite(xyz)) and np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    m = json.loads((out / "metrics.json").read_text())
    # a 2.5 m path: the SE(3) ATE must stay under 5 % of it, the depth within 3x the 5 mm pressure noise
    assert m["ate_se3_m"] < 0.05 * m["path_length_m"], m
    assert m["vertical_rmse_m"] < 0.015, m
    for name in ("keyframes.tum", "pose_graph.g2o", "pose_graph_se2.g2o", "log.jsonl", "top_view.png", "depth.png"):
        assert (out / name).stat().st_size > 0
    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert {"matches", "inliers", "covariance_scale", "backend_ms", "state"} <= set(rows[1])
    kt, _, _ = read_tum(out / "keyframes.tum")
    assert len(kt) == len(rows)


def test_pose_graph_file_has_a_vertex_per_keyframe(clean_run):
    from marvo.io.posegraph import read_pose_graph

    _, out, _ = clean_run
    g = read_pose_graph(out / "pose_graph.g2o")
    kt, kxyz, _ = read_tum(out / "keyframes.tum")
    assert g.num_poses == len(kt)
    np.testing.assert_allclose(g.poses[:, :3], kxyz, atol=1e-6)
    g2 = read_pose_graph(out / "pose_graph_se2.g2o")
    np.testing.assert_allclose(g2.poses[:, :2], kxyz[:, :2], atol=1e-6)


def test_faults_keep_the_run_going_with_one_warning_each(tmp_path, caplog):
    seq = write_dive(tmp_path / "seq", seconds=8.0, blackout=(5.0, 5.6), truncate_frame=30,
                     imu_gap=(6.5, 6.9), pressure_spikes=3)
    with caplog.at_level(logging.WARNING, logger="marvo"):
        summary = run_sequence(seq, tmp_path / "out", matcher="orb", progress=False)
    t, xyz, _ = read_tum(tmp_path / "out" / "trajectory.tum")
    assert len(t) == 80 and np.all(np.isfinite(xyz))
    faults = summary["faults"]
    assert faults["unreadable_image"] == 1
    assert faults["imu_gap"] == 1
    assert faults["pressure_spike"] == 3
    assert faults["tracking_lost"] >= 1
    assert summary["tracking"]["lost"] >= 6  # the blacked-out frames are reported, not hidden
    text = caplog.text
    assert "frame 30 unreadable" in text and "IMU gap" in text and "pressure spike" in text
    # IMU and pressure carried the state: still a bounded error
    assert summary["metrics"]["ate_se3_m"] < 0.15 * summary["metrics"]["path_length_m"]
    assert summary["metrics"]["vertical_rmse_m"] < 0.03


@pytest.mark.parametrize("missing", ["imu", "pressure"])
def test_missing_sensor_runs_with_a_warning(tmp_path, caplog, missing):
    seq = write_dive(tmp_path / "seq", seconds=5.0, with_imu=missing != "imu", with_pressure=missing != "pressure")
    with caplog.at_level(logging.WARNING, logger="marvo"):
        summary = run_sequence(seq, tmp_path / "out", matcher="orb", use_pgo=False, progress=False)
    assert summary["faults"][f"missing_{missing}"] == 1
    t, xyz, _ = read_tum(tmp_path / "out" / "trajectory.tum")
    assert len(t) == 50 and np.all(np.isfinite(xyz))
    # up to scale without IMU, metric with it
    key = "ate_sim3_m" if missing == "imu" else "ate_se3_m"
    assert summary["metrics"][key] < 0.15 * summary["metrics"]["path_length_m"]


def test_missing_calibration_is_a_one_line_error(tmp_path, capsys):
    seq = write_dive(tmp_path / "seq", seconds=1.0)
    (seq / "mav0" / "cam0" / "sensor.yaml").unlink()
    rc = main(["run", str(seq), "--out", str(tmp_path / "out"), "--matcher", "orb"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and "sensor.yaml" in err


def test_output_that_cannot_be_written_fails_before_any_work_and_leaves_nothing(tmp_path, capsys):
    seq = write_dive(tmp_path / "seq", seconds=1.0)
    (tmp_path / "file").write_text("x")
    assert main(["run", str(seq), "--out", str(tmp_path / "file"), "--matcher", "orb"]) == 2
    assert "is an existing file" in capsys.readouterr().err
    # a run that fails (here: no calibration) leaves no empty output folder behind
    (seq / "mav0" / "cam0" / "sensor.yaml").unlink()
    assert main(["run", str(seq), "--out", str(tmp_path / "new" / "out"), "--matcher", "orb"]) == 2
    assert not (tmp_path / "new" / "out").exists()


def test_a_rerun_removes_what_an_earlier_run_left_and_it_did_not_write(tmp_path):
    """metrics.json and error.png of a run with ground truth do not survive a rerun without it."""
    import os
    import shutil

    seq = write_dive(tmp_path / "seq", seconds=0.3)
    out = tmp_path / "out"
    out.mkdir()
    for name in ("metrics.json", "error.png", "notes.txt"):
        (out / name).write_text("old")
        os.utime(out / name, (1e9, 1e9))
    shutil.rmtree(seq / "mav0" / "state_groundtruth_estimate0")
    run_sequence(seq, out, matcher="orb", progress=False)
    assert not (out / "metrics.json").exists() and not (out / "error.png").exists()
    assert (out / "notes.txt").read_text() == "old" and (out / "trajectory.tum").is_file()  # not ours: kept


@pytest.mark.parametrize("sensor, flag", [("imu0", "imu"), ("pressure0", "pressure")])
def test_a_sensor_log_off_the_camera_clock_is_left_out_and_said(tmp_path, sensor, flag):
    """IMU or pressure stamped on another clock (here 1000 s late) covers none of the frames: the run goes on
    without it and summary.json says so, instead of claiming to have used it."""
    seq = write_dive(tmp_path / "seq", seconds=1.0)
    path = seq / "mav0" / sensor / "data.csv"
    lines = path.read_text().splitlines()
    shifted = [ln if ln.startswith("#") else ",".join([str(int(ln.split(",")[0]) + 10**12)] + ln.split(",")[1:]) for ln in lines]
    path.write_text("\n".join(shifted) + "\n")
    summary = run_sequence(seq, tmp_path / "out", matcher="orb", progress=False)
    assert summary[flag] is False and summary["faults"][f"{flag}_not_overlapping"] == 1
    other = {"imu": "pressure", "pressure": "imu"}[flag]
    assert summary[other] is True


@pytest.mark.parametrize("seconds, frames", [(0.1, 1), (0.3, 3)])
def test_tiny_sequences_still_get_poses(tmp_path, seconds, frames):
    """One frame, or three of a resting vehicle: poses written, metrics skipped with a warning."""
    seq = write_dive(tmp_path / "seq", seconds=seconds)
    summary = run_sequence(seq, tmp_path / "out", matcher="orb", progress=False)
    t, xyz, _ = read_tum(tmp_path / "out" / "trajectory.tum")
    assert len(t) == frames and np.all(np.isfinite(xyz))
    assert summary["faults"]["no_metrics"] == 1 and "metrics" not in summary


def test_the_learned_default_front_end_tracks_a_dive_end_to_end_and_skips_frames(tmp_path):
    """The default front end, PARA-LoFTR as the odometry runs it (each frame encoded once, matches capped,
    frames skipped while no keyframe is due), on the 160x120 flat-floor dive."""
    seq = write_dive(tmp_path / "seq", seconds=6.0)
    summary = run_sequence(seq, tmp_path / "out", use_pgo=False, progress=False)
    m = summary["metrics"]
    assert summary["matcher"] == "marvo"
    assert summary["tracking"]["lost"] <= 2 and summary["tracking"]["ok"] + summary["tracking"]["degraded"] >= 58
    assert m["ate_se3_m"] < 0.05 * m["path_length_m"], m
    assert m["vertical_rmse_m"] < 0.015, m
    # frames were skipped, and every frame still has a pose and a state
    assert 10 <= summary["matched_frames"] < 55
    assert sum(summary["tracking"].values()) == 60
    assert {"read", "match", "two_view", "backend", "loops_and_pgo", "outputs"} <= set(summary["cost_ms_per_frame"])


def test_learned_weights_that_do_not_load_stop_the_run_before_any_frame(tmp_path, capsys, monkeypatch):
    from marvo.matching import weights

    seq = write_dive(tmp_path / "seq", seconds=1.0)
    broken = tmp_path / "marvo-small.pt"
    broken.write_bytes(b"PK\x03\x04 truncated")
    monkeypatch.setattr(weights, "shipped_path", lambda model, preset: broken)
    rc = main(["run", str(seq), "--out", str(tmp_path / "out")])  # the default front end is the learned one
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert str(broken) in err and "--matcher orb" in err
    assert not (tmp_path / "out").exists()


def _floor_homography(T_wc, K):
    """Texture -> pinhole image homography of the planar dive's floor (planar_dive.render's)."""
    from odometry.planar_dive import FLOOR_Z, TEX_ORIGIN, TEX_PX_PER_M

    R, c = T_wc.rotation().matrix(), np.asarray(T_wc.translation())
    M = np.array([[1 / TEX_PX_PER_M, 0, TEX_ORIGIN[0]], [0, 1 / TEX_PX_PER_M, TEX_ORIGIN[1]], [0, 0, 1.0]])
    return K @ R.T @ (np.diag([1.0, 1.0, FLOOR_Z]) - np.outer(c, [0.0, 0.0, 1.0])) @ M


@pytest.mark.parametrize("model, coefficients", [("radtan", [-0.35, 0.1, 1e-3, -5e-4]), ("equidistant", [0, 0, 0, 0])])
def test_the_front_ends_matches_are_undistorted_before_geometry(model, coefficients):
    """Raw frames through a lens: with the lens, the matches follow the true pinhole homography of the floor to
    ORB's own noise; ignoring it leaves them about twice as far off (measured: 0.72 / 0.74 px against 1.37 / 1.40)."""
    import gtsam

    import odometry.synthetic as syn
    from marvo.geometry.distortion import LensDistortion
    from marvo.matching import get_matcher
    from marvo.odometry.frontend import KeyframeTracker
    from marvo.odometry.preprocess import preprocessor_for
    from odometry.planar_dive import render_distorted, seafloor_texture

    w, h = 160, 120
    K = np.array([[0.75 * w, 0, w / 2], [0, 0.75 * w, h / 2], [0, 0, 1.0]])
    lens, tex, orb = LensDistortion(K, coefficients, model), seafloor_texture(0), get_matcher("orb")
    prep = preprocessor_for(orb)
    P0, P1 = (syn.body_pose(t).compose(gtsam.Pose3(syn.T_BS_DOWN)) for t in (3.0, 4.0))
    H = _floor_homography(P1, K) @ np.linalg.inv(_floor_homography(P0, K))
    residual = {}
    for name, used in (("lens", lens), ("ignored", None)):
        tracker = KeyframeTracker(orb, K, w, h, lens=used)
        tracker.set_keyframe(prep(render_distorted(tex, P0, K, (w, h), lens)), 3.0, 0)
        k0, k1, _, _ = tracker.match(prep(render_distorted(tex, P1, K, (w, h), lens)))
        q = np.c_[k0, np.ones(len(k0))] @ H.T
        residual[name] = float(np.median(np.linalg.norm(q[:, :2] / q[:, 2:] - k1, axis=1)))
    assert len(k0) > 80
    assert residual["lens"] < 0.9 and residual["ignored"] > 1.5 * residual["lens"], residual


def test_a_distorted_dive_tracks_as_well_as_the_pinhole_one(tmp_path, clean_run):
    """The 7 s dive rendered through a strong radial-tangential lens and run with that calibration: SE(3) ATE no
    worse than the pinhole rendering's by more than 10 % (measured 0.059 m against 0.085 m)."""
    lens = ("radtan", [-0.35, 0.1, 1e-3, -5e-4])
    seq = write_dive(tmp_path / "seq", seconds=7.0, distortion=lens)
    summary = run_sequence(seq, tmp_path / "out", matcher="orb", progress=False)
    clean = json.loads((clean_run[1] / "metrics.json").read_text())
    assert summary["camera"]["distortion_model"] == "radtan"
    assert summary["camera"]["distortion"] == pytest.approx(lens[1])
    assert summary["metrics"]["ate_se3_m"] <= 1.1 * clean["ate_se3_m"], (summary["metrics"], clean)


def test_a_kalibr_camchain_with_a_time_offset_puts_a_lagging_camera_back_on_the_imu_clock(tmp_path, clean_run):
    """The dive's frames stamped 80 ms early on the camera's clock: run with a Kalibr camchain that holds the
    shift, the trajectory is the clean dive's, stamped on the IMU's clock; run without it, it is not."""
    import gtsam  # noqa: F401  (the planar dive's poses)
    import yaml

    import odometry.synthetic as syn

    lag = 0.08
    seq = write_dive(tmp_path / "seq", seconds=7.0, camera_clock_lag_s=lag, calibrated_lag=False)
    w, h = 160, 120
    camchain = {"cam0": {"camera_model": "pinhole", "intrinsics": [0.75 * w, 0.75 * w, w / 2, h / 2],
                         "distortion_model": "radtan", "distortion_coeffs": [0.0, 0.0, 0.0, 0.0],
                         "resolution": [w, h], "T_cam_imu": np.linalg.inv(syn.T_BS_DOWN).tolist(),
                         "timeshift_cam_imu": lag}}
    (tmp_path / "camchain.yaml").write_text(yaml.safe_dump(camchain))
    assert main(["run", str(seq), "--out", str(tmp_path / "kalibr"), "--matcher", "orb",
                 "--calibration", str(tmp_path / "camchain.yaml")]) == 0
    t_clean, xyz_clean, _ = read_tum(clean_run[1] / "trajectory.tum")
    t, xyz, _ = read_tum(tmp_path / "kalibr" / "trajectory.tum")
    assert np.allclose(t, t_clean, atol=2e-9) and np.abs(xyz - xyz_clean).max() < 1e-3
    assert json.loads((tmp_path / "kalibr" / "summary.json").read_text())["camera"]["time_offset_s"] == pytest.approx(lag)
    summary = run_sequence(seq, tmp_path / "plain", matcher="orb", progress=False)
    t_plain, xyz_plain, _ = read_tum(tmp_path / "plain" / "trajectory.tum")
    assert np.allclose(t_plain, t_clean - lag, atol=2e-9) and summary["camera"]["time_offset_s"] == 0.0
    assert summary["metrics"]["ate_se3_m"] != pytest.approx(json.loads((clean_run[1] / "metrics.json").read_text())["ate_se3_m"], rel=1e-3)


def test_a_calibration_for_another_resolution_or_an_offset_in_ms_is_refused(tmp_path, capsys):
    import yaml

    seq = write_dive(tmp_path / "seq", seconds=0.3)
    (tmp_path / "cam.yaml").write_text(yaml.safe_dump({"intrinsics": [240.0, 240.0, 160.0, 120.0], "resolution": [320, 240]}))
    assert main(["run", str(seq), "--out", str(tmp_path / "o"), "--matcher", "orb", "--calibration", str(tmp_path / "cam.yaml")]) != 0
    err = capsys.readouterr().err
    assert "cam.yaml: a 320x240 calibration" in err and "Traceback" not in err
    assert main(["run", str(seq), "--out", str(tmp_path / "o"), "--matcher", "orb", "--time-offset", "80"]) != 0
    assert "is it in ms?" in capsys.readouterr().err


def test_marvo_run_into_a_log_writes_a_few_progress_lines_not_one_per_frame(tmp_path, capsys):
    seq = write_dive(tmp_path / "seq", seconds=3.0)
    capsys.readouterr()
    assert main(["run", str(seq), "--out", str(tmp_path / "out"), "--matcher", "orb", "--no-pgo"]) == 0
    err = capsys.readouterr().err  # not a terminal: tqdm's mininterval applies
    bars = [seg for seg in err.replace("\r", "\n").splitlines() if seg.startswith("marvo run:") and "frame" in seg]
    assert 1 <= len(bars) <= 4, bars  # 30 frames; before the postfix stopped forcing a refresh: one per frame


def test_own_weights_that_are_missing_or_for_orb_are_refused_before_any_frame(tmp_path, capsys):
    seq = write_dive(tmp_path / "seq", seconds=0.3)
    missing = tmp_path / "mine.pt"
    assert main(["run", str(seq), "--out", str(tmp_path / "a"), "--matcher", "marvo", "--weights", str(missing)]) != 0
    err = capsys.readouterr().err
    assert "mine.pt" in err and "--matcher orb" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert main(["run", str(seq), "--out", str(tmp_path / "b"), "--matcher", "orb", "--weights", str(missing)]) != 0
    assert "weights are for a learned matcher" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_an_interrupted_run_keeps_the_trajectory_of_the_frames_so_far(tmp_path, monkeypatch, capsys):
    """Ctrl-C at frame 40 of 70: the CLI exits 130, and the run folder holds poses for the 40 frames read
    (no loop search), a summary saying where it stopped, and metrics for that stretch."""
    from marvo.io.sequence import Sequence

    seq = write_dive(tmp_path / "seq", seconds=7.0)
    real_image = Sequence.image

    def image(self, i, mode="native"):
        if i == 40:
            raise KeyboardInterrupt
        return real_image(self, i, mode)

    monkeypatch.setattr(Sequence, "image", image)
    assert main(["run", str(seq), "--out", str(tmp_path / "out"), "--matcher", "orb"]) == 130
    assert "interrupted" in capsys.readouterr().err
    t, xyz, _ = read_tum(tmp_path / "out" / "trajectory.tum")
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert len(t) == summary["interrupted_at_frame"] == 41 and summary["config"]["pgo"] is False
    assert summary["metrics"]["poses"] == 41 and np.all(np.isfinite(xyz))


def test_the_learned_front_end_encodes_as_configured_and_the_loop_search_as_a_pair():
    """``learned.encoding`` and ``anchor_reuse`` reach the matcher; the loop search's copy encodes each pair
    together and leaves the front end's matcher alone; an unknown encoding is a one-line error."""
    from marvo.errors import MarvoError
    from marvo.odometry.config import LearnedFrontendConfig, OdometryConfig, validate_config
    from marvo.odometry.estimator import load_matcher

    default = LearnedFrontendConfig()
    m = load_matcher("marvo")
    assert (m.encoding, m.anchor_reuse) == (default.encoding, default.anchor_reuse)
    other = "pair" if default.encoding == "anchored" else "anchored"
    m = load_matcher("marvo", LearnedFrontendConfig(encoding=other, anchor_reuse=2))
    assert (m.encoding, m.anchor_reuse) == (other, 2)
    assert m.with_joint_encoding().encoding == "pair" and m.encoding == other
    with pytest.raises(MarvoError, match="learned.encoding"):
        validate_config(OdometryConfig(learned=LearnedFrontendConfig(encoding="separate")))


def test_no_vision_matches_no_frame_and_the_images_then_add_what_they_measure(tmp_path, clean_run, capsys):
    """``--no-vision``: IMU, pressure and the vehicle model carry every frame; on the textured test dive the
    images must then be worth something (the run with them is better), and without the IMU too nothing is
    left to measure the motion: refused in one line."""
    seq, out, _ = clean_run
    assert main(["run", str(seq), "--out", str(tmp_path / "blind"), "--no-vision"]) == 0
    summary = json.loads((tmp_path / "blind" / "summary.json").read_text())
    assert summary["matched_frames"] == 0 and summary["loops"] == 0
    assert summary["tracking"]["lost"] == summary["frames"] - 1  # the first frame starts the world
    t, xyz, _ = read_tum(tmp_path / "blind" / "trajectory.tum")
    assert len(t) == 70 and np.all(np.isfinite(xyz))
    blind = json.loads((tmp_path / "blind" / "metrics.json").read_text())["ate_se3_m"]
    seen = json.loads((out / "metrics.json").read_text())["ate_se3_m"]
    assert seen < 0.5 * blind  # measured 0.021 m against 0.157 m over the 2.2 m path
    capsys.readouterr()
    assert main(["run", str(seq), "--out", str(tmp_path / "none"), "--no-vision", "--no-imu"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "vision: false needs the IMU" in err
