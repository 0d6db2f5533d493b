"""``marvo run`` on a short dive from the simulator (160x120: few features, so a loose bound)."""
import json

import numpy as np
import torch

from marvo.cli import main
from marvo.io.trajectory import read_tum

torch.set_num_threads(1)


def test_generated_dive_gets_a_pose_per_frame_and_bounded_error(tmp_path):
    seq = tmp_path / "dive"
    assert main(["synth", "dive", str(seq), "--seconds", "6", "--seed", "2", "--water", "3C",
                 "--trajectory", "survey", "--resolution", "160x120"]) == 0
    out = tmp_path / "run"
    assert main(["run", str(seq), "--out", str(out), "--matcher", "orb", "--no-pgo"]) == 0
    t, xyz, _ = read_tum(out / "trajectory.tum")
    assert len(t) == len(list((seq / "mav0" / "cam0" / "data").glob("*.png")))
    assert np.all(np.isfinite(xyz))
    m = json.loads((out / "metrics.json").read_text())
    # at this resolution vision drops out half the time; IMU and pressure must still bound the error
    assert m["ate_se3_m"] < 0.5 * m["path_length_m"], m
    assert m["vertical_rmse_m"] < 0.05, m
    # the loop search replayed on the run's keyframes: this 6 s survey revisits nothing, so no loop is found
    # and the keyframes come back unchanged, with the same SE(3) ATE before and after
    from marvo.errors import MarvoError
    from marvo.eval.loop_check import replay_loops

    # the replay's overlap gate reads each keyframe's scene distance out of the log: the constraints' unit-baseline
    # median depths times the estimated baselines, which come out at the true median depth of the frames seen at
    # the estimate's scale (this 6 s run's metric scale is off by its Sim(3) scale, about 1.2)
    from marvo.eval.loop_check import keyframes_of_log
    from marvo.eval.trajectory import load_trajectory
    from marvo.io.sequence import Sequence
    from marvo.odometry.loop_closure import scene_distances

    rows = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    kf = keyframes_of_log(rows)
    assert len(kf.constraints) >= len(rows) // 2
    distances = scene_distances(kf, load_trajectory(out / "keyframes.tum")[1])
    s = Sequence.open(seq)
    true = np.array([np.median(d[d > 0]) for d in (s.depth(f) for f in kf.frames)])
    s.close()
    assert np.median(np.abs(distances * m["sim3_scale"] / true - 1)) < 0.05, (m["sim3_scale"], np.c_[distances, true])
    r = replay_loops(seq, out, tmp_path / "replay")
    assert r["loops"] == 0 and r["true_revisits"] == 0, r
    assert r["ate_se3_after_m"] == r["ate_se3_before_m"] and 0 < r["ate_se3_before_m"] < 0.5 * r["path_m"], r
    t0, xyz0, q0 = read_tum(out / "keyframes.tum")
    t1, xyz1, q1 = read_tum(tmp_path / "replay" / "keyframes.tum")
    np.testing.assert_allclose(xyz1, xyz0, atol=1e-6)
    # no two keyframes of a 6 s dive are the 15 s apart a loop candidate needs
    from marvo.eval.loop_check import candidate_check

    assert candidate_check(seq, out) == []
    (out / "summary.json").unlink()
    try:
        replay_loops(seq, out, tmp_path / "replay2")
        raise AssertionError("a run folder without summary.json was taken")
    except MarvoError as err:
        assert "summary.json" in str(err) and "--no-pgo" in str(err)
    try:
        candidate_check(seq, out)
        raise AssertionError("a run folder without summary.json was taken")
    except MarvoError as err:
        assert "summary.json" in str(err) and "--candidates" in str(err)
