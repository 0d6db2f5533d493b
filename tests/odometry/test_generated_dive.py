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
