"""AUV trajectories with analytic derivatives: a lawnmower survey, a transect and a loop.

A trajectory is a path in space, parameterised by arc length s, followed with a smooth speed law s(t):

- the horizontal path comes from a curvature profile (straight legs, arcs), Gaussian-smoothed so turns
  ease in, integrated to (x, y); the height follows the smoothed ground at a set altitude; (x, y, z)(s)
  is then a quintic interpolating B-spline, so position is C4 in s;
- the vehicle hovers for ``rest_s`` seconds, then accelerates over ``ramp_s`` seconds with a quintic
  smoothstep to its cruise speed, so s(t) is C3 and the first seconds give a static IMU;
- yaw follows the path heading; roll and pitch are small sums of sines, faded in with the speed.

Every quantity the sensors need (position, velocity, acceleration; Euler angles and their first and
second derivatives; body rates and their derivative) is evaluated in closed form, never by finite
differences. World frame z up (depth = -z); body frame x forward, y left, z up.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.ndimage import gaussian_filter1d

from marvo.errors import MarvoError
from marvo.sim.camera import FOCAL_PER_WIDTH

TRAJECTORY_KINDS = ("survey", "transect", "loop")
_DS = 0.1          # metres between path samples
_KNOT_EVERY = 3    # spline knots every 0.3 m: the smoothed path has no detail finer than that
_TURN_EASE_M = 0.6  # Gaussian sigma on curvature (metres): turns ease in instead of jerking
_GROUND_SMOOTH_M = 3.0
_SITE_RUN_IN_M = 3.0  # a dive over a structure (pipeline, wreck) starts this far before its site


def _smoothstep5(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Quintic smoothstep on [0, 1] (clamped): its integral, value, first and second derivatives."""
    u = np.clip(u, 0.0, 1.0)
    integral = u**6 - 3 * u**5 + 2.5 * u**4
    value = 6 * u**5 - 15 * u**4 + 10 * u**3
    d1 = 30 * u**4 - 60 * u**3 + 30 * u**2
    d2 = 120 * u**3 - 180 * u**2 + 60 * u
    return integral, value, d1, d2


@dataclass
class TrajectoryState:
    """Body state at times ``t (N,)``; world frame z up, body frame x forward, y left, z up."""

    t: np.ndarray
    p: np.ndarray            # (N, 3) body origin in the world, metres
    v: np.ndarray            # (N, 3) world velocity
    a: np.ndarray            # (N, 3) world acceleration
    euler: np.ndarray        # (N, 3) roll, pitch, yaw (R_WB = Rz(yaw) Ry(pitch) Rx(roll))
    euler_rate: np.ndarray   # (N, 3)
    euler_acc: np.ndarray    # (N, 3)
    R_WB: np.ndarray         # (N, 3, 3) body-to-world rotation
    omega_B: np.ndarray      # (N, 3) body angular rate, rad/s
    omega_dot_B: np.ndarray  # (N, 3) its time derivative

    @property
    def quaternion_wxyz(self) -> np.ndarray:
        """(N, 4) unit quaternions of R_WB, scalar first, sign chosen with w >= 0."""
        r, p, y = (self.euler[:, k] * 0.5 for k in range(3))
        cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
        q = np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                      cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=1)
        return q * np.where(q[:, :1] < 0, -1.0, 1.0)


