"""IMU initialisation and preintegration, and the smoother on an analytic noise-free dive."""
import gtsam
import numpy as np
import pytest

from marvo.errors import MarvoError
from marvo.io.calibration import ImuCalibration
from marvo.odometry.imu import preintegrate, preintegration_params, static_initialisation
from marvo.odometry.smoother import KeyframeEstimate, KeyframeSmoother, SmootherConfig, VisualConstraint

from odometry import synthetic as syn

NOISE = ImuCalibration(gyroscope_noise_density=1.7e-4, gyroscope_random_walk=2e-5, accelerometer_noise_density=2e-3,
                       accelerometer_random_walk=3e-3, rate_hz=200.0)


def _stationary_imu(R_wb, bias_g=np.zeros(3), seconds=2.0):
    t = np.arange(0, seconds, 1 / 200.0)
    f = R_wb.T @ np.array([0, 0, syn.GRAVITY])
    return np.column_stack([t * 1e9, np.tile(bias_g, (len(t), 1)), np.tile(f, (len(t), 1))])


def test_stationary_imu_reads_plus_g_up_and_init_levels_it():
    R_wb = gtsam.Rot3.RzRyRx(0.1, -0.2, 0.7).matrix()
    imu = _stationary_imu(R_wb, bias_g=np.array([1e-3, -2e-3, 5e-4]))
    init = static_initialisation(imu, 0.0)
    assert init.low_motion
    assert init.gravity == pytest.approx(syn.GRAVITY)
    # the estimated attitude maps the measured specific force onto world +z: "+g up"
    np.testing.assert_allclose(init.R_wb @ imu[0, 4:7], [0, 0, syn.GRAVITY], atol=1e-9)
    np.testing.assert_allclose(init.gyro_bias, [1e-3, -2e-3, 5e-4], atol=1e-12)
    # roll and pitch agree with the truth (yaw is free)
    np.testing.assert_allclose(init.R_wb[2], R_wb[2], atol=1e-9)


def test_static_initialisation_takes_the_rest_before_the_vehicle_pushes_off():
    """At rest for 1.5 s, then a forward push of up to 0.2 m/s^2: the accelerometer's norm barely moves while
    the vehicle pushes, so a window scored on it could land on the push and tilt the first attitude by
    push / g (up to 18 mrad on 9 of these 20 noise draws). Scored on the accelerometer vector, with ties
    going to the earliest window, the tilt stays within the noise (0.2 mrad per axis)."""
    t = np.arange(0, 6.0, 1 / 200.0)
    push = 0.2 * np.sin(np.pi * np.clip((t - 1.5) / 2.5, 0, 1)) ** 2
    for seed in range(20):
        rng = np.random.default_rng(seed)
        acc = np.column_stack([push, np.zeros_like(t), np.full_like(t, syn.GRAVITY)]) + rng.normal(0, 0.028, (len(t), 3))
        init = static_initialisation(np.column_stack([t * 1e9, rng.normal(0, 0.0024, (len(t), 3)), acc]), 0.0)
        assert abs(init.R_wb[2, 0]) < 1e-3, (seed, init.window)  # the world's up seen along the body's x
        assert init.window[1] <= 1.5


def test_preintegration_takes_the_calibrations_gravity():
    """A calibration's own g (here 9.78, as near the equator) is the one the preintegration subtracts; a
    vehicle at rest under it is predicted at rest only with that g."""
    from dataclasses import replace

    np.testing.assert_allclose(preintegration_params(NOISE).n_gravity, [0, 0, -9.80665])
    local = replace(NOISE, gravity_m_s2=9.78)
    np.testing.assert_allclose(preintegration_params(local).n_gravity, [0, 0, -9.78])
    t = np.arange(0, 2.0, 1 / 200.0)
    imu = np.column_stack([t * 1e9, np.zeros((len(t), 3)), np.tile([0.0, 0.0, 9.78], (len(t), 1))])
    speeds = []
    for calibration in (local, NOISE):
        pim = gtsam.PreintegratedCombinedMeasurements(preintegration_params(calibration), gtsam.imuBias.ConstantBias())
        preintegrate(pim, imu, 0.1, 1.6)
        state = pim.predict(gtsam.NavState(gtsam.Pose3(), np.zeros(3)), gtsam.imuBias.ConstantBias())
        speeds.append(np.linalg.norm(state.velocity()))
    assert speeds[0] < 1e-9 and speeds[1] == pytest.approx(1.5 * (9.80665 - 9.78), rel=1e-3)


