"""Builders of small synthetic sequences for the io tests (a plain module: conftest is not importable
by name when several test folders have one)."""
from pathlib import Path

import numpy as np

from marvo.io.sequence import SequenceWriter


W, H = 32, 24
T0_NS = 1_700_000_000_000_000_000
FRAME_STEP_NS = 100_000_000
IMU_PARAMS = {"gyroscope_noise_density": 1.7e-4, "gyroscope_random_walk": 2e-5,
              "accelerometer_noise_density": 2e-3, "accelerometer_random_walk": 3e-3, "rate_hz": 200.0}
PRESSURE_PARAMS = {"atmospheric_pressure_pa": 101325.0, "water_density_kg_m3": 1025.0,
                   "gravity_m_s2": 9.80665, "noise_pa": 10.0}
T_BS = np.array([[0.0, -1.0, 0.0, 0.05], [1.0, 0.0, 0.0, -0.02], [0.0, 0.0, 1.0, 0.1], [0.0, 0.0, 0.0, 1.0]])
K = np.array([[40.0, 0.0, 16.0], [0.0, 41.0, 12.0], [0.0, 0.0, 1.0]])


def small_sequence_data(n_frames: int = 4, seed: int = 0) -> dict:
    """Random but reproducible content of a small sequence (frames, depth, water, IMU, pressure, GT)."""
    rng = np.random.default_rng(seed)
    t_frames = T0_NS + FRAME_STEP_NS * np.arange(n_frames)
    t_imu = T0_NS + 5_000_000 * np.arange(n_frames * 20)
    t_gt = t_imu[::2]
    q = rng.normal(size=(len(t_gt), 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return {
        "t_frames": t_frames,
        "rgb": rng.integers(0, 256, (n_frames, H, W, 3), dtype=np.uint8),
        "depth": rng.uniform(0.5, 6.0, (n_frames, H, W)),
        "water": [{"beta": rng.uniform(0.05, 0.5, 3), "B_inf": rng.uniform(0, 1, (H, W, 3)),
                   "range": rng.uniform(0.5, 7.0, (H, W))} for _ in range(n_frames)],
        "t_imu": t_imu, "gyro": rng.normal(0, 0.1, (len(t_imu), 3)),
        "accel": rng.normal(0, 0.2, (len(t_imu), 3)) + [0.0, 0.0, 9.81],
        "t_pressure": t_imu[::10], "pa": 101325.0 + rng.uniform(1e4, 6e4, len(t_imu[::10])),
        "t_gt": t_gt, "p": rng.normal(size=(len(t_gt), 3)), "q": q, "v": rng.normal(size=(len(t_gt), 3)),
        "bg": rng.normal(0, 1e-3, (len(t_gt), 3)), "ba": rng.normal(0, 1e-2, (len(t_gt), 3)),
    }


def write_small_sequence(root: Path, data: dict) -> Path:
    with SequenceWriter(root) as w:
        w.write_camera_yaml(K, [0.01, -0.002, 0.0, 0.0], (W, H), 10.0, T_BS)
        for k, t in enumerate(data["t_frames"]):
            w.add_frame(int(t), data["rgb"][k], depth_m=data["depth"][k], water=data["water"][k])
        w.write_imu(data["t_imu"], data["gyro"], data["accel"], {**IMU_PARAMS, "T_BS": np.eye(4)})
        w.write_pressure(data["t_pressure"], data["pa"], PRESSURE_PARAMS)
        w.write_groundtruth(data["t_gt"], data["p"], data["q"], data["v"], data["bg"], data["ba"])
    return root
