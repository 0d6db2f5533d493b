"""SE(2) math and costs against hand-computed values and independent implementations."""
import gtsam
import numpy as np
import pytest
from scipy.linalg import expm

from marvo.errors import MarvoError
from marvo.pgo import se2, solvers
from marvo.io.posegraph import PoseGraph2D


def test_residual_of_a_hand_made_edge():
    # X_i at the origin, X_j at (1, 0, 0.1); measurement says (1, 0, 0): the residual is Log of (0, 0, 0.1)
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.1]])
    e = se2.edge_residuals(poses, np.array([[0, 1]]), np.array([[1.0, 0.0, 0.0]]))
    np.testing.assert_allclose(e, [[0.0, 0.0, 0.1]], atol=1e-12)
    # chi2 with information diag(1, 1, 100): 100 * 0.1^2
    F = se2.chi2_cost(poses, np.array([[0, 1]]), np.array([[1.0, 0.0, 0.0]]), np.diag([1.0, 1.0, 100.0])[None])
    assert F == pytest.approx(1.0)


def test_chi2_matches_gtsam_on_random_graph():
    rng = np.random.default_rng(3)
    n, edges = 6, np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 5], [0, 3], [1, 5]])
    A = rng.normal(size=(len(edges), 3, 3))
    info = A @ np.transpose(A, (0, 2, 1)) + np.eye(3)
    g = PoseGraph2D(np.arange(n), rng.normal(size=(n, 3)), edges, rng.normal(size=(len(edges), 3)), info)
    assert se2.chi2_cost(g.poses, g.edges, g.measurements, g.information) == pytest.approx(solvers.chi2_2d(g), rel=1e-10)


def test_exp_map_matches_matrix_exponential_and_log_inverts_it():
    rng = np.random.default_rng(0)
    for v in list(rng.normal(size=(20, 3)) * [2, 2, 3]) + [np.array([0.3, -0.2, 0.0])]:
        hat = np.array([[0, -v[2], v[0]], [v[2], 0, v[1]], [0, 0, 0]])
        M = expm(hat)
        p = se2.exp_map(v)
        np.testing.assert_allclose(p[:2], M[:2, 2], atol=1e-9)
        assert np.cos(p[2]) == pytest.approx(M[0, 0]) and np.sin(p[2]) == pytest.approx(M[1, 0])
        if abs(v[2]) < np.pi:
            np.testing.assert_allclose(se2.log_map(p), v, atol=1e-9)
        np.testing.assert_allclose(gtsam.Pose2.Expmap(v).translation(), p[:2], atol=1e-9)


def test_retraction_wraps_theta_and_is_right_multiplication():
    poses = np.array([[1.0, 2.0, 3.0], [0.0, 0.0, -3.1]])
    out = se2.retract(poses, 0, np.array([0.5, -0.25, 0.5]))
    assert -np.pi <= out[0, 2] < np.pi and out[0, 2] == pytest.approx(3.5 - 2 * np.pi)
    expected = gtsam.Pose2(*poses[0]).compose(gtsam.Pose2.Expmap(np.array([0.5, -0.25, 0.5])))
    np.testing.assert_allclose(out[0, :2], [expected.x(), expected.y()], atol=1e-12)
    np.testing.assert_array_equal(out[1], poses[1])


def test_orientation_cost_against_hand_value_and_log_weights():
    theta = np.array([0.0, 0.5, 1.0])
    edges = np.array([[0, 1], [1, 2]])
    meas_theta = np.array([0.5, 0.3])  # residuals 0 and 0.2
    # ||R(a) - R(b)||_F^2 = 4 (1 - cos(a - b))
    R = se2.rotation_matrices
    by_hand = np.sqrt(np.sum((R(theta[0] + 0.5) - R(theta[1])) ** 2) + np.sum((R(theta[1] + 0.3) - R(theta[2])) ** 2))
    assert se2.orientation_cost(theta, edges, meas_theta) == pytest.approx(by_hand)
    assert by_hand == pytest.approx(np.sqrt(4 * (1 - np.cos(0.2))))
    meas = np.array([[1.0, 0.0, 0.5], [3.0, 0.0, 0.3]])
    w0 = se2.log_weights(meas, 0.0)
    assert se2.orientation_cost(theta, edges, meas_theta, w0) == pytest.approx(se2.orientation_cost(theta, edges, meas_theta))
    w = se2.log_weights(meas, 0.5)
    np.testing.assert_allclose(w, 1 + 0.5 * np.log1p(np.array([1.0, 3.0]) / 2.0))
    oc_log = se2.orientation_cost(theta, edges, meas_theta, w)
    assert oc_log == pytest.approx(np.sqrt(w[1] * 4 * (1 - np.cos(0.2))))


def test_log_weights_stay_positive_on_short_edges_and_reject_negative_beta():
    meas = np.array([[1e-6, 0, 0], [1.0, 0, 0], [10.0, 0, 0]])
    assert np.all(se2.log_weights(meas, 5.0) >= 1.0)
    with pytest.raises(MarvoError, match="beta"):
        se2.log_weights(meas, -0.1)
