"""The optimiser: methods, the default's guarantee, SE(3) graphs, the CLI handler."""
import numpy as np
import pytest

from pgo_testdata import DATA, chain_graph, graph3d
from marvo.cli import main
from marvo.errors import MarvoError
from marvo.io.posegraph import PoseGraph3D, read_pose_graph
from marvo.pgo import solvers
from marvo.pgo.optimize import optimize_3d, optimize_pose_graph_2d, optimize_pose_graph_3d
from marvo.pgo.policy import load_policy, rl_refine_rotations

RL = {"steps": 40}


@pytest.fixture(scope="module")
def noisy_loop():
    g, _ = chain_graph(np.linspace(0, 4 * np.pi, 40, endpoint=False), noise_theta=0.3, seed=4)
    return g


def test_default_reaches_the_best_method(noisy_loop):
    methods = ("lm", "lago+lm", "chordal+lm", "shonan+lm", "rl+lm", "default")
    results = {m: optimize_pose_graph_2d(noisy_loop, m, RL) for m in methods}
    best = min(r.cost for r in results.values())
    # LM from the guess is not among the default's candidates here (the guess starts higher than the
    # chordal start); the two local solutions agree to GTSAM's relative stopping tolerance (1e-5)
    assert results["default"].cost <= results["lm"].cost * (1 + 1e-5)
    assert results["default"].cost <= best * 1.01
    # 40 poses: the agent runs; every stage is logged, with its time
    assert set(results["default"].candidates) >= {"chordal+lm", "rl+lm"}
    assert list(results["default"].stages) == ["chordal rotations", "certificate", "shonan(chordal)+lm",
                                               "chordal+lm", "lm", "rl+lm"]
    assert all(s["seconds"] >= 0 for s in results["default"].stages.values())


def test_default_skips_the_agent_where_no_rotation_is_left_to_correct():
    """Rotations that meet every edge (a loop whose translation alone disagrees, as in the odometry's graphs
    before loops measure rotation): the agent, which moves only rotations, is not run, the reason is
    logged, and the default still reaches LM's optimum; with a rotation error it runs (test above)."""
    from dataclasses import replace

    g, _ = chain_graph(np.linspace(0, 2 * np.pi, 30, endpoint=False))
    meas = g.measurements.copy()
    meas[-1, :2] += (0.4, -0.3)  # the loop edge's translation off, its rotation right
    g = replace(g, measurements=meas)
    result = optimize_pose_graph_2d(g, "default", RL)
    assert "no rotation for the agent to correct" in result.stages["rl+lm"]["skipped"] and result.rl is None
    assert result.cost <= optimize_pose_graph_2d(g, "lm").cost * (1 + 1e-5)
    lifted = optimize_3d(graph3d(), "default", RL)  # consistent rotations on SE(3) too
    assert "no rotation" in lifted.stages["rl+lm"]["skipped"]


def _oc_log(g, theta):
    from marvo.pgo.se2 import log_weights, orientation_cost

    return orientation_cost(theta, g.edges, g.measurements[:, 2], log_weights(g.measurements, 0.5))


def _random_rollout_oc(g, mode, steps=30, seed=0):
    from marvo.pgo.env import PoseGraphEnv

    env = PoseGraphEnv(g, beta=0.5, max_steps=steps, mode=mode)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        env.step(rng.uniform(-1, 1, 4 if mode == "select" else 1).astype(np.float32))
    return env.best_oc


def _policy_gain(g, mode):
    agent, meta = load_policy()
    assert meta["action_dim"] == 4
    out = rl_refine_rotations(g, agent, beta=0.5, mode=mode, steps=30)
    assert out["theta"].shape == (g.num_poses,)
    # what it reports is what its angles give (OC_log, Eq. 10 with Eq. 11 weights, recomputed here)
    oc = _oc_log(g, out["theta"])
    assert oc == pytest.approx(out["oc_log_best"], rel=1e-6)
    assert out["oc_log_start"] == pytest.approx(_oc_log(g, g.poses[:, 2]), rel=1e-6)
    return oc, out["oc_log_start"], _random_rollout_oc(g, mode)


def test_shipped_policy_cycling_lowers_the_orientation_cost_more_than_random_actions(noisy_loop):
    oc, start, random_oc = _policy_gain(noisy_loop, "cycle")
    assert oc < 0.9 * start and oc < random_oc, (oc, start, random_oc)


@pytest.mark.xfail(strict=True, reason="the shipped edge-selecting policy leaves this noisy loop's OC_log "
                   "unchanged in 30 and in 100 steps (1.982 before and after; cycling reaches 1.599 and 1.362)")
def test_shipped_policy_selecting_edges_lowers_the_orientation_cost_more_than_random_actions(noisy_loop):
    oc, start, random_oc = _policy_gain(noisy_loop, "select")
    assert oc < 0.9 * start and oc < random_oc, (oc, start, random_oc)


def test_se3_graph_optimises_and_keeps_roll_pitch_z_start():
    g3 = graph3d(3, n=8)
    noisy = g3.with_poses(g3.poses.copy())
    noisy.poses[3:, 0] += 0.5  # a translation error the loop closures expose
    for method in ("lm", "default"):
        res = optimize_3d(noisy, method, RL)
        assert res.cost == pytest.approx(solvers.chi2_3d(noisy, res.poses)) and res.cost < 1e-8
    out = optimize_pose_graph_3d(noisy, "rl+lm", RL)
    assert isinstance(out, PoseGraph3D) and solvers.chi2_3d(out) < 1e-8


def test_cli_writes_g2o_from_toro_input(tmp_path, capsys):
    out = tmp_path / "w100_opt.g2o"
    assert main(["pgo", "optimize", str(DATA / "w100.graph"), "--out", str(out), "--method", "lm"]) == 0
    g_in, g_out = read_pose_graph(DATA / "w100.graph"), read_pose_graph(out)
    assert solvers.chi2_2d(g_out) < solvers.chi2_2d(g_in)
    assert solvers.chi2_2d(g_out) == pytest.approx(solvers.chi2_2d(g_in, solvers.lm_2d(g_in)), rel=1e-9)


def test_unknown_method_and_bad_file_exit_with_code_2(tmp_path, capsys):
    assert main(["pgo", "optimize", str(DATA / "w100.graph"), "--out", str(tmp_path / "o.g2o"), "--method", "magic"]) == 2
    bad = tmp_path / "bad.g2o"
    bad.write_text("VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n")
    assert main(["pgo", "optimize", str(bad), "--out", str(tmp_path / "o.g2o")]) == 2
    assert "refers to vertex 1" in capsys.readouterr().err
    with pytest.raises(MarvoError, match="choose one of"):
        optimize_pose_graph_2d(read_pose_graph(DATA / "w100.graph"), "best")


def test_missing_policy_is_a_clean_error(tmp_path):
    with pytest.raises(MarvoError, match="marvo train pgo"):
        load_policy(tmp_path / "none.pt")


def test_out_that_is_a_folder_fails_before_optimising(tmp_path, capsys):
    assert main(["pgo", "optimize", str(DATA / "w100.graph"), "--out", str(tmp_path), "--method", "lm"]) == 2
    err = capsys.readouterr().err
    assert "is a folder" in err and err.count("\n") == 1
