"""The global stages of the default: chordal initialisation, Shonan's certificate, the rule that runs
Shonan only when the certificate fails, SE(3), and SE-Sync's objective."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from marvo.io.posegraph import PoseGraph2D, PoseGraph3D
from marvo.pgo import optimize, solvers
from marvo.pgo.generate import manhattan_graph, with_rotation_noise
from marvo.pgo.optimize import optimize_3d, optimize_pose_graph_2d
from marvo.pgo.se2 import between
from marvo.pgo.sesync import sesync_objective

RL = {"steps": 20}


def _ring_2d(n=24, radius=5.0):
    """Exact measurements around a circle, one cycle (optimum F = 0), guess = truth."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    truth = np.stack([radius * np.cos(a), radius * np.sin(a), a + np.pi / 2], 1)
    edges = np.array([(k, (k + 1) % n) for k in range(n)])
    info = np.tile(np.diag([100.0, 100.0, 400.0]), (len(edges), 1, 1))
    return PoseGraph2D(np.arange(n), truth.copy(), edges, between(truth[edges[:, 0]], truth[edges[:, 1]]), info), truth


@pytest.fixture(scope="module")
def stalling_graph():
    """A 300-pose Manhattan graph with 0.3 rad of extra rotation noise, guess by dead reckoning: LM from
    the guess stalls at F 18489, Shonan+LM reaches 4883.38 (measured when the test was written)."""
    base = manhattan_graph(np.random.default_rng(1), 300, loop_probability=0.8)
    return with_rotation_noise(base, 0.3, np.random.default_rng(101))


def test_chordal_init_reaches_the_best_cost_where_lm_from_dead_reckoning_stalls(stalling_graph):
    g = stalling_graph
    lm = optimize_pose_graph_2d(g, "lm").cost
    shonan = optimize_pose_graph_2d(g, "shonan+lm").cost  # certified rotations from a random start
    chordal = optimize_pose_graph_2d(g, "chordal+lm").cost
    best = min(lm, shonan, chordal)
    assert lm > 1.5 * best, (lm, best)
    assert chordal <= 1.01 * best and shonan <= 1.01 * best, (chordal, shonan, best)
    default = optimize_pose_graph_2d(g, "default", RL)
    assert default.cost <= 1.01 * best
    # the certificate passed at the chordal rotations, so Shonan did not run
    assert default.stages["certificate"]["passed"] and "skipped" in default.stages["shonan(chordal)+lm"]
    assert default.winner in default.candidates and default.candidates[default.winner] == pytest.approx(default.cost)


def _local_minimum(g):
    """Rotations at a local minimum of rotation averaging that is not the global one: LM on the rotations
    from the dead-reckoning angles (on the stalling graph; LM on the full poses from them ends at F 18489)."""
    return solvers.refine_rotations_2d(g, g.poses[:, 2])


def test_certificate_passes_at_the_chordal_rotations_and_fails_at_a_local_minimum(stalling_graph):
    g = stalling_graph
    assert solvers.rotation_certificate_2d(g, optimize._chordal_2d(g)) >= -solvers.CERTIFICATE_TOLERANCE
    stuck = _local_minimum(g)
    assert solvers.rotation_certificate_2d(g, stuck) < -100 * solvers.CERTIFICATE_TOLERANCE
    # Shonan's staircase from there certifies other rotations, and LM from them reaches the best cost
    theta, eig = solvers.shonan_rotations_2d(g, stuck)
    assert eig >= -solvers.WARM_SHONAN_TOLERANCE
    best = optimize_pose_graph_2d(g, "chordal+lm").cost
    assert solvers.chi2_2d(g, solvers.lm_2d(g, solvers.poses_from_rotations_2d(g, theta))) <= 1.01 * best


def test_default_runs_shonan_when_the_certificate_fails(monkeypatch, stalling_graph):
    """A global initialisation that lands on a local minimum: the certificate catches it and Shonan
    repairs it, where LM from those rotations alone would stall far above."""
    g = stalling_graph
    stuck = _local_minimum(g)
    best = optimize_pose_graph_2d(g, "chordal+lm").cost
    assert solvers.chi2_2d(g, solvers.lm_2d(g, solvers.poses_from_rotations_2d(g, stuck))) > 1.5 * best
    monkeypatch.setattr(optimize, "_chordal_2d", lambda graph: stuck)
    res = optimize_pose_graph_2d(g, "default", RL)
    assert not res.stages["certificate"]["passed"]
    assert res.winner == "shonan(chordal)+lm" and res.cost <= 1.01 * best, res.stages


