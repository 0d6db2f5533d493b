"""A small exact test dive: a downward camera over a textured flat seafloor, rendered by homography.

The motion is the analytic one of ``synthetic.py`` (so IMU, pressure and ground truth are exact, plus
optional noise); faults can be injected: a visual blackout, a truncated image, an IMU gap, pressure
spikes, or a missing IMU/pressure log.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import gtsam
import numpy as np

from marvo.io.sequence import SequenceWriter

import odometry.synthetic as syn

FLOOR_Z = -8.0
TEX_PX_PER_M = 80.0
TEX_ORIGIN = np.array([-6.0, -6.0])
P_ATM, RHO, G = 101325.0, 1025.0, 9.81
IMU_PARAMS = {"gyroscope_noise_density": 1.7e-4, "gyroscope_random_walk": 2e-5,
              "accelerometer_noise_density": 2e-3, "accelerometer_random_walk": 3e-3, "rate_hz": 200.0,
              "T_BS": np.eye(4)}
PRESSURE_PARAMS = {"atmospheric_pressure_pa": P_ATM, "water_density_kg_m3": RHO, "gravity_m_s2": G,
                   "noise_pa": 50.0, "rate_hz": 20.0, "T_BS": np.eye(4)}


def seafloor_texture(seed: int = 0) -> np.ndarray:
    """A 1600x1600 non-repeating grey texture (real gravel photograph mixed with multi-scale noise)."""
    from skimage import data

    rng = np.random.default_rng(seed)
    g = data.gravel().astype(np.float32)
    tiles = [[np.rot90(g, k=int(rng.integers(4))) for _ in range(4)] for _ in range(4)]
    tex = np.block(tiles)[:1600, :1600]
    for scale in (8, 32, 128):
        noise = cv2.resize(rng.normal(size=(1600 // scale, 1600 // scale)).astype(np.float32), (1600, 1600))
        tex += 25.0 * noise
    return np.clip((tex - tex.min()) / (np.ptp(tex) + 1e-6) * 255, 0, 255).astype(np.uint8)


def floor_depth(T_wc: gtsam.Pose3, K: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Exact z-depth (m) of the flat floor in every pixel of camera T_wc."""
    R, c = T_wc.rotation().matrix(), np.asarray(T_wc.translation())
    u, v = np.meshgrid(np.arange(size[0]), np.arange(size[1]))
    rays = np.stack([u, v, np.ones_like(u)], -1).astype(float) @ np.linalg.inv(K).T  # z = 1 in the camera
    return ((FLOOR_Z - c[2]) / (rays @ R.T)[..., 2]).astype(np.float32)