def test_preintegration_of_a_stationary_imu_predicts_rest():
    R_wb = gtsam.Rot3.RzRyRx(0.3, 0.1, -0.4).matrix()
    imu = _stationary_imu(R_wb)
    pim = gtsam.PreintegratedCombinedMeasurements(preintegration_params(NOISE), gtsam.imuBias.ConstantBias())
    preintegrate(pim, imu, 0.1, 1.6)
    start = gtsam.NavState(gtsam.Pose3(gtsam.Rot3(R_wb), np.array([1.0, 2.0, -3.0])), np.zeros(3))
    end = pim.predict(start, gtsam.imuBias.ConstantBias())
    np.testing.assert_allclose(np.asarray(end.position()), [1.0, 2.0, -3.0], atol=1e-9)
    np.testing.assert_allclose(np.asarray(end.velocity()), 0.0, atol=1e-9)
    assert pim.deltaTij() == pytest.approx(1.5)


def test_preintegration_of_a_moving_imu_fits_a_navigation_grade_noise_model():
    """On the analytic dive (accelerating, turning), noise-free samples preintegrated over 0.4 s meet the true
    states within a navigation-grade IMU's noise model. Holding each sample until the next lags the motion
    by half a sample: that gave chi2 up to 56000 a factor here (15 degrees of freedom)."""
    nav = ImuCalibration(gyroscope_noise_density=5.8e-7, gyroscope_random_walk=2.8e-10,
                         accelerometer_noise_density=3.3e-4, accelerometer_random_walk=4.1e-6, rate_hz=200.0)
    imu = syn.imu_samples(0.0, 12.0)
    chi2 = []
    for a in np.arange(1.0, 10.0, 0.4):  # from rest through the ramp into the turns
        b = a + 0.4
        pim = gtsam.PreintegratedCombinedMeasurements(preintegration_params(nav), gtsam.imuBias.ConstantBias())
        preintegrate(pim, imu, a, b)
        values = gtsam.Values()
        for key, value in enumerate([syn.body_pose(a), syn.velocity(a), syn.body_pose(b), syn.velocity(b),
                                     gtsam.imuBias.ConstantBias(), gtsam.imuBias.ConstantBias()], start=1):
            values.insert(key, value)
        chi2.append(2 * gtsam.CombinedImuFactor(1, 2, 3, 4, 5, 6, pim).error(values))
    assert max(chi2) < 1.0


def test_preintegration_reports_gap_and_bad_units_raise():
    imu = _stationary_imu(np.eye(3), seconds=3.0)
    gapped = imu[(imu[:, 0] < 1.0e9) | (imu[:, 0] > 1.8e9)]
    pim = gtsam.PreintegratedCombinedMeasurements(preintegration_params(NOISE), gtsam.imuBias.ConstantBias())
    assert preintegrate(pim, gapped, 0.5, 2.5) == pytest.approx(0.81, abs=1e-6)  # 0.995 s to 1.805 s
    bad = imu.copy()
    bad[:, 4:7] /= 9.81  # accelerations in g, not m/s^2
    with pytest.raises(MarvoError, match="imu0/data.csv"):
        static_initialisation(bad, 0.0)


def _cam_baseline(ti, tj):
    Tbs = gtsam.Pose3(syn.T_BS_DOWN)
    return float(np.linalg.norm(syn.body_pose(ti).compose(Tbs).between(syn.body_pose(tj).compose(Tbs)).translation()))


