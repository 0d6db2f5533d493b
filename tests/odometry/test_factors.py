"""The custom factors' analytic Jacobians against central differences, and their residual semantics."""
import gtsam
import numpy as np
import pytest

from marvo.odometry.factors import (
    body_velocity_factor,
    body_velocity_residual,
    depth_factor,
    depth_residual,
    rotation_residual,
    scale_ratio_factor,
    visual_factor,
    visual_residual,
)
from marvo.odometry.lie import right_jacobian_inverse, so3_exp, so3_log


def _random_pose(rng, trans_scale=3.0):
    return gtsam.Pose3(gtsam.Rot3(so3_exp(rng.normal(size=3))), rng.normal(size=3) * trans_scale)


def _numeric_pose_jacobian(fun, T, eps=1e-6):
    cols = []
    for k in range(6):
        d = np.zeros(6)
        d[k] = eps
        cols.append((fun(T.retract(d)) - fun(T.retract(-d))) / (2 * eps))
    return np.stack(cols, axis=1)


@pytest.fixture
def rng():
    return np.random.default_rng(3)


def test_so3_log_exp_round_trip_and_jacobian(rng):
    for _ in range(20):
        w = rng.normal(size=3)
        w *= rng.uniform(0.0, 3.0) / np.linalg.norm(w)
        assert np.allclose(so3_log(so3_exp(w)), w, atol=1e-9)
        d = rng.normal(size=3) * 1e-6
        lhs = so3_log(so3_exp(w) @ so3_exp(d))
        assert np.allclose(lhs, w + right_jacobian_inverse(w) @ d, atol=1e-11)


def test_visual_jacobians_match_numeric(rng):
    T_bs = _random_pose(rng, 0.2)
    for _ in range(5):
        Ti, Tj = _random_pose(rng), _random_pose(rng)
        R_meas = so3_exp(rng.normal(size=3))
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        lam = rng.normal()
        _, Hi, Hj, Hs = visual_residual(Ti, Tj, lam, R_meas, u, T_bs, jacobians=True)
        Ni = _numeric_pose_jacobian(lambda T: visual_residual(T, Tj, lam, R_meas, u, T_bs), Ti)
        Nj = _numeric_pose_jacobian(lambda T: visual_residual(Ti, T, lam, R_meas, u, T_bs), Tj)
        Ns = (visual_residual(Ti, Tj, lam + 1e-6, R_meas, u, T_bs) - visual_residual(Ti, Tj, lam - 1e-6, R_meas, u, T_bs)) / 2e-6
        np.testing.assert_allclose(Hi, Ni, atol=1e-6)
        np.testing.assert_allclose(Hj, Nj, atol=1e-6)
        np.testing.assert_allclose(Hs[:, 0], Ns, atol=1e-6)


def test_rotation_and_depth_jacobians_match_numeric(rng):
    T_bs = _random_pose(rng, 0.2)
    Ti, Tj = _random_pose(rng), _random_pose(rng)
    R_meas = so3_exp(rng.normal(size=3))
    _, Hi, Hj = rotation_residual(Ti, Tj, R_meas, T_bs, jacobians=True)
    np.testing.assert_allclose(Hi, _numeric_pose_jacobian(lambda T: rotation_residual(T, Tj, R_meas, T_bs), Ti), atol=1e-6)
    np.testing.assert_allclose(Hj, _numeric_pose_jacobian(lambda T: rotation_residual(Ti, T, R_meas, T_bs), Tj), atol=1e-6)
    lever = np.array([0.1, -0.3, 0.25])
    _, H = depth_residual(Ti, -4.0, lever, jacobians=True)
    np.testing.assert_allclose(H, _numeric_pose_jacobian(lambda T: depth_residual(T, -4.0, lever), Ti), atol=1e-6)


