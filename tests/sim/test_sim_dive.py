import numpy as np
import pytest
import yaml

from marvo.errors import MarvoError
from marvo.io.sequence import Sequence
from marvo.io.rotations import poses_to_matrices
from marvo.sim.dive import synth_dive


def test_dive_layout_and_rates(small_dive, dive_args):
    mav0 = small_dive / "mav0"
    for sensor in ("cam0", "depth0", "water0", "imu0", "pressure0", "state_groundtruth_estimate0"):
        assert (mav0 / sensor / "data.csv").is_file(), sensor
    with Sequence.open(small_dive) as s:
        assert len(s) == int(dive_args["seconds"] * dive_args["rate"]) + 1
        assert s.cam0.resolution == dive_args["resolution"]
        assert not np.allclose(s.cam0.T_BS, np.eye(4))
        assert np.all(np.diff(s.imu_t_ns) == 5_000_000)  # 200 Hz
        assert np.all(np.diff(s.pressure_t_ns) == 50_000_000)  # 20 Hz
        assert np.array_equal(s.groundtruth_t_ns, s.imu_t_ns)
        water = s.water(0)
        assert water["beta"].shape == (72, 96, 3) and water["range"].shape == (72, 96)
    cam = yaml.safe_load((mav0 / "cam0" / "sensor.yaml").read_text().split("\n", 1)[1])
    assert {"intrinsics", "resolution", "rate_hz", "T_BS"} <= set(cam) and len(cam["T_BS"]["data"]) == 16


def test_depth_poses_and_intrinsics_agree(small_dive):
    """Back-project frame 0's depth with its GT pose, project into a later frame, compare depths."""
    with Sequence.open(small_dive) as s:
        K, T_BS = s.cam0.K, s.cam0.T_BS
        gt_index = {int(t): k for k, t in enumerate(s.groundtruth_t_ns)}
        poses = []
        last = len(s) - 1
        for i in (0, last):
            g = s.groundtruth[gt_index[int(s.timestamps_ns[i])]]
            poses.append(poses_to_matrices(g[None, 1:4], g[None, 4:8])[0] @ T_BS)
        d0, d1 = s.depth(0), s.depth(last)
    h, w = d0.shape
    v, u = np.nonzero(d0 > 0)
    z = d0[v, u]
    world = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], 1) @ poses[0][:3, :3].T + poses[0][:3, 3]
    cam1 = (world - poses[1][:3, 3]) @ poses[1][:3, :3]
    u1 = np.round(K[0, 0] * cam1[:, 0] / cam1[:, 2] + K[0, 2]).astype(int)
    v1 = np.round(K[1, 1] * cam1[:, 1] / cam1[:, 2] + K[1, 2]).astype(int)
    inside = (u1 >= 0) & (u1 < w) & (v1 >= 0) & (v1 < h)
    assert inside.mean() > 0.3
    err = np.abs(d1[v1[inside], u1[inside]] - cam1[inside, 2])
    assert np.median(err) < 0.01 and np.mean(err < 0.05) > 0.9
    # the camera really moved (hover for 1 s, then the speed ramp)
    assert np.linalg.norm(poses[1][:3, 3] - poses[0][:3, 3]) > 0.1


def test_pressure_converts_back_to_ground_truth_depth(small_dive):
    record = yaml.safe_load((small_dive / "dive.yaml").read_text())
    with Sequence.open(small_dive) as s:
        depth = s.depth_from_pressure()
        gt = s.groundtruth
        lever = s.pressure_params.lever_arm
        params = s.pressure_params
        k = np.searchsorted(s.groundtruth_t_ns, s.pressure_t_ns)
        R = poses_to_matrices(gt[k, 1:4], gt[k, 4:8])[:, :3, :3]
        sensor_depth = -(gt[k, 3] + (R @ lever)[:, 2])
    rho_g = params.water_density_kg_m3 * params.gravity_m_s2
    # one gravity: the pressure sensor's and the IMU's calibrations both say standard gravity
    assert params.gravity_m_s2 == s.imu_params.gravity_m_s2 == 9.80665
    err = depth[:, 1] - sensor_depth
    assert err.mean() == pytest.approx(record["truth"]["pressure_offset_pa"] / rho_g, abs=0.02)
    assert err.std() < 3 * params.noise_pa / rho_g


def test_same_seed_same_bytes(small_dive, dive_args, tmp_path):
    again = tmp_path / "again"
    synth_dive(again, progress=False, **dive_args)
    files = sorted(p.relative_to(small_dive) for p in small_dive.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file())
    for rel in files:
        if rel.suffix == ".npz":  # zip headers carry a timestamp: compare the arrays
            a, b = np.load(small_dive / rel), np.load(again / rel)
            assert all(np.array_equal(a[k], b[k]) for k in a.files), rel
        else:
            assert (small_dive / rel).read_bytes() == (again / rel).read_bytes(), rel


