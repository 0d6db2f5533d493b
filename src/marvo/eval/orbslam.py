"""ORB-SLAM3 baseline through the ``pyorbslam3`` wheel (GPL-3, optional extra ``marvo[orbslam]``).

Monocular or monocular-inertial. ORB-SLAM3 needs an ORB vocabulary: pass the user's ``ORBvoc.txt`` or
one built by ``marvo vocab``; nothing is ever downloaded (pyorbslam3's own helper would fetch it, so it
is not used). The settings file is written from the sequence's calibration. Every frame gets a pose:
frames ORB-SLAM3 could not localise (before initialisation, or lost) repeat the last valid pose and
are counted, so the baseline's failures show in its error rather than being dropped.
"""
from __future__ import annotations

import logging
import time
from pathlib import Path

import numpy as np

from marvo.errors import MarvoError
from marvo.io.atomic import atomic_write_text
from marvo.io.progress import progress_bar
from marvo.io.sequence import Sequence
from marvo.odometry.outputs import write_poses_tum
from marvo.odometry.preprocess import contrast_normalise
from marvo.odometry.sensors import camera_calibration, imu_noise

log = logging.getLogger("marvo.eval")


def _real(v: float) -> str:
    """A number OpenCV's YAML reads as real (ORB-SLAM3 aborts on '120' where it wants a real)."""
    return f"{float(v):.9f}"


def _matrix(name: str, M: np.ndarray) -> str:
    vals = ", ".join(_real(v) for v in np.asarray(M, float).ravel())
    return f"{name}: !!opencv-matrix\n   rows: {M.shape[0]}\n   cols: {M.shape[1]}\n   dt: f\n   data: [{vals}]\n"


def settings_yaml(K: np.ndarray, width: int, height: int, fps: float, rgb: bool, imu=None,
                  T_bc: np.ndarray | None = None, n_features: int = 1000) -> str:
    """ORB-SLAM3 (settings format 1.0) YAML for a pinhole camera without distortion, and the IMU."""
    text = [
        "%YAML:1.0", 'File.version: "1.0"', 'Camera.type: "PinHole"',
        f"Camera1.fx: {_real(K[0, 0])}", f"Camera1.fy: {_real(K[1, 1])}", f"Camera1.cx: {_real(K[0, 2])}",
        f"Camera1.cy: {_real(K[1, 2])}",
        "Camera1.k1: 0.0", "Camera1.k2: 0.0", "Camera1.p1: 0.0", "Camera1.p2: 0.0",
        f"Camera.width: {int(width)}", f"Camera.height: {int(height)}", f"Camera.fps: {int(round(fps))}",
        f"Camera.RGB: {int(rgb)}",
        f"ORBextractor.nFeatures: {n_features}", "ORBextractor.scaleFactor: 1.2", "ORBextractor.nLevels: 8",
        "ORBextractor.iniThFAST: 20", "ORBextractor.minThFAST: 7",
        "Viewer.KeyFrameSize: 0.05", "Viewer.KeyFrameLineWidth: 1.0", "Viewer.GraphLineWidth: 0.9",
        "Viewer.PointSize: 2.0", "Viewer.CameraSize: 0.08", "Viewer.CameraLineWidth: 3.0",
        "Viewer.ViewpointX: 0.0", "Viewer.ViewpointY: -0.7", "Viewer.ViewpointZ: -1.8", "Viewer.ViewpointF: 500.0",
    ]
    out = "\n".join(text) + "\n"
    if imu is not None:
        out += _matrix("IMU.T_b_c1", T_bc)
        out += (f"IMU.NoiseGyro: {_real(imu.gyroscope_noise_density)}\nIMU.NoiseAcc: {_real(imu.accelerometer_noise_density)}\n"
                f"IMU.GyroWalk: {_real(imu.gyroscope_random_walk)}\nIMU.AccWalk: {_real(imu.accelerometer_random_walk)}\n"
                f"IMU.Frequency: {_real(imu.rate_hz)}\n")
    return out


def run_orbslam3(sequence_path, out_tum, vocabulary, inertial: bool = False, progress: bool = False) -> dict:
    """Run ORB-SLAM3 on a sequence; writes the camera trajectory (every frame) to ``out_tum``."""
    try:
        import pyorbslam3
    except ImportError as err:
        raise MarvoError(f"pyorbslam3 is not installed ({err}); pip install 'marvo[orbslam]'") from err
    vocabulary = Path(vocabulary)
    if not vocabulary.is_file():
        raise MarvoError(f"{vocabulary}: no ORB vocabulary; pass your ORBvoc.txt or build one with 'marvo vocab FRAMES --out ORBvoc.txt'")
    seq = Sequence.open(sequence_path)
    K, T_bs, width, height = camera_calibration(seq)
    noise = imu_noise(seq) if inertial else None
    if inertial and noise is None:
        raise MarvoError(f"{sequence_path}: monocular-inertial ORB-SLAM3 needs imu0/; run it monocular")
    out_tum = Path(out_tum)
    settings = out_tum.with_suffix(".orbslam3.yaml")
    T_b_imu = noise.T_BS if noise is not None else np.eye(4)
    # ORB-SLAM3's T_b_c1 is camera -> IMU (its "body" is the IMU)
    T_bc = np.linalg.inv(T_b_imu) @ T_bs
    # frames go in CLAHE-equalised grey, as for every classical matcher here (see odometry.preprocess)
    atomic_write_text(settings, settings_yaml(K, width, height, seq.cam0.rate_hz or 10.0, False, noise, T_bc))
    sensor = pyorbslam3.Sensor.IMU_MONOCULAR if inertial else pyorbslam3.Sensor.MONOCULAR
    t_load = time.perf_counter()
    slam = pyorbslam3.Slam(vocab_file=str(vocabulary), settings_file=str(settings), sensor=sensor)
    load_s = time.perf_counter() - t_load
    times = seq.timestamps_ns.astype(np.float64) * 1e-9
    n = len(times)
    T_wc = np.tile(np.eye(4), (n, 1, 1))
    valid = np.zeros(n, bool)
    imu_t = seq.imu[:, 0] * 1e-9 if noise is not None else None
    t0 = time.perf_counter()
    try:
        for i in progress_bar(range(n), desc="orb-slam3", unit="frame", disable=not progress):
            try:
                image = contrast_normalise(seq.image(i))
            except (MarvoError, OSError, ValueError):
                T_wc[i] = T_wc[i - 1] if i else np.eye(4)
                continue
            kwargs = {}
            if imu_t is not None:
                lo = times[i - 1] if i else times[0] - 0.1
                sel = (imu_t > lo) & (imu_t <= times[i])
                kwargs["imu"] = np.column_stack([imu_t[sel], seq.imu[sel, 1:7]])
            res = slam.track_monocular(image, float(times[i]), **kwargs)
            if res.pose_valid:
                T_wc[i] = np.asarray(res.pose_wc, float)
                valid[i] = True
            else:
                T_wc[i] = T_wc[i - 1] if i else np.eye(4)
    finally:
        slam.shutdown()
    wall = time.perf_counter() - t0
    write_poses_tum(out_tum, times, T_wc)
    seq.close()
    return {"frames": n, "tracked_frames": int(valid.sum()), "wall_s": wall, "vocabulary_load_s": load_s,
            "real_time_factor": float(times[-1] - times[0]) / max(wall, 1e-9) if n > 1 else 0.0}