def test_visual_residual_zero_at_truth_and_sign_sensitive(rng):
    T_bs = _random_pose(rng, 0.2)
    Ti, Tj = _random_pose(rng), _random_pose(rng)
    Tci, Tcj = Ti.compose(T_bs), Tj.compose(T_bs)
    rel = Tci.between(Tcj)
    t = np.asarray(rel.translation())
    r = visual_residual(Ti, Tj, np.log(np.linalg.norm(t)), rel.rotation().matrix(), t / np.linalg.norm(t), T_bs)
    assert np.abs(r).max() < 1e-9
    # t and -t must not be confused (the reason this is not EssentialMatrixConstraint)
    r_flip = visual_residual(Ti, Tj, np.log(np.linalg.norm(t)), rel.rotation().matrix(), -t / np.linalg.norm(t), T_bs)
    assert np.linalg.norm(r_flip[3:]) == pytest.approx(2.0)


def test_visual_residual_does_not_reward_a_shorter_baseline(rng):
    """With the log-baseline at its best value, the direction cost is the same for any length of t_ij:
    a noisy direction must not pull the baseline towards zero (docs/odometry.md)."""
    T_bs = _random_pose(rng, 0.2)
    Ti = _random_pose(rng)
    u_true = np.array([0.6, 0.0, 0.8])
    u_noisy = so3_exp(np.array([0.0, np.radians(15.0), 0.0])) @ u_true  # a 15 deg direction error
    costs = []
    for length in (0.02, 0.2, 2.0):
        Tj = Ti.compose(T_bs).compose(gtsam.Pose3(gtsam.Rot3(), length * u_true)).compose(T_bs.inverse())
        lams = np.log(length) + np.linspace(-1.0, 1.0, 2001)
        costs.append(min(np.sum(visual_residual(Ti, Tj, lam, np.eye(3), u_noisy, T_bs)[3:] ** 2) for lam in lams))
    # min over s of |t/s - u|^2 is sin^2 of the angle between t and u (0.067 for 15 deg), whatever |t|
    np.testing.assert_allclose(costs, np.sin(np.radians(15.0)) ** 2 * np.ones(3), rtol=1e-3)


def test_factors_in_a_graph_recover_pose_from_direction_scale_and_depth():
    """LM on a visual factor, a known baseline and a depth reading recovers X_j from a wrong guess."""
    T_bs = gtsam.Pose3(gtsam.Rot3.Roll(np.pi), np.array([0.1, 0.0, 0.0]))  # camera looking down
    Ti = gtsam.Pose3()
    Tj_true = gtsam.Pose3(gtsam.Rot3.Yaw(0.2), np.array([2.0, 1.0, -0.5]))
    rel = Ti.compose(T_bs).between(Tj_true.compose(T_bs))
    t = np.asarray(rel.translation())
    X0, X1, S = gtsam.symbol("x", 0), gtsam.symbol("x", 1), gtsam.symbol("s", 0)
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.PriorFactorPose3(X0, Ti, gtsam.noiseModel.Isotropic.Sigma(6, 1e-4)))
    g.add(visual_factor(X0, X1, S, rel.rotation().matrix(), t, T_bs, gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))
    g.add(gtsam.PriorFactorVector(S, np.array([np.log(np.linalg.norm(t))]), gtsam.noiseModel.Isotropic.Sigma(1, 1e-3)))
    g.add(depth_factor(X1, -0.5, np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(1, 1e-3)))
    v = gtsam.Values()
    v.insert(X0, Ti)
    v.insert(X1, gtsam.Pose3(gtsam.Rot3.Yaw(0.1), np.array([1.5, 0.5, 0.3])))
    v.insert(S, np.array([0.0]))
    res = gtsam.LevenbergMarquardtOptimizer(g, v).optimize()
    np.testing.assert_allclose(np.asarray(res.atPose3(X1).translation()), [2.0, 1.0, -0.5], atol=1e-5)
    assert g.error(res) < 1e-8


def test_scale_ratio_factor_error():
    f = scale_ratio_factor(1, 2, np.log(2.0), gtsam.noiseModel.Isotropic.Sigma(1, 1.0))
    v = gtsam.Values()
    v.insert(1, np.array([0.0]))
    v.insert(2, np.array([np.log(2.0)]))
    assert f.error(v) == pytest.approx(0.0, abs=1e-12)
    v.update(2, np.array([np.log(2.0) + 0.5]))
    assert f.error(v) == pytest.approx(0.5 * 0.25)


