"""SE(3) -> SE(2) projection and lifting back."""
import numpy as np
from scipy.spatial.transform import Rotation

from marvo.pgo import solvers
from marvo.pgo.lift import lift_to_se3, project_to_se2
from marvo.pgo.se2 import between
from pgo_testdata import graph3d


def test_projection_of_a_consistent_graph_is_consistent():
    g3 = graph3d()
    g2 = project_to_se2(g3)
    pred = between(g2.poses[g2.edges[:, 0]], g2.poses[g2.edges[:, 1]])
    np.testing.assert_allclose(pred, g2.measurements, atol=1e-9)
    assert solvers.chi2_2d(g2) < 1e-15 and solvers.chi2_3d(g3) < 1e-15


def test_lifting_the_projection_gives_back_the_poses():
    g3 = graph3d(1)
    lifted = lift_to_se3(g3, project_to_se2(g3).poses)
    np.testing.assert_allclose(lifted[:, :3], g3.poses[:, :3], atol=1e-12)
    dq = (Rotation.from_quat(lifted[:, 3:]).inv() * Rotation.from_quat(g3.poses[:, 3:])).magnitude()
    assert dq.max() < 1e-9


def test_planar_information_is_the_marginal_xy_yaw_block():
    g3 = graph3d(2)
    A = np.random.default_rng(0).normal(size=(6, 6))
    g3.information[:] = A @ A.T + np.eye(6)
    g2 = project_to_se2(g3)
    cov = np.linalg.inv(g3.information[0])[np.ix_([0, 1, 5], [0, 1, 5])]
    np.testing.assert_allclose(np.linalg.inv(g2.information[0]), cov, rtol=1e-9)