def euler_to_matrix(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    return np.stack([
        np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
        np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
        np.stack([-sp, cp * sr, cp * cr], axis=-1),
    ], axis=-2)


def body_rates(euler: np.ndarray, rate: np.ndarray, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Body angular velocity of ZYX Euler angles and its analytic time derivative, both (N, 3)."""
    ph, th = euler[:, 0], euler[:, 1]
    dph, dth, dps = rate.T
    ddph, ddth, ddps = acc.T
    sph, cph, sth, cth = np.sin(ph), np.cos(ph), np.sin(th), np.cos(th)
    w = np.stack([dph - dps * sth, dth * cph + dps * sph * cth, -dth * sph + dps * cph * cth], axis=1)
    w_dot = np.stack([
        ddph - ddps * sth - dps * dth * cth,
        ddth * cph - dth * dph * sph + ddps * sph * cth + dps * dph * cph * cth - dps * dth * sph * sth,
        -ddth * sph - dth * dph * cph + ddps * cph * cth - dps * dph * sph * cth - dps * dth * cph * sth,
    ], axis=1)
    return w, w_dot


class Trajectory:
    """A smooth vehicle trajectory; ``state(t)`` evaluates it in closed form at any times."""

    def __init__(self, kind: str, s_knots: np.ndarray, xyz: np.ndarray, heading: np.ndarray, speed: float,
                 altitude: float, duration: float, attitude: np.ndarray, rest_s: float = 1.0, ramp_s: float = 3.0):
        self.kind = kind
        self.speed = float(speed)
        self.altitude = float(altitude)
        self.duration = float(duration)
        self.rest_s, self.ramp_s = float(rest_s), float(ramp_s)
        self.length = float(s_knots[-1])
        self._spline = make_interp_spline(s_knots, xyz, k=5)
        self._d = [self._spline.derivative(n) for n in (1, 2, 3)]
        self._s_knots = s_knots
        self._heading = heading
        self._attitude = attitude  # (2, K, 3): roll/pitch sine terms (amplitude, angular rate, phase)

    def arclength(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """s(t), s'(t), s''(t): hover, quintic speed ramp, cruise."""
        t = np.asarray(t, dtype=np.float64)
        u = (t - self.rest_s) / self.ramp_s
        integral, value, d1, _ = _smoothstep5(u)
        cruise = np.maximum(t - self.rest_s - self.ramp_s, 0.0)
        s = self.speed * (self.ramp_s * integral + cruise)
        return s, self.speed * value, self.speed * d1 / self.ramp_s

    def _attitude_terms(self, t: np.ndarray, which: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        amp, omega, phase = self._attitude[which].T
        arg = omega[None] * t[:, None] + phase[None]
        g = (amp * np.sin(arg)).sum(1)
        g1 = (amp * omega * np.cos(arg)).sum(1)
        g2 = (-amp * omega**2 * np.sin(arg)).sum(1)
        _, e, e1, e2 = _smoothstep5((t - self.rest_s) / self.ramp_s)
        e1, e2 = e1 / self.ramp_s, e2 / self.ramp_s**2
        return e * g, e1 * g + e * g1, e2 * g + 2 * e1 * g1 + e * g2

    def state(self, t: np.ndarray) -> TrajectoryState:
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        s, sd, sdd = self.arclength(t)
        if np.any(s > self.length):
            raise MarvoError(f"trajectory: t = {t.max():.1f} s runs past the designed path; design it for a longer dive")
        P, P1, P2, P3 = self._spline(s), self._d[0](s), self._d[1](s), self._d[2](s)
        v = P1 * sd[:, None]
        a = P2 * (sd**2)[:, None] + P1 * sdd[:, None]
        # heading of the horizontal tangent, unwrapped against the designed heading
        ref = np.interp(s, self._s_knots, self._heading)
        raw = np.arctan2(P1[:, 1], P1[:, 0])
        yaw = ref + np.angle(np.exp(1j * (raw - ref)))
        num = P1[:, 0] * P2[:, 1] - P1[:, 1] * P2[:, 0]
        den = P1[:, 0] ** 2 + P1[:, 1] ** 2
        yaw_s = num / den
        yaw_ss = ((P1[:, 0] * P3[:, 1] - P1[:, 1] * P3[:, 0]) * den - num * 2 * (P1[:, 0] * P2[:, 0] + P1[:, 1] * P2[:, 1])) / den**2
        roll, roll1, roll2 = self._attitude_terms(t, 0)
        pitch, pitch1, pitch2 = self._attitude_terms(t, 1)
        euler = np.stack([roll, pitch, yaw], axis=1)
        rate = np.stack([roll1, pitch1, yaw_s * sd], axis=1)
        acc = np.stack([roll2, pitch2, yaw_ss * sd**2 + yaw_s * sdd], axis=1)
        w, w_dot = body_rates(euler, rate, acc)
        return TrajectoryState(t, P, v, a, euler, rate, acc, euler_to_matrix(roll, pitch, yaw), w, w_dot)


def _curvature_profile(kind: str, path_m: float, spacing: float, rng: np.random.Generator) -> np.ndarray:
    """Curvature (1/m) at every _DS of the designed path."""
    pieces: list[np.ndarray] = []

    def line(length: float) -> None:
        pieces.append(np.zeros(max(int(round(length / _DS)), 1)))

    def arc(radius: float, angle: float) -> None:
        n = max(int(round(abs(angle) * radius / _DS)), 1)
        pieces.append(np.full(n, angle / (n * _DS)))

    if kind == "survey":
        # legs overlap their neighbours by 45 % of the footprint: the way back revisits earlier ground
        leg = float(np.clip((path_m - np.pi * spacing) / 3.0, 4.0, 20.0))
        turn = 1.0 if rng.uniform() < 0.5 else -1.0
        total = 0.0
        while total < path_m + 10.0:
            line(leg)
            arc(0.5 * spacing, turn * np.pi)
            turn = -turn
            total += leg + 0.5 * np.pi * spacing
    elif kind == "transect":
        n = int((path_m + 10.0) / _DS)
        wavelength = rng.uniform(20.0, 35.0)
        pieces.append(0.05 * np.sin(2 * np.pi * np.arange(n) * _DS / wavelength + rng.uniform(0, 2 * np.pi)))
    elif kind == "loop":
        # a stadium walked one and a half times: the vehicle comes back over its start
        radius = 3.0
        perimeter = float(np.clip(0.7 * path_m, 2 * np.pi * radius + 4.0, 80.0))
        straight = 0.5 * (perimeter - 2 * np.pi * radius)
        turn = 1.0 if rng.uniform() < 0.5 else -1.0
        while sum(len(p) for p in pieces) * _DS < path_m + 10.0:
            line(straight)
            arc(radius, turn * np.pi)
    else:
        raise MarvoError(f"trajectory {kind!r} is unknown; use one of {', '.join(TRAJECTORY_KINDS)}")
    return gaussian_filter1d(np.concatenate(pieces), _TURN_EASE_M / _DS, mode="nearest")


def make_trajectory(kind: str, scene, seconds: float, seed: int, camera: str = "down",
                    altitude: float | None = None) -> Trajectory:
    """Design a ``kind`` trajectory over ``scene`` lasting ``seconds``, fully determined by ``seed``;
    ``altitude`` (m above the smoothed ground) replaces the drawn one (2.2-3.0 m down, 2.5-3.5 forward)."""
    if altitude is not None and not (np.isfinite(altitude) and 0.3 <= altitude <= 30.0):
        raise MarvoError(f"--altitude {altitude}: use 0.3 to 30 m above the seabed")
    if kind not in TRAJECTORY_KINDS:
        raise MarvoError(f"trajectory {kind!r} is unknown; use one of {', '.join(TRAJECTORY_KINDS)}")
    if not np.isfinite(seconds) or seconds <= 0 or seconds > 7200:
        raise MarvoError(f"dive length {seconds} s is out of range; use 0 < --seconds <= 7200")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 17])
    speed = rng.uniform(0.45, 0.65)
    drawn = rng.uniform(2.2, 3.0) if camera == "down" else rng.uniform(2.5, 3.5)
    altitude = drawn if altitude is None else float(altitude)
    rest_s, ramp_s = 1.0, 3.0
    path_m = speed * max(seconds - rest_s, 0.0) + 2.0
    spacing = 0.55 * altitude / FOCAL_PER_WIDTH
    curvature = _curvature_profile(kind, path_m, spacing, rng)
    heading0 = rng.uniform(-np.pi, np.pi)
    start = rng.uniform(-100.0, 100.0, 2)
    site = getattr(scene, "site", None)
    if site is not None:  # a structure's seabed: start just before its site, heading along it
        heading0 = site[2]
        start = np.array(site[:2]) - _SITE_RUN_IN_M * np.array([np.cos(heading0), np.sin(heading0)])
    heading = heading0 + np.concatenate([[0.0], np.cumsum(0.5 * (curvature[1:] + curvature[:-1]) * _DS)])
    steps = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    xy = start + np.concatenate([[[0.0, 0.0]], np.cumsum(0.5 * (steps[1:] + steps[:-1]) * _DS, axis=0)])
    s = _DS * np.arange(len(xy))
    # follow the highest of the smooth ground under and beside the track, then smooth it over metres
    normal = np.stack([-steps[:, 1], steps[:, 0]], axis=1)
    ground = np.max([scene.base_height(xy[:, 0] + o * normal[:, 0], xy[:, 1] + o * normal[:, 1]) for o in (-1.0, 0.0, 1.0)], axis=0)
    z = gaussian_filter1d(ground, _GROUND_SMOOTH_M / _DS, mode="nearest") + 0.3 + altitude
    keep = np.arange(0, len(s), _KNOT_EVERY)
    xyz = np.stack([xy[:, 0], xy[:, 1], z], axis=1)[keep]
    attitude = np.stack([
        np.stack([np.radians(rng.uniform(0.5, 2.0, 2)), 2 * np.pi / rng.uniform(4.0, 12.0, 2), rng.uniform(0, 2 * np.pi, 2)], axis=1)
        for _ in range(2)])
    return Trajectory(kind, s[keep], xyz, heading[keep], speed, altitude, seconds, attitude, rest_s, ramp_s)
