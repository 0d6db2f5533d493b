import numpy as np
import pytest

from marvo.errors import MarvoError
from marvo.sim.camera import FOCAL_PER_WIDTH
from marvo.sim.scene import Seafloor
from marvo.sim.trajectory import make_trajectory

SCENE = Seafloor(1)


@pytest.fixture(scope="module")
def trajectories():
    return {kind: make_trajectory(kind, SCENE, 50.0, 4) for kind in ("survey", "transect", "loop")}


@pytest.mark.parametrize("kind", ["survey", "transect", "loop"])
def test_analytic_derivatives_match_finite_differences(trajectories, kind):
    traj = trajectories[kind]
    t = np.linspace(0.5, 49.0, 97)
    h = 1e-4
    s0, sp, sm = traj.state(t), traj.state(t + h), traj.state(t - h)
    np.testing.assert_allclose(s0.v, (sp.p - sm.p) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(s0.a, (sp.v - sm.v) / (2 * h), atol=1e-5)
    np.testing.assert_allclose(s0.euler_rate, (sp.euler - sm.euler) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(s0.euler_acc, (sp.euler_rate - sm.euler_rate) / (2 * h), atol=1e-5)
    np.testing.assert_allclose(s0.omega_dot_B, (sp.omega_B - sm.omega_B) / (2 * h), atol=1e-5)
    # body rates agree with the rotation's own derivative: skew(w) = R^T dR/dt
    dR = (sp.R_WB - sm.R_WB) / (2 * h)
    skew = np.einsum("nji,njk->nik", s0.R_WB, dR)
    np.testing.assert_allclose(np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], 1), s0.omega_B, atol=1e-6)


@pytest.mark.parametrize("kind", ["survey", "transect", "loop"])
def test_speed_altitude_and_attitude_stay_in_range(trajectories, kind):
    traj = trajectories[kind]
    cruise = traj.state(np.arange(traj.rest_s + traj.ramp_s, 50.0, 0.25))
    speed = np.linalg.norm(cruise.v, axis=1)
    assert 0.3 <= speed.min() and speed.max() <= 1.0
    every = traj.state(np.arange(0.0, 50.0, 0.5))
    altitude = every.p[:, 2] - SCENE.height_at(every.p[:, 0], every.p[:, 1])
    assert 1.0 <= altitude.min() and altitude.max() <= 6.0
    assert np.degrees(np.abs(every.euler[:, :2])).max() < 6.0
    q = every.quaternion_wxyz
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)


def test_vehicle_starts_at_rest(trajectories):
    still = trajectories["survey"].state(np.linspace(0.0, 0.99, 20))
    assert np.abs(still.v).max() == 0 and np.abs(still.omega_B).max() == 0
    assert np.abs(still.euler[:, :2]).max() == 0


def test_survey_legs_revisit_earlier_ground(trajectories):
    traj = trajectories["survey"]
    st = traj.state(np.arange(0.0, 50.0, 0.5))
    footprint = traj.altitude / FOCAL_PER_WIDTH  # across-track width seen by the down camera
    revisits = 0
    for k in range(len(st.t)):
        earlier = st.t < st.t[k] - 15.0
        if earlier.any():
            gap = np.linalg.norm(st.p[earlier, :2] - st.p[k, :2], axis=1).min()
            revisits += gap < 0.7 * footprint
    assert revisits > 0.25 * len(st.t)  # everything after the first leg and turn
    yaw_span = np.ptp(st.euler[:, 2])
    assert yaw_span > 2.5  # at least one 180-degree turn


def test_loop_comes_back_over_its_start(trajectories):
    st = trajectories["loop"].state(np.arange(0.0, 50.0, 0.1))
    later = st.t > 30.0
    assert np.linalg.norm(st.p[later, :2] - st.p[0, :2], axis=1).min() < 0.5


def test_same_seed_same_trajectory_and_errors():
    a = make_trajectory("transect", SCENE, 20.0, 9).state(np.array([7.0]))
    b = make_trajectory("transect", SCENE, 20.0, 9).state(np.array([7.0]))
    assert np.array_equal(a.p, b.p)
    with pytest.raises(MarvoError, match="unknown"):
        make_trajectory("spiral", SCENE, 20.0, 0)
    with pytest.raises(MarvoError, match="seconds"):
        make_trajectory("loop", SCENE, -1.0, 0)
    with pytest.raises(MarvoError, match="past"):
        make_trajectory("loop", SCENE, 10.0, 0).state(np.array([500.0]))