def _run_smoother(use_imu: bool, use_depth: bool, use_vision: bool, seconds=8.0, kf_dt=0.5, depth_offset=0.0,
                  with_ratio=False):
    imu = syn.imu_samples(0.0, 2.0 + seconds + 0.1)
    params = preintegration_params(NOISE) if use_imu else None
    # the analytic path speeds up and slows down by up to 0.2 m/s^2 and swings its yaw by 17 deg: no vehicle
    # model (with its default the errors grew from 0.5 mm to 165 mm, docs/odometry.md "A vehicle model")
    sm = KeyframeSmoother(syn.T_BS_DOWN, params, np.zeros(3), SmootherConfig(lag_s=3.0, body_velocity_sigma=(0, 0, 0)))
    t0 = 2.0  # moving already: the analytic path rests before REST_S
    truth0 = syn.body_pose(t0)
    sm.initialise(0, KeyframeEstimate(t=t0, pose=truth0, velocity=syn.velocity(t0)),
                  z_meas=float(syn.position(t0)[2]) if use_depth else None, z_sigma=0.01)
    times = np.arange(2.0 + kf_dt, 2.0 + seconds + 1e-9, kf_dt)
    prev_c = None
    for k, t in enumerate(times, start=1):
        pim = None
        if use_imu:
            pim = sm.new_preintegration()
            preintegrate(pim, imu, times[k - 2] if k > 1 else t0, t)
        cons = []
        if use_vision:
            t_prev = times[k - 2] if k > 1 else t0
            R, u = syn.camera_relative(t_prev, t)
            c = VisualConstraint(kf_i=k - 1, kf_j=k, R_ij=R, u_ij=u, sigma_rot=1e-3, sigma_dir=1e-2)
            if with_ratio and prev_c is not None:
                # what the front end measures from points triangulated in both pairs
                c.log_ratio = float(np.log(_cam_baseline(t_prev, t) / _cam_baseline(times[k - 3] if k > 2 else t0, t_prev)))
                c.ratio_sigma = 0.01
                c.previous_constraint = id(prev_c)
            cons.append(c)
            prev_c = c
        z = float(syn.position(t)[2]) + depth_offset if use_depth else None
        sm.add_keyframe(k, float(t), pim, cons, z_meas=z, z_sigma=0.01)
    errs = [np.linalg.norm(np.asarray(sm.estimates[k].pose.translation()) - syn.position(t))
            for k, t in enumerate(times, start=1)]
    return sm, np.array(errs)


def test_noise_free_dive_recovered_to_millimetres():
    sm, errs = _run_smoother(use_imu=True, use_depth=True, use_vision=True)
    assert errs.max() < 5e-3, errs
    assert len(sm.estimates) == 17
    assert np.percentile(sm.update_ms, 50) < 200


def test_depth_factor_bounds_vertical_drift_without_vision():
    """IMU alone drifts; with the depth factor the z error stays at the depth noise level."""
    sm, _ = _run_smoother(use_imu=True, use_depth=True, use_vision=False, depth_offset=0.0)
    z_err = [abs(float(np.asarray(e.pose.translation())[2]) - syn.position(e.t)[2]) for e in sm.estimates.values()]
    assert max(z_err) < 0.02


def test_monocular_with_scale_ratios_recovers_path_up_to_scale():
    """No IMU, no depth: vision and scale ratios give the path up to one similarity transform."""
    sm, _ = _run_smoother(use_imu=False, use_depth=False, use_vision=True, seconds=4.0, with_ratio=True)
    est = np.array([np.asarray(sm.estimates[k].pose.translation()) for k in sorted(sm.estimates)])
    gt = np.array([syn.position(sm.estimates[k].t) for k in sorted(sm.estimates)])
    est_c, gt_c = est - est.mean(0), gt - gt.mean(0)
    U, D, Vt = np.linalg.svd(gt_c.T @ est_c)
    Sfix = np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))])
    R = U @ Sfix @ Vt
    scale = np.trace(np.diag(D) @ Sfix) / (est_c**2).sum()
    resid = gt_c - scale * est_c @ R.T
    assert np.sqrt((resid**2).sum(1).mean()) < 0.01