@pytest.mark.parametrize("bad, message", [
    (dict(water="XX"), "XX"), (dict(resolution=(4, 4)), "resolution"), (dict(resolution="big"), "resolution"),
    (dict(camera="sideways"), "camera"), (dict(trajectory="zigzag"), "zigzag"), (dict(rate=0.0), "rate"),
])
def test_bad_arguments_raise_one_line_errors(tmp_path, dive_args, bad, message):
    args = dict(dive_args, seconds=0.5)
    args.update(bad)
    with pytest.raises(MarvoError, match=message) as e:
        synth_dive(tmp_path / "bad", progress=False, **args)
    assert "\n" not in str(e.value)


def test_cli_reports_bad_water_in_one_line(tmp_path, capsys):
    from marvo.cli import main

    rc = main(["synth", "dive", str(tmp_path / "x"), "--water", "ZZ", "--seconds", "0.5", "--resolution", "32x24"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.strip().count("\n") == 0 and "ZZ" in err and err.startswith("marvo: error:")


def test_an_imu_seed_redraws_the_imu_noise_and_nothing_else(tmp_path, dive_args):
    """--imu-seed: the same images, poses and pressure under another IMU noise draw, whose noise is as large;
    the dive's own stream without it; recorded in dive.yaml; a bad seed is a one-line error."""
    args = dict(dive_args, seconds=1.0)
    a = synth_dive(tmp_path / "a", progress=False, **args)
    b = synth_dive(tmp_path / "b", progress=False, **dict(args, imu_seed=1000))
    c = synth_dive(tmp_path / "c", progress=False, **dict(args, imu_seed=1000))
    assert yaml.safe_load((b / "dive.yaml").read_text())["arguments"]["imu_seed"] == 1000
    assert yaml.safe_load((a / "dive.yaml").read_text())["arguments"]["imu_seed"] is None
    for sub in ("cam0/data", "pressure0"):
        for fa in sorted((a / "mav0" / sub).iterdir()):
            assert fa.read_bytes() == (b / "mav0" / sub / fa.name).read_bytes(), fa
    assert (b / "mav0/imu0/data.csv").read_bytes() == (c / "mav0/imu0/data.csv").read_bytes()
    with Sequence.open(a) as sa, Sequence.open(b) as sb:
        ga, gb = sa.groundtruth, sb.groundtruth
        assert np.array_equal(ga[:, :10], gb[:, :10])  # position, attitude, velocity: the same motion
        assert np.array_equal(sa.imu_t_ns, sb.imu_t_ns)
        diff = sa.imu - sb.imu  # columns t, gyro, accel
        dg, da = diff[:, 1:4], diff[:, 4:7]
        # two independent draws of the same part: their difference is sqrt(2) x the white noise per sample
        rate = sa.imu_params.rate_hz
        for d, density in ((da, sa.imu_params.accelerometer_noise_density),
                           (dg, sa.imu_params.gyroscope_noise_density)):
            white = np.diff(d, axis=0).std() / np.sqrt(2)  # the bias walks cancel in the first difference
            assert white == pytest.approx(np.sqrt(2) * density * np.sqrt(rate), rel=0.15)
    for bad in (-1, 2.5, True):
        with pytest.raises(MarvoError, match="--imu-seed") as e:
            synth_dive(tmp_path / f"bad{bad}", progress=False, **dict(args, imu_seed=bad))
        assert "\n" not in str(e.value)


def test_the_imu_grade_is_recorded_and_written_to_the_sensor_yaml(tmp_path, dive_args):
    from marvo.sim.imu import IMU_GRADES

    out = synth_dive(tmp_path / "tac", progress=False, **dict(dive_args, seconds=0.5, imu_grade="tactical"))
    assert yaml.safe_load((out / "dive.yaml").read_text())["arguments"]["imu_grade"] == "tactical"
    with Sequence.open(out) as s:
        assert s.imu_params.gyroscope_noise_density == pytest.approx(
            IMU_GRADES["tactical"].calibration.gyroscope_noise_density)
        assert s.imu_params.accelerometer_random_walk == pytest.approx(
            IMU_GRADES["tactical"].calibration.accelerometer_random_walk)
    with pytest.raises(MarvoError, match="--imu-grade 'consumer'") as e:
        synth_dive(tmp_path / "bad", progress=False, **dict(dive_args, seconds=0.5, imu_grade="consumer"))
    assert "\n" not in str(e.value)
