"""IMU side of the back end: GTSAM preintegration parameters, static initialisation, preintegration.

World frame: z up, gravity ``(0, 0, -g)``; a resting accelerometer therefore reads ``+g`` along the body's
up axis (specific force).
"""
from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from marvo.errors import MarvoError
from marvo.io.calibration import ImuCalibration
from marvo.io.units import STANDARD_GRAVITY_M_S2


def preintegration_params(noise: ImuCalibration) -> gtsam.PreintegrationCombinedParams:
    """GTSAM combined-IMU parameters with the sensor's noise densities and z-up gravity of the calibration's
    magnitude (``gravity_m_s2``: the file's, else standard gravity)."""
    p = gtsam.PreintegrationCombinedParams.MakeSharedU(noise.gravity_m_s2)
    p.setGyroscopeCovariance(noise.gyroscope_noise_density**2 * np.eye(3))
    p.setAccelerometerCovariance(noise.accelerometer_noise_density**2 * np.eye(3))
    # integration error stands for unmodelled timing jitter; small but keeps the covariance positive
    p.setIntegrationCovariance(1e-7 * np.eye(3))
    p.setBiasOmegaCovariance(noise.gyroscope_random_walk**2 * np.eye(3))
    p.setBiasAccCovariance(noise.accelerometer_random_walk**2 * np.eye(3))
    if not np.allclose(noise.T_BS, np.eye(4)):
        p.setBodyPSensor(gtsam.Pose3(noise.T_BS))
    return p


@dataclass
class StaticInit:
    """Initial attitude and biases from a low-motion IMU window."""

    R_wb: np.ndarray  # (3,3) body -> world with world z up, yaw 0
    gyro_bias: np.ndarray  # (3,)
    gravity: float  # measured |specific force|, m/s^2
    low_motion: bool  # False when no window was still enough: the init is then a best guess
    window: tuple[float, float]  # seconds
    # (3,) rad/s: the standard error of the window's mean gyro (its spread over the root of its samples),
    # how well the window measured the gyro bias
    gyro_bias_sigma: np.ndarray | None = None


#: stillness score (accel-norm std + g * gyro std) below which a window counts as low-motion
LOW_MOTION_SCORE = 1.5
#: windows whose accelerometer-vector score is within this share of the stillest tie, and the earliest wins:
#: on four generated 60 s dives the windows at rest scored 0.087-0.092 and one in steady cruise 0.091
STILL_TIE = 0.1