def test_final_batch_joins_the_keyframes_frozen_at_different_times():
    """A fixed-lag window freezes each keyframe when it leaves; with a wrong starting speed and noisy
    directions the later windows revise the speed, and the frozen keyframes no longer fit the factors
    between them. One batch over every factor must lower the total error and the keyframe errors."""
    rng = np.random.default_rng(7)
    imu = syn.imu_samples(0.0, 14.2)
    t0, seconds, kf_dt = 2.0, 12.0, 0.4
    sm = KeyframeSmoother(syn.T_BS_DOWN, preintegration_params(NOISE), np.zeros(3), SmootherConfig(lag_s=1.2))
    sm.initialise(0, KeyframeEstimate(t=t0, pose=syn.body_pose(t0), velocity=syn.velocity(t0) * 0.8),
                  z_meas=float(syn.position(t0)[2]), z_sigma=0.01)
    times = np.arange(t0 + kf_dt, t0 + seconds + 1e-9, kf_dt)
    for k, t in enumerate(times, start=1):
        t_prev = times[k - 2] if k > 1 else t0
        pim = sm.new_preintegration()
        preintegrate(pim, imu, t_prev, t)
        R, u = syn.camera_relative(t_prev, t)
        u = u + rng.normal(0.0, 0.03, 3)
        c = VisualConstraint(kf_i=k - 1, kf_j=k, R_ij=R, u_ij=u / np.linalg.norm(u), sigma_rot=1e-3, sigma_dir=0.03)
        sm.add_keyframe(k, float(t), pim, [c], z_meas=float(syn.position(t)[2]), z_sigma=0.01)
    frozen = {j: np.asarray(e.pose.translation()).copy() for j, e in sm.estimates.items()}

    def rmse(poses):
        return float(np.sqrt(np.mean([np.sum((poses[j] - syn.position(sm.estimates[j].t)) ** 2) for j in poses])))

    info = sm.refine()
    assert info["final_batch"] and info["error_after"] < info["error_before"]
    refined = {j: np.asarray(e.pose.translation()) for j, e in sm.estimates.items()}
    assert rmse(refined) < 0.85 * rmse(frozen)  # measured: 0.097 -> 0.073 m
    off = KeyframeSmoother(syn.T_BS_DOWN, preintegration_params(NOISE), np.zeros(3), SmootherConfig(final_batch=False))
    assert off.refine() == {"final_batch": False}


def test_the_metric_scale_profile_agrees_with_the_batchs_linearised_covariance():
    """``scale_profile`` reads the metric scale's 1-sigma off the curvature of the batch's error along the mean
    log-baseline (two more batches). Independently, the linearised batch's joint marginal covariance of the
    log-baselines gives the variance of their mean, 1' S 1 / n^2: the two must agree."""
    rng = np.random.default_rng(11)
    imu = syn.imu_samples(0.0, 10.2)
    t0, kf_dt = 2.0, 0.4
    sm = KeyframeSmoother(syn.T_BS_DOWN, preintegration_params(NOISE), np.zeros(3),
                          SmootherConfig(lag_s=1.2, body_velocity_sigma=(0, 0, 0), scale_profile=True))
    sm.initialise(0, KeyframeEstimate(t=t0, pose=syn.body_pose(t0), velocity=syn.velocity(t0)),
                  z_meas=float(syn.position(t0)[2]), z_sigma=0.01)
    times = np.arange(t0 + kf_dt, 10.0 + 1e-9, kf_dt)
    prev_c = None
    for k, t in enumerate(times, start=1):
        t_prev = times[k - 2] if k > 1 else t0
        pim = sm.new_preintegration()
        preintegrate(pim, imu, t_prev, t)
        R, u = syn.camera_relative(t_prev, t)
        u = u + rng.normal(0.0, 0.01, 3)
        c = VisualConstraint(kf_i=k - 1, kf_j=k, R_ij=R, u_ij=u / np.linalg.norm(u), sigma_rot=1e-3, sigma_dir=0.01)
        if prev_c is not None:
            c.log_ratio = float(np.log(_cam_baseline(t_prev, t) / _cam_baseline(times[k - 3] if k > 2 else t0, t_prev)))
            c.log_ratio += rng.normal(0.0, 0.01)
            c.ratio_sigma, c.previous_constraint = 0.01, id(prev_c)
        sm.add_keyframe(k, float(t), pim, [c], z_meas=float(syn.position(t)[2]), z_sigma=0.01)
        prev_c = c
    info = sm.refine()
    assert info["final_batch"] and 0 < info["scale_sigma"] < 1
    values = gtsam.LevenbergMarquardtOptimizer(sm._history, sm._history_values).optimize()
    keys = [k for k in sm._scale_pairs if values.exists(k)]
    cov = gtsam.Marginals(sm._history, values).jointMarginalCovariance(gtsam.KeyVector(keys)).fullMatrix()
    linearised = float(np.sqrt(cov.sum()) / len(keys))
    profiled = sm.scale_profile(values)
    assert profiled["scale_sigma"] == pytest.approx(linearised, rel=0.1)
    assert profiled["scale_sigma"] == pytest.approx(info["scale_sigma"], rel=0.1)
    assert abs(profiled["scale_offset"]) < 0.2 * profiled["scale_sigma"]  # the batch had converged
    assert "scale_sigma" not in KeyframeSmoother(syn.T_BS_DOWN, preintegration_params(NOISE), np.zeros(3)).scale_profile(values)


