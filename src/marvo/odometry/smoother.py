"""The fixed-lag smoother over keyframe states: GTSAM ``IncrementalFixedLagSmoother`` with QR.

Keyframe k has the keys X(k) body pose, and with an IMU V(k) velocity and B(k) biases; each visual
constraint c adds its log-baseline S(c). Every key gets a timestamp (the keyframe time) and at least one
factor, the two things the smoother needs to marginalise cleanly. QR instead of Cholesky because slow
motion makes the information matrix nearly singular and Cholesky then throws "indeterminant system".
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import gtsam
import numpy as np

from marvo.io.units import STANDARD_GRAVITY_M_S2
from marvo.odometry.factors import (body_velocity_factor, depth_factor, huber, mean_log_baseline_factor, rotation_factor,
                                    scale_ratio_factor, stationary_factor, visual_factor)
from marvo.odometry.lie import axis_information

log = logging.getLogger(__name__)


def X(k: int) -> int:
    return gtsam.symbol("x", k)


def V(k: int) -> int:
    return gtsam.symbol("v", k)


def B(k: int) -> int:
    return gtsam.symbol("b", k)


def S(c: int) -> int:
    return gtsam.symbol("s", c)


@dataclass
class VisualConstraint:
    """One essential-matrix relative pose between keyframes i (older) and j, in camera axes.

    ``R_ij`` is camera j's rotation in camera i, ``u_ij`` the unit direction from camera i to camera j in
    camera i. ``sigma_rot`` (rad) and ``sigma_dir`` (rad, direction error) already include the adaptive
    covariance scale. ``use_direction`` is False when the parallax was too low for a direction.
    ``log_ratio`` (with ``ratio_sigma``) is log(s_ij / s_hi) against the previous constraint into i, from
    triangulated points, or None.
    """

    kf_i: int
    kf_j: int
    R_ij: np.ndarray
    u_ij: np.ndarray
    sigma_rot: float
    sigma_dir: float
    use_direction: bool = True
    stationary: bool = False  # no parallax at all: the camera stayed put (zero-translation factor)
    log_ratio: float | None = None
    ratio_sigma: float = 0.1
    previous_constraint: int | None = None
    variance_scale: float = 1.0  # the adaptive covariance scale the sigmas hold (for the log)
    # the rotation about ``yaw_axis`` (unit, camera j) measured by the images, with this sigma (rad); the other
    # two axes keep ``sigma_rot``
    sigma_yaw: float | None = None
    yaw_axis: np.ndarray | None = None
    median_depth: float | None = None  # median depth of keyframe j's inlier points for a unit baseline

    def rotation_information(self) -> np.ndarray:
        """(3, 3) information of the rotation error (camera j axes)."""
        if self.sigma_yaw is None:
            return np.eye(3) / self.sigma_rot**2
        return axis_information(self.yaw_axis, self.sigma_yaw, self.sigma_rot)


@dataclass
class KeyframeEstimate:
    t: float
    pose: gtsam.Pose3  # body in world
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bias: gtsam.imuBias.ConstantBias = field(default_factory=gtsam.imuBias.ConstantBias)


@dataclass
class SmootherConfig:
    """Window and prior settings; sigmas are one standard deviation."""

    lag_s: float = 3.0  # seconds of keyframes kept; longer windows cost more per update than they gain
    # rad: the first attitude's yaw (the world's gauge), and its roll and pitch without an IMU. With one, roll
    # and pitch get prior_accel_bias_sigma / g: the still window reads the accelerometer's bias as tilt, so the
    # gravity initialisation knows the tilt no better than the bias (docs/odometry.md, "The first tilt")
    prior_rot_sigma: float = 1e-3
    prior_pos_sigma: float = 1e-3  # m: the first position defines the world origin
    prior_vel_sigma: float = 0.5  # m/s: an AUV cruises below this
    prior_gyro_bias_sigma: float = 2e-3  # rad/s: a restarted window's, and the first one's without a still window's spread
    # rad/s: after a still window the first gyro-bias prior is the standard error of the window's mean gyro, at
    # least this. With the 2e-3 above, the bench's 60 s 9C loop moved its gyro bias by 3.8 mrad/s online during
    # the push-off (the still window had it to 0.3), and the gyro's rotations handed to the front end were
    # 1.6 mrad off (docs/odometry.md, "The gyro bias at the push-off")
    min_still_gyro_bias_sigma: float = 2e-4
    prior_gyro_bias_sigma_moving: float = 0.01  # rad/s when the dive starts moving (typical MEMS turn-on bias)
    prior_accel_bias_sigma: float = 0.05  # m/s^2
    motion_rot_sigma_per_s: float = 0.3  # rad/s, the no-IMU constant-velocity prior
    motion_trans_sigma_per_s: float = 0.5  # m/s
    first_scale_sigma: float = 0.05  # log-units, fixes monocular scale when there is no IMU
    first_scale_sigma_with_depth: float = 2.0  # log-units: a hint only, pressure may observe the scale
    min_baseline_m: float = 0.02  # floor of a visual factor's initial log-baseline (m), and of a usable no-IMU speed
    stationary_sigma_m: float = 0.01  # under 0.5 px of parallax at f ~ 500 px, scenes within 10 m moved < 1 cm
    stationary_velocity_sigma: float = 0.002  # m/s: a keyframe pair the images call still is at rest (a zero-velocity update, Huber-robust); the position factor alone let the 60 s 7C transect's estimate creep at 7 mm/s while at rest, so its accelerometer bias went unfitted. Under 0.5 px of parallax a scene 10 m away may still have moved 2 cm: a forward camera drifting slowly may want it looser; 0 turns it off
    # m/s per sqrt(s), along the IMU's x, y, z: how fast the velocity in the vehicle's own frame may wander
    # between keyframes (a vehicle model for underwater vehicles, Huber-robust). On a constant-speed leg the
    # accelerometer's along-track bias and a change of speed look alike to the IMU; this tells them apart.
    # With the learned front end, 60 s 9C transects 92.6 -> 3.0 % (10.6 % on another machine) and 294 -> 14.5 %
    # SE(3) ATE, the 9C survey seed 6 2.92 -> 1.27 %, 7C/3C dives within 0.06 points; orb's 3C transect 0.27 -> 0.44 % (docs/odometry.md,
    # "A vehicle model"). It assumes slow speed changes: zeros switch it off for a hand-held, aerial or
    # hand-piloted rig
    body_velocity_sigma: tuple[float, float, float] = (0.05, 0.05, 0.05)
    huber_k: float = 1.345  # Huber kernel width of the visual and depth factors (in sigmas)
    relinearize_threshold: float = 0.01  # ISAM2's relinearisation threshold
    relinearize_skip: int = 1  # every update: skipping (5) cut p50 11 -> 4 ms but broke monocular convergence
    # keyframes leave the window frozen at their last estimates, while later windows still revise the speed:
    # the trajectory jumped at each boundary (docs/odometry.md, "Keyframes frozen at different times");
    final_batch: bool = True  # so at the end of the dive Levenberg-Marquardt runs over every factor the window held
    final_batch_iterations: int = 20  # at most; 4-15 were needed on the dives measured
    # after the final batch, how well the dive's factors fix its metric scale: the batch is solved again with
    # the mean log-baseline held at +-scale_profile_step, and the curvature of its error gives the scale's
    # 1-sigma (summary.json's final_batch.scale_sigma; docs/odometry.md, "Metric scale within its own
    # uncertainty"). Two more batches, each with one factor on every baseline: off by default
    scale_profile: bool = False
    scale_profile_step: float = 0.01  # the mean log-baseline's offset, each way, of those two batches (0.01: 1 % of scale)


class KeyframeSmoother:
    """Incremental fixed-lag smoothing of keyframe states from IMU, visual and depth factors."""

    def __init__(self, T_bs_cam: np.ndarray, imu_params: gtsam.PreintegrationCombinedParams | None,
                 pressure_lever_arm: np.ndarray | None, config: SmootherConfig | None = None):
        self.cfg = config or SmootherConfig()
        self.T_bs = gtsam.Pose3(np.asarray(T_bs_cam, dtype=float))
        self.imu_params = imu_params
        self.lever = np.zeros(3) if pressure_lever_arm is None else np.asarray(pressure_lever_arm, float)
        self.has_depth = pressure_lever_arm is not None
        self.estimates: dict[int, KeyframeEstimate] = {}
        self.update_ms: list[float] = []
        self._scale_count = 0
        self._constraint_key: dict[int, int] = {}
        self._last_k: int | None = None
        self._scale_anchored = False
        self.moving_start = False
        self._smoother = self._new_smoother()
        # every factor and the last estimate of every variable, for the final batch (``refine``)
        self._history = gtsam.NonlinearFactorGraph()
        self._history_values = gtsam.Values()
        self._scale_pairs: dict[int, tuple[int, int]] = {}  # scale key -> (X_i, X_j) of its visual factor

    def _new_smoother(self) -> gtsam.IncrementalFixedLagSmoother:
        p = gtsam.ISAM2Params()
        p.setFactorization("QR")
        p.setRelinearizeThreshold(self.cfg.relinearize_threshold)
        p.relinearizeSkip = self.cfg.relinearize_skip
        return gtsam.IncrementalFixedLagSmoother(self.cfg.lag_s, p)

    @property
    def last_keyframe(self) -> int | None:
        return self._last_k

    @property
    def use_imu(self) -> bool:
        return self.imu_params is not None

    def new_preintegration(self, k: int | None = None) -> gtsam.PreintegratedCombinedMeasurements:
        """An empty preintegrator at the latest bias estimate of keyframe k (default: the last)."""
        k = self._last_k if k is None else k
        bias = self.estimates[k].bias if k is not None else gtsam.imuBias.ConstantBias()
        return gtsam.PreintegratedCombinedMeasurements(self.imu_params, bias)

    def _prior_factors(self, k: int, est: KeyframeEstimate, graph: gtsam.NonlinearFactorGraph,
                       values: gtsam.Values, stamps: dict, pos_sigma: float, rot_sigma: float,
                       tilt_sigma: float | None = None, gyro_bias_sigma: np.ndarray | None = None) -> None:
        """Priors on keyframe k's state; ``tilt_sigma`` (rad), when given, is the roll and pitch sigma (about the
        axes across the world's up), ``rot_sigma`` then only the yaw's; ``gyro_bias_sigma`` (3,) rad/s, when
        given, how well a still window measured the gyro bias (``min_still_gyro_bias_sigma`` at least)."""
        c = self.cfg
        if tilt_sigma is None:
            pose_noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, rot_sigma), np.full(3, pos_sigma)])
        else:
            info = np.zeros((6, 6))
            # Pose3's rotation error is in the body's axes (right perturbation), where the world's up is R^T e_z
            info[:3, :3] = axis_information(est.pose.rotation().matrix()[2], rot_sigma, tilt_sigma)
            info[3:, 3:] = np.eye(3) / pos_sigma**2
            pose_noise = gtsam.noiseModel.Gaussian.Information(info)
        graph.add(gtsam.PriorFactorPose3(X(k), est.pose, pose_noise))
        values.insert(X(k), est.pose)
        stamps[X(k)] = est.t
        if self.use_imu:
            graph.add(gtsam.PriorFactorVector(V(k), est.velocity, gtsam.noiseModel.Isotropic.Sigma(3, c.prior_vel_sigma)))
            gyro_sigma = np.full(3, c.prior_gyro_bias_sigma_moving if self.moving_start else c.prior_gyro_bias_sigma)
            if gyro_bias_sigma is not None:
                gyro_sigma = np.maximum(np.asarray(gyro_bias_sigma, float), c.min_still_gyro_bias_sigma)
            bias_sig = np.r_[np.full(3, c.prior_accel_bias_sigma), gyro_sigma]
            graph.add(gtsam.PriorFactorConstantBias(B(k), est.bias, gtsam.noiseModel.Diagonal.Sigmas(bias_sig)))
            values.insert(V(k), est.velocity)
            values.insert(B(k), est.bias)
            stamps[V(k)] = est.t
            stamps[B(k)] = est.t

    def initialise(self, k: int, est: KeyframeEstimate, z_meas: float | None = None, z_sigma: float = 0.05,
                   moving: bool = False, gyro_bias_sigma: np.ndarray | None = None) -> None:
        """Start the window at keyframe k with priors on its state (and a depth reading). ``moving``: the dive
        starts moving, so the gyro bias is not the still window's mean and gets the wider prior (also when the
        state is later re-initialised); ``gyro_bias_sigma``: otherwise, the still window's standard error of its
        mean gyro (``StaticInit.gyro_bias_sigma``)."""
        self.moving_start = moving
        graph, values, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
        tilt = self.cfg.prior_accel_bias_sigma / STANDARD_GRAVITY_M_S2 if self.use_imu else None
        self._prior_factors(k, est, graph, values, stamps, self.cfg.prior_pos_sigma, self.cfg.prior_rot_sigma, tilt,
                            None if moving else gyro_bias_sigma)
        if z_meas is not None:
            graph.add(self._depth(k, z_meas, z_sigma))
        self._update(graph, values, stamps)
        self._last_k = k

    def _depth(self, k: int, z_meas: float, z_sigma: float) -> gtsam.CustomFactor:
        base = gtsam.noiseModel.Isotropic.Sigma(1, z_sigma)
        return depth_factor(X(k), z_meas, self.lever, huber(base, self.cfg.huber_k))

    def add_keyframe(self, k: int, t: float, pim: gtsam.PreintegratedCombinedMeasurements | None,
                     constraints: list[VisualConstraint], z_meas: float | None = None, z_sigma: float = 0.05,
                     pose_guess: gtsam.Pose3 | None = None) -> KeyframeEstimate:
        """Add keyframe k at time t, linked to the previous keyframe by IMU (or a motion prior) and vision."""
        prev = self.estimates[self._last_k]
        kp = self._last_k
        graph, values, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
        dt = max(t - prev.t, 1e-3)
        if self.use_imu:
            nav = pim.predict(gtsam.NavState(prev.pose, prev.velocity), prev.bias)
            guess = nav.pose() if pose_guess is None else pose_guess
            graph.add(gtsam.CombinedImuFactor(X(kp), V(kp), X(k), V(k), B(kp), B(k), pim))
            if any(self.cfg.body_velocity_sigma):
                sig = np.asarray(self.cfg.body_velocity_sigma, float) * np.sqrt(dt)
                graph.add(body_velocity_factor(X(kp), V(kp), X(k), V(k),
                                               huber(gtsam.noiseModel.Diagonal.Sigmas(sig), self.cfg.huber_k)))
            values.insert(V(k), nav.velocity())
            values.insert(B(k), prev.bias)
            stamps[V(k)] = t
            stamps[B(k)] = t
        else:
            guess = self._visual_guess(kp, dt, constraints) if pose_guess is None else pose_guess
            # no IMU: a weak constant-velocity prior keeps every pose determined through visual gaps
            rel = self._previous_motion(kp, dt)
            sig = np.r_[np.full(3, self.cfg.motion_rot_sigma_per_s * dt), np.full(3, self.cfg.motion_trans_sigma_per_s * dt)]
            graph.add(gtsam.BetweenFactorPose3(X(kp), X(k), rel, gtsam.noiseModel.Diagonal.Sigmas(sig)))
        values.insert(X(k), guess)
        stamps[X(k)] = t
        for c in constraints:
            self._add_visual(c, k, t, guess, graph, values, stamps)
        if z_meas is not None:
            graph.add(self._depth(k, z_meas, z_sigma))
        try:
            self._update(graph, values, stamps)
        except RuntimeError as err:
            # a degenerate update (e.g. a wrong loop of constraints) must not end the run: restart the
            # window from the last estimate, keeping this keyframe with its IMU/motion prediction only
            log.warning("smoother update at t=%.2f s failed (%s); restarting the window from the last estimate", t, err)
            self._restart(k, t, prev, guess, values, z_meas, z_sigma)
        self._last_k = k
        return self.estimates[k]

    def _add_visual(self, c: VisualConstraint, k: int, t: float, guess: gtsam.Pose3,
                    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, stamps: dict) -> None:
        if c.kf_i not in self.estimates or c.kf_j != k or not self._key_alive(X(c.kf_i)):
            return
        if c.stationary:
            sig = np.r_[np.full(3, c.sigma_rot), np.full(3, self.cfg.stationary_sigma_m)]
            noise = huber(gtsam.noiseModel.Diagonal.Sigmas(sig), self.cfg.huber_k)
            graph.add(stationary_factor(X(c.kf_i), X(k), c.R_ij, self.T_bs, noise))
            if self.use_imu and self.cfg.stationary_velocity_sigma > 0 and self._key_alive(V(c.kf_i)):
                zero = gtsam.noiseModel.Isotropic.Sigma(3, self.cfg.stationary_velocity_sigma)
                for key in (V(c.kf_i), V(k)):
                    graph.add(gtsam.PriorFactorVector(key, np.zeros(3), huber(zero, self.cfg.huber_k)))
            return
        if not c.use_direction:
            noise = huber(gtsam.noiseModel.Gaussian.Information(c.rotation_information()), self.cfg.huber_k)
            graph.add(rotation_factor(X(c.kf_i), X(k), c.R_ij, self.T_bs, noise))
            return
        key = S(self._scale_count)
        self._constraint_key[id(c)] = key
        self._scale_pairs[key] = (X(c.kf_i), X(k))
        # the factor's direction residual is dimensionless (t_ij / s_ij - u_ij): its sigma is the angle's
        info = np.zeros((6, 6))
        info[:3, :3] = c.rotation_information()
        info[3:, 3:] = np.eye(3) / c.sigma_dir**2
        noise = gtsam.noiseModel.Gaussian.Information(info)
        graph.add(visual_factor(X(c.kf_i), X(k), key, c.R_ij, c.u_ij, self.T_bs, huber(noise, self.cfg.huber_k)))
        log_baseline = self._log_baseline(self.estimates[c.kf_i].pose, guess)
        values.insert(key, log_baseline)
        stamps[key] = t
        if not self.use_imu and not self._scale_anchored:
            # no IMU: the first baseline sets the unit of length; with a depth sensor only loosely, so
            # that vertical motion measured by pressure can fix the metric scale where there is some
            sigma = self.cfg.first_scale_sigma if not self.has_depth else self.cfg.first_scale_sigma_with_depth
            graph.add(gtsam.PriorFactorVector(key, log_baseline, gtsam.noiseModel.Isotropic.Sigma(1, sigma)))
            self._scale_anchored = True
        prev_key = self._constraint_key.get(c.previous_constraint) if c.previous_constraint is not None else None
        if c.log_ratio is not None and prev_key is not None and self._key_alive(prev_key):
            graph.add(scale_ratio_factor(prev_key, key, c.log_ratio,
                                         huber(gtsam.noiseModel.Isotropic.Sigma(1, c.ratio_sigma), self.cfg.huber_k)))
        self._scale_count += 1

    def _log_baseline(self, T_wbi: gtsam.Pose3, T_wbj: gtsam.Pose3) -> np.ndarray:
        """A visual factor's log-baseline value from its two body poses: the cameras' distance, floored."""
        d = float(np.linalg.norm(T_wbi.compose(self.T_bs).between(T_wbj.compose(self.T_bs)).translation()))
        return np.array([np.log(max(d, self.cfg.min_baseline_m))])

    def _key_alive(self, key: int) -> bool:
        return self._smoother.getLinearizationPoint().exists(key)

    def constraint_key(self, c: VisualConstraint) -> int | None:
        return self._constraint_key.get(id(c))

    def _previous_motion(self, kp: int, dt: float) -> gtsam.Pose3:
        keys = sorted(self.estimates)
        if len(keys) < 2:
            return gtsam.Pose3()
        a, b = self.estimates[keys[-2]], self.estimates[keys[-1]]
        rel = a.pose.between(b.pose)
        frac = dt / max(b.t - a.t, 1e-3)
        return gtsam.Pose3.Expmap(gtsam.Pose3.Logmap(rel) * min(frac, 3.0))

    def _visual_guess(self, kp: int, dt: float, constraints: list[VisualConstraint]) -> gtsam.Pose3:
        """Without IMU: the visual relative pose at the previous speed (1 m for the very first)."""
        motion = self._previous_motion(kp, dt)
        usable = [c for c in constraints if c.kf_i == kp and c.use_direction]
        if not usable:
            return self.estimates[kp].pose.compose(motion)
        c = usable[0]
        speed_baseline = float(np.linalg.norm(motion.translation()))
        baseline = speed_baseline if speed_baseline > self.cfg.min_baseline_m else 1.0
        rel_cam = gtsam.Pose3(gtsam.Rot3(c.R_ij), baseline * np.asarray(c.u_ij))
        return self.estimates[kp].pose.compose(self.T_bs).compose(rel_cam).compose(self.T_bs.inverse())

    def _update(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, stamps: dict) -> None:
        t0 = time.perf_counter()
        self._smoother.update(graph, values, stamps)
        est = self._smoother.calculateEstimate()
        self.update_ms.append((time.perf_counter() - t0) * 1e3)
        if self.cfg.final_batch:
            self._history.push_back(graph)
            self._history_values.insert(values)
            self._history_values.update(est)
        self._read_back(est)

    def refine(self) -> dict:
        """One batch over the whole dive: Levenberg-Marquardt on every factor, from the last estimates.

        Returns what it did (error before and after, iterations); the keyframe estimates are replaced."""
        if not self.cfg.final_batch or self._history.size() == 0:
            return {"final_batch": False}
        t0 = time.perf_counter()
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(self.cfg.final_batch_iterations)
        # each baseline's log-length starts from the poses: a window that went astray (9C water, failed
        # updates) can leave one at -1e15, whose factor's error is then infinite
        for key, (xi, xj) in self._scale_pairs.items():
            if self._history_values.exists(key):
                self._history_values.update(key, self._log_baseline(self._history_values.atPose3(xi),
                                                                    self._history_values.atPose3(xj)))
        before = float(self._history.error(self._history_values))
        if not np.isfinite(before):
            log.warning("final batch over the dive skipped: the factors' error at the last estimates is %s", before)
            return {"final_batch": False, "error_before": before}
        try:
            result = gtsam.LevenbergMarquardtOptimizer(self._history, self._history_values, params)
            values = result.optimize()
        except RuntimeError as err:
            log.warning("final batch over the dive failed (%s); keeping the fixed-lag estimates", err)
            return {"final_batch": False, "error": str(err)}
        after = float(self._history.error(values))
        if not after < before:
            return {"final_batch": False, "error_before": before, "error_after": after}
        self._read_back(values)
        out = {"final_batch": True, "error_before": before, "error_after": after,
               "iterations": int(result.iterations()), "ms": (time.perf_counter() - t0) * 1e3}
        if self.cfg.scale_profile:
            out.update(self.scale_profile(values))
        return out

    def scale_profile(self, values: gtsam.Values) -> dict:
        """The metric scale's uncertainty at the batch solution ``values``: the batch solved again with the mean
        of every log-baseline held at log(1 -+ step) from its value there. GTSAM's error is chi2 / 2, so its
        second difference over the step is 1 / sigma^2 of the scale (a factor, 1 = the estimate's); ``scale_offset``
        is where the parabola through the three errors has its minimum (near 0 when the batch converged)."""
        keys = [k for k in self._scale_pairs if values.exists(k)]
        if not self.use_imu or len(keys) < 2:
            return {}
        step = self.cfg.scale_profile_step
        base = float(np.mean([values.atVector(k)[0] for k in keys]))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(max(self.cfg.final_batch_iterations, 50))
        params.setRelativeErrorTol(1e-10)
        params.setAbsoluteErrorTol(1e-10)
        e0 = float(self._history.error(values))
        errors = []
        for sign in (-1.0, 1.0):
            graph = gtsam.NonlinearFactorGraph(self._history)
            graph.add(mean_log_baseline_factor(keys, base + np.log1p(sign * step), gtsam.noiseModel.Isotropic.Sigma(1, 1e-6)))
            try:
                errors.append(float(self._history.error(gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize())))
            except RuntimeError as err:
                log.warning("metric scale profile skipped: %s", err)
                return {}
        curvature = (errors[0] + errors[1] - 2.0 * e0) / step**2
        if not curvature > 0:
            return {"scale_sigma": float("inf")}
        return {"scale_sigma": float(1.0 / np.sqrt(curvature)),
                "scale_offset": float((errors[0] - errors[1]) / (2.0 * step) / curvature),
                "scale_profile_errors": [errors[0] - e0, 0.0, errors[1] - e0]}

    def _read_back(self, est: gtsam.Values) -> None:
        for key in est.keys():
            sym = gtsam.Symbol(key)
            if chr(sym.chr()) != "x":
                continue
            k = int(sym.index())
            e = self.estimates.get(k) or KeyframeEstimate(t=float(self._smoother.timestamps()[key]), pose=est.atPose3(key))
            e.pose = est.atPose3(key)
            if self.use_imu and est.exists(V(k)):
                e.velocity = np.asarray(est.atVector(V(k)))
                e.bias = est.atConstantBias(B(k))
            self.estimates[k] = e

    def _restart(self, k: int, t: float, prev: KeyframeEstimate, guess: gtsam.Pose3, values: gtsam.Values,
                 z_meas: float | None, z_sigma: float) -> None:
        self._smoother = self._new_smoother()
        self._constraint_key.clear()
        vel = np.asarray(values.atVector(V(k))) if self.use_imu else np.zeros(3)
        est = KeyframeEstimate(t=t, pose=guess, velocity=vel, bias=prev.bias)
        graph, vals, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
        # the restarted window is anchored loosely: the pose came from a prediction, not a measurement
        self._prior_factors(k, est, graph, vals, stamps, pos_sigma=0.5, rot_sigma=0.05)
        if z_meas is not None:
            graph.add(self._depth(k, z_meas, z_sigma))
        self.estimates[k] = est
        self._update(graph, vals, stamps)

    def velocity_estimate(self, k: int) -> np.ndarray:
        return self.estimates[k].velocity
