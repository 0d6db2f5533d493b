"""Unit checks on sensor streams: a gyro in deg/s is refused, a real one in rad/s is not."""
from pathlib import Path

import numpy as np
import pytest

from marvo.errors import MarvoError
from marvo.io.tables import read_timestamped_csv
from marvo.io.units import check_gyro_units, gyro_gravity_scale

EUROC_IMU = Path(__file__).resolve().parents[1] / "data" / "euroc_micro" / "mav0" / "imu0" / "data.csv"


@pytest.fixture(scope="module")
def survey_imu():
    """The simulator's noise-free IMU over 30 s of a survey: a vehicle whose specific force is mostly gravity."""
    from marvo.sim.imu import ideal_imu
    from marvo.sim.scene import Seafloor
    from marvo.sim.trajectory import make_trajectory

    t = np.arange(0.0, 30.0, 1 / 200.0)
    gyro, accel = ideal_imu(make_trajectory("survey", Seafloor(0), 30.0, 0).state(t))
    rng = np.random.default_rng(0)
    return (np.round(t * 1e9).astype(np.int64), gyro + rng.normal(0, 2e-3, gyro.shape),
            accel + rng.normal(0, 2e-2, accel.shape))


def test_the_gyro_turns_gravity_as_the_accelerometer_sees_it_in_rad_s(survey_imu):
    t, gyro, accel = survey_imu
    scale, stderr, excitation = gyro_gravity_scale(t, gyro, accel)
    assert abs(scale - 1.0) < 0.2 and stderr < 0.05 and excitation > 0.01
    check_gyro_units(t, gyro, accel, "imu0/data.csv")  # accepted
    deg = gyro_gravity_scale(t, np.degrees(gyro), accel)[0]
    assert deg == pytest.approx(scale * np.pi / 180, rel=1e-6)


def test_a_gyro_in_deg_s_is_refused_with_the_fix(survey_imu):
    t, gyro, accel = survey_imu
    with pytest.raises(MarvoError, match=r"imu0/data.csv: the gyro turns gravity \d+x faster .* deg/s\? write rad/s") as err:
        check_gyro_units(t, np.degrees(gyro), accel, "imu0/data.csv")
    assert "\n" not in str(err.value)
    spin = np.degrees(gyro) + np.array([0.0, 0.0, 40.0])  # a fast spin in deg/s: beyond any gyro in rad/s
    with pytest.raises(MarvoError, match="peaks at .* rad/s"):
        check_gyro_units(t, spin, accel, "imu0/data.csv")


def test_a_real_multirotor_imu_in_rad_s_is_accepted():
    """EuRoC V1_01's first 2 s (real): a multirotor's specific force is its thrust, so the fit finds no
    scale near 1/57.3 and the check stays silent."""
    t, v = read_timestamped_csv(EUROC_IMU, 6, "timestamp,w,a")
    check_gyro_units(t, v[:, :3], v[:, 3:], str(EUROC_IMU))