def _yaw_error_deg(sm, k):
    R_err = sm.estimates[k].pose.rotation().matrix() @ syn.body_pose(sm.estimates[k].t).rotation().matrix().T
    return float(np.degrees(np.arctan2(R_err[1, 0], R_err[0, 0])))


@pytest.mark.parametrize("yaw_measured", [False, True])
def test_the_yaw_the_images_measure_lets_the_smoother_find_the_gyros_yaw_bias(yaw_measured):
    """The gyro reads 2e-3 rad/s too much about the vertical (a MEMS turn-on bias) that no prior tells. Gravity
    shows roll and pitch, never yaw; so with the visual rotation taken from that gyro (weak, as the front end
    gives it) the yaw drifts with the bias, 1.4 deg in 12 s. With the yaw the matches measure (sigma 0.01
    deg) the smoother estimates the bias (measured 2.007e-3) and the yaw stays within 0.05 deg (measured
    0.003; 1.36 deg without)."""
    bias_z = 2e-3
    imu = syn.imu_samples(0.0, 14.2)
    imu[:, 3] += bias_z  # body z is up on this level path
    t0, seconds, kf_dt = 2.0, 12.0, 0.4
    sm = KeyframeSmoother(syn.T_BS_DOWN, preintegration_params(NOISE), np.zeros(3), SmootherConfig(lag_s=3.0))
    sm.initialise(0, KeyframeEstimate(t=t0, pose=syn.body_pose(t0), velocity=syn.velocity(t0)),
                  z_meas=float(syn.position(t0)[2]), z_sigma=0.01)
    times = np.arange(t0 + kf_dt, t0 + seconds + 1e-9, kf_dt)
    R_bc = syn.T_BS_DOWN[:3, :3]
    for k, t in enumerate(times, start=1):
        t_prev = times[k - 2] if k > 1 else t0
        pim = sm.new_preintegration()
        preintegrate(pim, imu, t_prev, t)
        R, u = syn.camera_relative(t_prev, t)
        up_j = (syn.body_pose(t).rotation().matrix() @ R_bc).T @ np.array([0.0, 0.0, 1.0])  # world up in camera j
        R_gyro = R @ gtsam.Rot3.Rodrigues(up_j * bias_z * kf_dt).matrix()  # what the gyro says, camera j axes
        c = VisualConstraint(kf_i=k - 1, kf_j=k, R_ij=R if yaw_measured else R_gyro, u_ij=u, sigma_rot=0.05,
                             sigma_dir=0.01)
        if yaw_measured:
            c.sigma_yaw, c.yaw_axis = np.radians(0.01), up_j
        sm.add_keyframe(k, float(t), pim, [c], z_meas=float(syn.position(t)[2]), z_sigma=0.01)
    last = len(times)
    if yaw_measured:
        assert abs(_yaw_error_deg(sm, last)) < 0.05
        assert float(sm.estimates[last].bias.gyroscope()[2]) == pytest.approx(bias_z, abs=2e-4)
    else:
        assert abs(_yaw_error_deg(sm, last)) > 1.0  # 2e-3 rad/s for 12 s: 1.4 deg


