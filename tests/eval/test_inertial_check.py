"""The inertial check on the exact flat-floor dive: the IMU log meets its noise model at the true states, the
depth factor fits, and the run's path, speed and keyframe states are scored against the truth."""
import numpy as np
import pytest

from marvo.errors import MarvoError
from marvo.eval.inertial_check import IMU_FACTOR_DOF, inertial_check, read_keyframe_states
from marvo.odometry.pipeline import run_sequence

from odometry.planar_dive import write_dive


@pytest.fixture(scope="module")
def dive_and_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("ic")
    dive = write_dive(root / "seq", seconds=6.0)
    run_sequence(dive, root / "run", matcher="orb", use_pgo=False, progress=False)
    return dive, root / "run"


def test_keyframe_states_are_written_and_follow_the_true_speed(dive_and_run):
    dive, run = dive_and_run
    t, states = read_keyframe_states(run / "keyframe_states.csv")
    t_kf = np.loadtxt(run / "keyframes.tum")[:, 0]
    np.testing.assert_allclose(t, t_kf, atol=1e-6)
    assert states.shape == (len(t_kf), 9)
    from odometry import synthetic as syn

    t0 = float(np.loadtxt(dive / "mav0" / "imu0" / "data.csv", delimiter=",", comments="#")[0, 0]) * 1e-9
    v_true = np.array([syn.velocity(x - t0) for x in t])
    assert np.abs(states[:, :3] - v_true).max() < 0.05  # m/s, on a dive that reaches 0.5 m/s
    assert np.abs(states[:, 6:]).max() < 0.05  # the dive's accelerometer has no bias


def test_imu_and_depth_meet_their_noise_models_at_the_true_states(dive_and_run):
    res = inertial_check(*dive_and_run)
    imu = res["imu"]
    assert imu["factors"] == res["keyframes"] - 1 and imu["dof"] == IMU_FACTOR_DOF
    # white noise at the written densities: about 15 a factor (0 would mean no noise, 1000s a broken log)
    assert 4.0 < imu["chi2_median"] < 30.0
    d = res["depth"]
    assert abs(d["residual_mean_m"]) < d["sigma_m"] and d["residual_std_m"] < 2 * d["sigma_m"]
    moving = [w for w in res["windows"] if w["path_true_m"] > 0.5]
    assert moving and all(0.8 < w["path_ratio"] < 1.2 and 0.8 < w["speed_ratio"] < 1.2 for w in moving)
    assert all(np.abs(row["up_error_mrad"]).max() < 20 for row in res["tilt"])


def test_a_broken_imu_log_shows_in_the_chi2(dive_and_run, tmp_path):
    """Accelerations in g instead of m/s^2 past the start: the check must see it."""
    import shutil

    dive, run = dive_and_run
    copy = tmp_path / "seq"
    shutil.copytree(dive, copy)
    path = copy / "mav0" / "imu0" / "data.csv"
    lines = path.read_text().splitlines()
    out = lines[:1]
    for n, line in enumerate(lines[1:]):
        v = line.split(",")
        if n > 600:
            v[4:7] = [f"{float(x) * 1.05:.9g}" for x in v[4:7]]  # a 5 % accelerometer scale error
        out.append(",".join(v))
    path.write_text("\n".join(out) + "\n")
    assert inertial_check(copy, run)["imu"]["chi2_median"] > 100.0


def test_missing_inputs_are_one_line_errors(dive_and_run, tmp_path):
    import shutil

    dive, run = dive_and_run
    with pytest.raises(MarvoError, match="keyframes.tum"):
        inertial_check(dive, tmp_path)
    copy = tmp_path / "nogt"
    shutil.copytree(dive, copy)
    shutil.rmtree(copy / "mav0" / "state_groundtruth_estimate0")
    with pytest.raises(MarvoError, match="no ground truth"):
        inertial_check(copy, run)
    bad = tmp_path / "states.csv"
    bad.write_text("#t,a\n1,2\n")
    with pytest.raises(MarvoError, match="columns"):
        read_keyframe_states(bad)


def test_a_keyframe_at_rest_is_held_at_zero_velocity(dive_and_run, tmp_path):
    """The dive rests for its first 1.5 s; with the zero-velocity update the still keyframes' speed stays
    well under what the position factor alone left (1.8-2.1 mm/s on this dive)."""
    from dataclasses import replace

    from marvo.odometry.config import OdometryConfig

    dive, run = dive_and_run
    cfg = OdometryConfig()
    cfg = replace(cfg, smoother=replace(cfg.smoother, stationary_velocity_sigma=0.0))
    run_sequence(dive, tmp_path / "off", matcher="orb", use_pgo=False, progress=False, config=cfg)
    speeds = {}
    for name, folder in (("on", run), ("off", tmp_path / "off")):
        t, states = read_keyframe_states(folder / "keyframe_states.csv")
        still = t - t[0] < 1.4
        speeds[name] = np.linalg.norm(states[still, :3], axis=1).max()
    assert speeds["on"] < 0.0012 and speeds["on"] < 0.6 * speeds["off"]