def rotation_aligning(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit direction a onto unit direction b."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-9:
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    V = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + V + V @ V / (1.0 + c)


def static_initialisation(imu: np.ndarray, t_start_s: float, window_s: float = 1.0, search_s: float = 5.0,
                          R_bi: np.ndarray | None = None) -> StaticInit:
    """Gravity direction and gyro bias from the stillest ``window_s`` of IMU in the first ``search_s``.

    ``imu`` is (N, 7): t_ns, w (rad/s), a (m/s^2) in the IMU frame; ``R_bi`` rotates IMU into body axes.
    Stillness is the spread of the accelerometer vector and of the gyro: the accelerometer's norm hardly moves
    when the vehicle starts pushing forward (0.1 m/s^2 ahead changes it by 5e-4), so a window over the start
    of the motion could score stillest and tilt the first attitude by the push over g. Windows within
    ``STILL_TIE`` of the stillest count as ties, and the earliest of them wins: a dive starts at rest.
    Whether the window is still enough (``low_motion``) is judged on the spread of the accelerometer norm.
    """
    t = imu[:, 0] * 1e-9
    sel = (t >= t_start_s - window_s) & (t <= t_start_s + search_s)
    if sel.sum() < 10:
        sel = np.ones(len(t), bool)
    t, w, a = t[sel], imu[sel, 1:4], imu[sel, 4:7]
    if R_bi is not None:
        w, a = w @ R_bi.T, a @ R_bi.T
    rate = max(1.0, (len(t) - 1) / max(t[-1] - t[0], 1e-9))
    n = max(5, min(len(t), int(round(window_s * rate))))
    starts = list(range(0, len(t) - n + 1, max(1, n // 4)))
    spin = [float(np.linalg.norm(np.std(w[i:i + n], axis=0))) * STANDARD_GRAVITY_M_S2 for i in starts]
    vector = [float(np.linalg.norm(np.std(a[i:i + n], axis=0))) + s for i, s in zip(starts, spin)]
    best = min(vector)
    k = next(j for j, v in enumerate(vector) if v <= best * (1.0 + STILL_TIE))
    start = starts[k]
    aw, ww = a[start:start + n], w[start:start + n]
    score = float(np.std(np.linalg.norm(aw, axis=1))) + spin[k]
    f = aw.mean(axis=0)
    g = float(np.linalg.norm(f))
    if not 5.0 < g < 15.0:
        raise MarvoError(f"imu0/data.csv: mean accelerometer norm {g:.2f} m/s^2 is not gravity; check the units (m/s^2) and column order (w then a)")
    R_wb = rotation_aligning(f / g, np.array([0.0, 0.0, 1.0]))
    # remove yaw so the first heading is the world x axis (the yaw is unobservable anyway)
    yaw = np.arctan2(R_wb[1, 0], R_wb[0, 0])
    cz, sz = np.cos(-yaw), np.sin(-yaw)
    R_wb = np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]]) @ R_wb
    # a vehicle at rest with thrusters or rotors running vibrates: EuRoC's MAV on the ground scores 1.2
    # (0.65 m/s^2 accel-norm spread, 0.05 rad/s gyro spread); walking or swimming scores well above 2
    low_motion = score < LOW_MOTION_SCORE
    return StaticInit(R_wb=R_wb, gyro_bias=ww.mean(axis=0), gravity=g, low_motion=low_motion,
                      window=(float(t[start]), float(t[start + n - 1])), gyro_bias_sigma=ww.std(axis=0) / np.sqrt(n))


def preintegrate(pim: gtsam.PreintegratedCombinedMeasurements, imu: np.ndarray, t0_s: float, t1_s: float) -> float:
    """Integrate the IMU between t0 and t1 (seconds) into ``pim``; returns the longest interval used.

    The intervals run between consecutive samples, clipped to [t0, t1]; each is integrated at its midpoint's
    reading, linear between the two samples around it (held flat past the log's ends). A zero-order hold
    (each sample held until the next) lags the motion by half a sample: on a navigation-grade IMU of a
    generated dive that made the IMU factors at the true states 270x their noise model (chi2 3380 a
    factor against 12.6 with the midpoint, 15 degrees of freedom; docs/odometry.md, "Metric scale on a transect").
    A gap in the log is integrated all the same (the preintegrated covariance grows with dt), so the state
    is carried across it; the caller warns when the returned interval is long.
    """
    t = imu[:, 0] * 1e-9
    inside = np.flatnonzero((t > t0_s) & (t < t1_s))
    bounds = np.concatenate([[t0_s], t[inside], [t1_s]])
    dts = np.diff(bounds)
    keep = dts > 0
    mids = 0.5 * (bounds[:-1] + bounds[1:])[keep]
    lo = max(int(np.searchsorted(t, t0_s, side="right")) - 1, 0)
    hi = min(int(np.searchsorted(t, t1_s, side="left")) + 1, len(t))
    rows = slice(lo, hi)  # the samples around [t0, t1]: interpolation needs no more
    reading = np.column_stack([np.interp(mids, t[rows], imu[rows, c]) for c in range(1, 7)])
    for (w, a), dt in zip(zip(reading[:, :3], reading[:, 3:]), dts[keep]):
        pim.integrateMeasurement(a, w, float(dt))
    return float(dts.max()) if len(dts) else 0.0


class GyroRotation:
    """Body rotation since a reset time from bias-corrected gyro samples (zero-order hold), advanced per frame."""

    def __init__(self, imu: np.ndarray):
        self.update(imu)
        self.R = np.eye(3)
        self.time = None
        self.bias = np.zeros(3)

    def update(self, imu: np.ndarray) -> None:
        """Take the IMU log as it stands now (a live log grows between frames)."""
        self.t = imu[:, 0] * 1e-9
        self.w = imu[:, 1:4]

    def reset(self, t: float, gyro_bias: np.ndarray) -> None:
        self.R = np.eye(3)
        self.time = t
        self.bias = np.asarray(gyro_bias, float)

    def advance(self, t1: float) -> np.ndarray:
        """R_{b(reset) b(t1)}: the rotation of the body at t1 in the body axes at the reset."""
        from marvo.odometry.lie import so3_exp

        t0 = self.time
        inside = np.flatnonzero((self.t > t0) & (self.t < t1))
        bounds = np.concatenate([[t0], self.t[inside], [t1]])
        first = max(int(np.searchsorted(self.t, t0, side="right")) - 1, 0)
        rows = np.concatenate([[first], inside]).astype(int)
        for row, dt in zip(rows, np.diff(bounds)):
            if dt > 0:
                self.R = self.R @ so3_exp((self.w[row] - self.bias) * dt)
        self.time = t1
        return self.R