def test_rl_runs_on_small_graphs_only_and_lm_from_the_guess_only_when_it_starts_lower(monkeypatch):
    g, truth = _ring_2d()
    g = g.with_poses(optimize_pose_graph_2d(g, "lm").poses)  # a guess at the optimum
    res = optimize_pose_graph_2d(g, "default", RL)
    assert "F" in res.stages["lm"]  # the guess (F ~ 0) starts below the chordal start
    assert "no rotation" in res.stages["rl+lm"]["skipped"] and res.rl is None  # nothing for the agent
    poses = g.poses.copy()
    poses[:, 2] += np.random.default_rng(0).normal(0, 0.05, g.num_poses)  # rotations to correct
    g = g.with_poses(poses)
    res = optimize_pose_graph_2d(g, "default", RL)
    assert "F" in res.stages["rl+lm"] and 1 <= res.rl["steps"] <= RL["steps"]
    monkeypatch.setattr(optimize, "DEFAULT_RL_MAX_POSES", g.num_poses - 1)
    res = optimize_pose_graph_2d(g, "default", RL)
    assert "poses >" in res.stages["rl+lm"]["skipped"] and res.rl is None


def _ring_3d(n=20, seed=0):
    """A helix of SE(3) poses with exact measurements, chords included; guess = truth with every rotation
    replaced by a random one."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    R = Rotation.from_euler("zyx", np.stack([a, 0.3 * np.sin(3 * a), 0.2 * np.cos(2 * a)], 1))
    t = np.stack([5 * np.cos(a), 5 * np.sin(a), np.sin(2 * a)], 1)
    edges = np.array([(k, (k + 1) % n) for k in range(n)] + [(0, n // 2), (n // 4, 3 * n // 4)])
    Ri = R[edges[:, 0]]
    meas = np.concatenate([Ri.inv().apply(t[edges[:, 1]] - t[edges[:, 0]]), (Ri.inv() * R[edges[:, 1]]).as_quat()], 1)
    info = np.tile(np.diag([10, 10, 10, 100, 100, 100.0]), (len(edges), 1, 1))
    guess = np.concatenate([t, Rotation.random(n, random_state=seed).as_quat()], 1)
    guess[0, 3:] = R[0].as_quat()
    return PoseGraph3D(np.arange(n), guess, edges, meas, info)


def test_se3_default_reaches_the_optimum_where_lm_from_the_guess_stalls():
    g = _ring_3d()
    lm = optimize_3d(g, "lm")
    assert lm.cost > 1.0
    for method in ("chordal+lm", "shonan+lm", "default"):
        res = optimize_3d(g, method, RL)
        assert res.cost < 1e-6, (method, res.cost)
        assert sesync_objective(g, res.poses) < 1e-6
    res = optimize_3d(g, "default", RL)
    assert res.stages["certificate"]["passed"] and res.winner in res.candidates


def test_sesync_objective_by_hand_2d():
    # edge 0 -> 1 measures (1, 0, 0) with information diag(4, 1, 9): tau = 2 / (1/4 + 1) = 1.6, kappa = 9.
    # poses (0, 0, 0) and (1, 2, pi/3): ||R(pi/3) - I||_F^2 = 4 (1 - cos pi/3) = 2; t residual (0, 2).
    g = PoseGraph2D(np.arange(2), np.array([[0, 0, 0], [1, 2, np.pi / 3]]), np.array([[0, 1]]),
                    np.array([[1.0, 0, 0]]), np.diag([4.0, 1, 9])[None])
    assert sesync_objective(g) == pytest.approx(9 * 2 + 1.6 * 4)


def test_sesync_objective_by_hand_3d():
    # pose 1: rotated 90 deg about z, at (0, 0, 1); pose 2 exactly where edge 1 -> 2 (1 m along x, 90 deg
    # about z) puts it from pose 1 (at (0, 1, 1), turned 180 deg), so only edge 0 -> 1 (identity measured)
    # costs. Information diag(t 1, 2, 4; R 1, 1, 2):
    # tau = 3 / (1 + 1/2 + 1/4) = 12/7, kappa = 3 / (2 (1 + 1 + 1/2)) = 0.6;
    # ||Rz(90) - I||_F^2 = 4 (1 - cos 90) = 4, translation residual (0, 0, 1).
    qz = [0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)]
    poses = np.array([[0, 0, 0, 0, 0, 0, 1], [0, 0, 1, *qz], [0, 1, 1, 0, 0, 1, 0]], float)
    meas = np.array([[0, 0, 0, 0, 0, 0, 1], [1, 0, 0, *qz]], float)
    info = np.tile(np.diag([1, 2, 4, 1, 1, 2.0]), (2, 1, 1))
    g = PoseGraph3D(np.arange(3), poses, np.array([[0, 1], [1, 2]]), meas, info)
    assert sesync_objective(g) == pytest.approx(0.6 * 4 + 12 / 7)