def _follow_true_path(sm, imu, pose, t0, times, z, sigma_rot=1e-3, after=None):
    """Add keyframes at ``times`` (the first after ``t0``) to ``sm``: the IMU between them, the constant depth
    ``z``, and a visual constraint from the body path ``pose(t)``: its true rotation (``sigma_rot``) and
    direction, or "still" where the body did not move. ``after(k)`` runs once keyframe k is in."""
    Tbs = gtsam.Pose3(syn.T_BS_DOWN)
    for k, tk in enumerate(times, start=1):
        tp = times[k - 2] if k > 1 else t0
        pim = sm.new_preintegration()
        preintegrate(pim, imu, tp, tk)
        rel = pose(tp).compose(Tbs).between(pose(tk).compose(Tbs))
        u = np.asarray(rel.translation())
        # the body's own displacement: a turn in place moves the camera on its lever arm, and the images call it still
        moving = np.linalg.norm(np.asarray(pose(tk).translation()) - np.asarray(pose(tp).translation())) > 1e-4
        c = VisualConstraint(kf_i=k - 1, kf_j=k, R_ij=rel.rotation().matrix(),
                             u_ij=u / np.linalg.norm(u) if moving else np.array([0.0, 0.0, 1.0]), sigma_rot=sigma_rot,
                             sigma_dir=1e-2, use_direction=moving, stationary=not moving)
        sm.add_keyframe(k, float(tk), pim, [c], z_meas=z, z_sigma=0.01)
        if after is not None:
            after(k)


def _constant_speed_leg(body_velocity_sigma, bias_x=0.02, speed=0.5, seconds=12.0, kf_dt=0.5):
    """A vehicle cruising straight and level at constant speed, its accelerometer reading ``bias_x`` m/s^2
    too much along the hull; vision gives rotation and direction only (no scale ratios), the pressure a
    constant depth. Returns the final speed's error (m/s) and the estimated along-track bias."""
    rate, z = 200.0, -5.0
    t = np.arange(0.0, seconds + 0.1, 1.0 / rate)
    imu = np.column_stack([t * 1e9, np.zeros((len(t), 3)), np.tile([bias_x, 0.0, syn.GRAVITY], (len(t), 1))])
    pose = lambda ti: gtsam.Pose3(gtsam.Rot3(), np.array([speed * ti, 0.0, z]))  # noqa: E731
    sm = KeyframeSmoother(syn.T_BS_DOWN, preintegration_params(NOISE), np.zeros(3),
                          SmootherConfig(lag_s=3.0, body_velocity_sigma=body_velocity_sigma))
    sm.initialise(0, KeyframeEstimate(t=0.0, pose=pose(0.0), velocity=np.array([speed, 0.0, 0.0])), z_meas=z,
                  z_sigma=0.01, moving=True)
    times = np.arange(kf_dt, seconds + 1e-9, kf_dt)
    _follow_true_path(sm, imu, pose, 0.0, times, z)
    last = sm.estimates[len(times)]
    return abs(float(np.linalg.norm(last.velocity)) - speed), float(last.bias.accelerometer()[0])


def test_vehicle_model_tells_an_along_track_bias_from_a_change_of_speed():
    """On a straight constant-speed leg an along-track accelerometer bias and a steady acceleration read the
    same to the IMU, and directions carry no scale: without the vehicle model the speed runs away with the
    bias; with it (velocity in the body frame held steady) the bias is estimated and the speed kept."""
    err_off, _ = _constant_speed_leg((0.0, 0.0, 0.0))
    err_on, bias_on = _constant_speed_leg((0.05, 0.05, 0.05))
    assert err_off > 0.1  # 0.24 m/s measured: the bias times the leg's 12 s, none of it taken as bias
    assert err_on < 0.02
    assert bias_on == pytest.approx(0.02, abs=0.005)