def render(texture: np.ndarray, T_wc: gtsam.Pose3, K: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The image of the flat floor seen from camera pose T_wc (OpenCV camera axes)."""
    R, c = T_wc.rotation().matrix(), np.asarray(T_wc.translation())
    A = np.diag([1.0, 1.0, FLOOR_Z])
    M = np.array([[1 / TEX_PX_PER_M, 0, TEX_ORIGIN[0]], [0, 1 / TEX_PX_PER_M, TEX_ORIGIN[1]], [0, 0, 1.0]])
    H = K @ R.T @ (A - np.outer(c, [0.0, 0.0, 1.0])) @ M
    return cv2.warpPerspective(texture, H, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def render_distorted(texture: np.ndarray, T_wc: gtsam.Pose3, K: np.ndarray, size: tuple[int, int], lens) -> np.ndarray:
    """``render`` through a lens: each raw pixel shows the floor point its undistorted ray hits."""
    R, c = T_wc.rotation().matrix(), np.asarray(T_wc.translation())
    A = np.diag([1.0, 1.0, FLOOR_Z])
    M = np.array([[1 / TEX_PX_PER_M, 0, TEX_ORIGIN[0]], [0, 1 / TEX_PX_PER_M, TEX_ORIGIN[1]], [0, 0, 1.0]])
    H = K @ R.T @ (A - np.outer(c, [0.0, 0.0, 1.0])) @ M
    u, v = np.meshgrid(np.arange(size[0], dtype=float), np.arange(size[1], dtype=float))
    pin = lens.undistort(np.c_[u.ravel(), v.ravel()])
    tex = np.c_[pin, np.ones(len(pin))] @ np.linalg.inv(H).T
    tex = (tex[:, :2] / tex[:, 2:3]).astype(np.float32)
    return cv2.remap(texture, tex[:, 0].reshape(size[1], size[0]), tex[:, 1].reshape(size[1], size[0]),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def write_dive(root: Path, seconds: float = 6.0, rate: float = 10.0, size=(160, 120), seed: int = 0,
               blackout: tuple[float, float] | None = None, truncate_frame: int | None = None,
               imu_gap: tuple[float, float] | None = None, pressure_spikes: int = 0,
               with_imu: bool = True, with_pressure: bool = True, noise: bool = True, with_depth: bool = False,
               distortion: tuple[str, list[float]] | None = None, calibrated_distortion: bool = True,
               camera_clock_lag_s: float = 0.0, calibrated_lag: bool = True) -> Path:
    """``distortion`` (model, coefficients) renders through that lens, and ``calibrated_distortion`` says
    whether cam0/sensor.yaml holds it. ``camera_clock_lag_s`` stamps each frame that much early on the
    camera's clock (Kalibr's timeshift_cam_imu), written to sensor.yaml when ``calibrated_lag``."""
    from marvo.geometry.distortion import LensDistortion

    rng = np.random.default_rng(seed)
    tex = seafloor_texture(seed)
    w, h = size
    K = np.array([[0.75 * w, 0, w / 2], [0, 0.75 * w, h / 2], [0, 0, 1.0]])
    T_bs = gtsam.Pose3(syn.T_BS_DOWN)
    frame_t = np.arange(0.0, seconds, 1.0 / rate)
    t_offset_ns = 1_000_000_000
    lens = LensDistortion(K, distortion[1], distortion[0]) if distortion is not None else None
    with SequenceWriter(root) as wr:
        model, coefficients = distortion if distortion is not None and calibrated_distortion else ("radtan", [0, 0, 0, 0])
        wr.write_camera_yaml(K, coefficients, size, rate, syn.T_BS_DOWN, distortion_model=model,
                             time_offset_s=camera_clock_lag_s if calibrated_lag else 0.0)
        for i, t in enumerate(frame_t):
            pose = syn.body_pose(t).compose(T_bs)
            img = render(tex, pose, K, size) if lens is None else render_distorted(tex, pose, K, size, lens)
            if noise:
                img = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
            if blackout is not None and blackout[0] <= t < blackout[1]:
                img = np.zeros_like(img)
            depth = floor_depth(syn.body_pose(t).compose(T_bs), K, size) if with_depth else None
            wr.add_frame(t_offset_ns + int(round((t - camera_clock_lag_s) * 1e9)), img, depth_m=depth)
        if with_imu:
            imu = syn.imu_samples(0.0, seconds + 0.5)
            if noise:
                imu[:, 1:4] += rng.normal(0, 1.7e-4 * np.sqrt(200), (len(imu), 3))
                imu[:, 4:7] += rng.normal(0, 2e-3 * np.sqrt(200), (len(imu), 3))
            if imu_gap is not None:
                ts = imu[:, 0] * 1e-9
                imu = imu[(ts < imu_gap[0]) | (ts > imu_gap[1])]
            wr.write_imu(t_offset_ns + np.round(imu[:, 0]).astype(np.int64), imu[:, 1:4], imu[:, 4:7], IMU_PARAMS)
        if with_pressure:
            tp = np.arange(0.0, seconds + 0.5, 1 / 20.0)
            pa = P_ATM - RHO * G * syn.position(tp)[:, 2]
            if noise:
                pa += rng.normal(0, 50.0, len(tp))
            if pressure_spikes:
                idx = rng.choice(np.arange(5, len(tp) - 5), pressure_spikes, replace=False)
                pa[idx] += 3e5
            wr.write_pressure(t_offset_ns + np.round(tp * 1e9).astype(np.int64), pa, PRESSURE_PARAMS)
        tg = np.arange(0.0, seconds + 0.5, 1 / 100.0)
        q = np.array([syn.body_pose(t).rotation().toQuaternion().coeffs() for t in tg])  # x y z w
        wr.write_groundtruth(t_offset_ns + np.round(tg * 1e9).astype(np.int64), syn.position(tg),
                             q[:, [3, 0, 1, 2]], syn.velocity(tg), np.zeros((len(tg), 3)), np.zeros((len(tg), 3)))
    if truncate_frame is not None:
        png = sorted((Path(root) / "mav0" / "cam0" / "data").glob("*.png"))[truncate_frame]
        png.write_bytes(png.read_bytes()[:100])
    return Path(root)