def test_stationary_factor_is_zero_for_pure_rotation_and_grows_with_translation():
    from marvo.odometry.factors import stationary_factor

    T_bs = gtsam.Pose3(gtsam.Rot3.Roll(np.pi), np.array([0.1, 0.0, 0.0]))
    Ti = gtsam.Pose3(gtsam.Rot3.Yaw(0.3), np.array([1.0, 2.0, -5.0]))
    Tci = Ti.compose(T_bs)
    Tcj = gtsam.Pose3(Tci.rotation().compose(gtsam.Rot3.Pitch(0.05)), Tci.translation())  # turned in place
    Tj = Tcj.compose(T_bs.inverse())
    R_meas = Tci.between(Tcj).rotation().matrix()
    f = stationary_factor(1, 2, R_meas, T_bs, gtsam.noiseModel.Isotropic.Sigma(6, 0.01))
    v = gtsam.Values()
    v.insert(1, Ti)
    v.insert(2, Tj)
    assert f.error(v) < 1e-12
    v.update(2, Tj.compose(gtsam.Pose3(gtsam.Rot3(), np.array([0.02, 0.0, 0.0]))))
    assert f.error(v) == pytest.approx(0.5 * (0.02 / 0.01) ** 2, rel=1e-6)


def test_body_velocity_jacobians_match_numeric(rng):
    for _ in range(5):
        Ti, Tj = _random_pose(rng), _random_pose(rng)
        vi, vj = rng.normal(size=3), rng.normal(size=3)
        _, Hxi, Hvi, Hxj, Hvj = body_velocity_residual(Ti, vi, Tj, vj, jacobians=True)
        np.testing.assert_allclose(Hxi, _numeric_pose_jacobian(lambda T: body_velocity_residual(T, vi, Tj, vj), Ti), atol=1e-6)
        np.testing.assert_allclose(Hxj, _numeric_pose_jacobian(lambda T: body_velocity_residual(Ti, vi, T, vj), Tj), atol=1e-6)
        eye = np.eye(3) * 1e-6
        Nvi = np.stack([(body_velocity_residual(Ti, vi + d, Tj, vj) - body_velocity_residual(Ti, vi - d, Tj, vj)) / 2e-6
                        for d in eye], axis=1)
        Nvj = np.stack([(body_velocity_residual(Ti, vi, Tj, vj + d) - body_velocity_residual(Ti, vi, Tj, vj - d)) / 2e-6
                        for d in eye], axis=1)
        np.testing.assert_allclose(Hvi, Nvi, atol=1e-6)
        np.testing.assert_allclose(Hvj, Nvj, atol=1e-6)


def test_body_velocity_factor_lets_a_turn_turn_the_velocity_but_not_change_the_speed():
    """A vehicle turning 90 deg at 0.5 m/s forward: zero residual when the velocity turns with the hull, the
    full change when the world velocity stays (a drift sideways in the body) or the speed doubles."""
    Ti = gtsam.Pose3()
    Tj = gtsam.Pose3(gtsam.Rot3.Yaw(np.pi / 2), np.array([1.0, 1.0, 0.0]))
    vi, v_turned = np.array([0.5, 0.0, 0.0]), np.array([0.0, 0.5, 0.0])
    np.testing.assert_allclose(body_velocity_residual(Ti, vi, Tj, v_turned), 0.0, atol=1e-12)
    np.testing.assert_allclose(body_velocity_residual(Ti, vi, Tj, vi), [-0.5, -0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(body_velocity_residual(Ti, vi, Tj, 2 * v_turned), [0.5, 0.0, 0.0], atol=1e-12)
    values = gtsam.Values()
    values.insert(0, Ti)
    values.insert(1, vi)
    values.insert(2, Tj)
    values.insert(3, 2 * v_turned)
    f = body_velocity_factor(0, 1, 2, 3, gtsam.noiseModel.Isotropic.Sigma(3, 0.1))
    assert f.error(values) == pytest.approx(0.5 * (0.5 / 0.1) ** 2)