def _still_then_turn_in_place(bias=np.array([0.02, -0.01, 0.0]), still=2.0, seconds=20.0, kf_dt=0.5):
    """A level vehicle at rest for ``still`` s, then turning once about the vertical in place over ``seconds``,
    its accelerometer reading ``bias`` (body axes) too much. The first attitude comes from the still window, as
    the estimator takes it (``static_initialisation``, which reads the bias as tilt); the images say "still",
    with the true rotations. Returns the last keyframe's tilt error (rad) and accelerometer bias estimate."""
    rate = 200.0
    t = np.arange(0.0, still + seconds + 0.1, 1.0 / rate)
    w = np.where(t >= still, 2.0 * np.pi / seconds, 0.0)
    psi = np.r_[0.0, np.cumsum(0.5 * (w[1:] + w[:-1]) / rate)]
    f = np.tile(np.array([0.0, 0.0, syn.GRAVITY]) + bias, (len(t), 1))
    imu = np.column_stack([t * 1e9, np.zeros((len(t), 2)), w, f])
    z = -5.0
    pose = lambda ti: gtsam.Pose3(gtsam.Rot3.Rz(float(np.interp(ti, t, psi))), np.array([0.0, 0.0, z]))  # noqa: E731
    init = static_initialisation(imu, still)
    sm = KeyframeSmoother(syn.T_BS_DOWN, preintegration_params(NOISE), np.zeros(3), SmootherConfig())
    sm.initialise(0, KeyframeEstimate(t=still, pose=gtsam.Pose3(gtsam.Rot3(init.R_wb), np.array([0.0, 0.0, z]))),
                  z_meas=z, z_sigma=0.01)
    times = np.arange(still + kf_dt, still + seconds + 1e-9, kf_dt)
    _follow_true_path(sm, imu, pose, still, times, z)
    last = sm.estimates[len(times)]
    up = last.pose.rotation().matrix()[2] @ pose(times[-1]).rotation().matrix()[2]
    return float(np.arccos(np.clip(up, -1.0, 1.0))), np.asarray(last.bias.accelerometer())


def test_a_turn_tells_the_accelerometer_bias_from_the_tilt_the_still_start_read_it_as():
    """At rest a horizontal accelerometer bias reads as tilt: the still window puts 0.02 m/s^2 into 2.3 mrad of
    tilt. Turning, the bias turns with the vehicle and the tilt does not, so the two come apart, as far as the
    first attitude's prior lets them: with roll and pitch held to 1 mrad (the yaw's sigma) the tilt error was
    still 1.09 mrad after a full turn and the bias estimate (0.010, -0.005) m/s^2; with the tilt prior taken
    from the accelerometer-bias prior (0.05 / g = 5.1 mrad) 0.14 mrad and (0.019, -0.009)."""
    bias = np.array([0.02, -0.01, 0.0])
    tilt_error, bias_est = _still_then_turn_in_place(bias)
    assert tilt_error < 0.4e-3
    np.testing.assert_allclose(bias_est[:2], bias[:2], atol=3e-3)


def test_the_first_priors_tilt_sigma_is_the_accelerometer_bias_over_g_and_its_yaw_the_gauge():
    """The first pose's rotation sigma about the world's up (in the body's axes, for a tilted body) is
    ``prior_rot_sigma``, across it ``prior_accel_bias_sigma / g`` with an IMU; without one all three axes hold
    ``prior_rot_sigma``."""
    R = gtsam.Rot3.RzRyRx(0.3, -0.2, 1.0)
    up = R.matrix()[2]  # the world's up in the body's axes
    across = np.cross(up, [1.0, 0.0, 0.0])
    across /= np.linalg.norm(across)
    cfg = SmootherConfig(prior_rot_sigma=1e-3, prior_accel_bias_sigma=0.04)
    for params, tilt in ((preintegration_params(NOISE), 0.04 / 9.80665), (None, 1e-3)):
        sm = KeyframeSmoother(syn.T_BS_DOWN, params, np.zeros(3), cfg)
        sm.initialise(0, KeyframeEstimate(t=0.0, pose=gtsam.Pose3(R, np.zeros(3))))
        S = sm._smoother.marginalCovariance(gtsam.symbol("x", 0))[:3, :3]
        assert np.sqrt(up @ S @ up) == pytest.approx(1e-3, rel=1e-6)
        assert np.sqrt(across @ S @ across) == pytest.approx(tilt, rel=1e-6)


def _push_off_gyro_bias_excursion(gyro_bias_sigma: bool, seed: int, bias=np.array([0.002, -0.004, 0.003])) -> float:
    """A level vehicle at rest for 2 s, then pushing off at 0.235 m/s^2 for 2 s and cruising, with noisy IMU
    readings (``NOISE``) and a gyro reading ``bias``; vision gives rotation (weak, as when it is the gyro's) and
    direction. Returns the largest error (rad/s, any axis) of the online gyro-bias estimate, with the first prior
    from the still window's spread (``StaticInit.gyro_bias_sigma``) or from ``prior_gyro_bias_sigma``."""
    rng = np.random.default_rng(seed)
    rate, still, push, acc, end, kf_dt, z = 200.0, 2.0, 2.0, 0.235, 10.0, 0.4, -5.0
    t = np.arange(0.0, end + 0.1, 1.0 / rate)
    a = np.where((t >= still) & (t < still + push), acc, 0.0)
    v = np.r_[0.0, np.cumsum(0.5 * (a[1:] + a[:-1]) / rate)]
    x = np.r_[0.0, np.cumsum(0.5 * (v[1:] + v[:-1]) / rate)]
    w = bias + rng.normal(0.0, NOISE.gyroscope_noise_density * np.sqrt(rate), (len(t), 3))
    f = np.column_stack([a, np.zeros(len(t)), np.full(len(t), syn.GRAVITY)])
    f += rng.normal(0.0, NOISE.accelerometer_noise_density * np.sqrt(rate), (len(t), 3))
    imu = np.column_stack([t * 1e9, w, f])
    pose = lambda ti: gtsam.Pose3(gtsam.Rot3(), np.array([float(np.interp(ti, t, x)), 0.0, z]))  # noqa: E731
    init = static_initialisation(imu, 0.5)
    sm = KeyframeSmoother(syn.T_BS_DOWN, preintegration_params(NOISE), np.zeros(3), SmootherConfig())
    t0 = 1.0
    sm.initialise(0, KeyframeEstimate(t=t0, pose=gtsam.Pose3(gtsam.Rot3(init.R_wb), np.array([0.0, 0.0, z])),
                                      bias=gtsam.imuBias.ConstantBias(np.zeros(3), init.gyro_bias)),
                  z_meas=z, z_sigma=0.01, gyro_bias_sigma=init.gyro_bias_sigma if gyro_bias_sigma else None)
    times = np.arange(t0 + kf_dt, end + 1e-9, kf_dt)
    errors = []  # each keyframe's gyro-bias error as the online smoother has it when the keyframe is added
    _follow_true_path(sm, imu, pose, t0, times, z, sigma_rot=0.05,
                      after=lambda k: errors.append(np.abs(np.asarray(sm.estimates[k].bias.gyroscope()) - bias).max()))
    return float(max(errors))


def test_the_still_windows_gyro_bias_holds_through_the_push_off():
    """At the push-off the forward acceleration can also be read as the vehicle pitching (a gravity share),
    which the vehicle model favours, and a loose gyro-bias prior lets the smoother pitch it: with
    ``prior_gyro_bias_sigma`` (2e-3 rad/s) the online estimate went 2.8-3.5 mrad/s off on these three noise
    draws, while the 1 s still window had measured it to 1.6-1.7e-4 (its mean's standard error). With that
    standard error as the prior (at least ``min_still_gyro_bias_sigma``) it stayed within 0.2-0.6 mrad/s."""
    for seed in (0, 1, 2):
        assert _push_off_gyro_bias_excursion(True, seed) < 1.0e-3
    assert _push_off_gyro_bias_excursion(False, 0) > 2.0e-3
