"""The odometry's one configuration: the YAML round trip, overrides, bad files, and a run that records it."""
import dataclasses
import json

import numpy as np
import pytest
import yaml

from marvo.cli import main
from marvo.errors import MarvoError
from marvo.io.trajectory import read_tum
from marvo.odometry.config import OdometryConfig, config_from_dict, config_to_dict, config_yaml, read_config

from odometry.planar_dive import write_dive


def test_config_show_is_every_default_with_a_comment_and_reads_back_as_the_defaults(capsys):
    assert main(["config", "show"]) == 0
    text = capsys.readouterr().out
    assert text.strip() == config_yaml().strip()
    assert config_from_dict(yaml.safe_load(text), "show") == OdometryConfig()
    leaves = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#") and not ln.rstrip().endswith(":")
              and ":" in ln.split("#")[0] and not ln.split("#")[0].rstrip().endswith(":")]
    assert len(leaves) > 60
    assert [ln for ln in leaves if "#" not in ln] == []  # every setting says what it is


def test_a_partial_file_overrides_only_what_it_names(tmp_path):
    path = tmp_path / "rig.yaml"
    path.write_text("frontend:\n  min_inliers: 30\n  coverage_grid: [4, 3]\nloops:\n  radius_m: 6\n"
                    "depth:\n  sigma_m: 0.02\nsmoother:\n  lag_s: 1.5\n")
    cfg = read_config(path)
    default = OdometryConfig()
    assert cfg.frontend.min_inliers == 30 and cfg.frontend.coverage_grid == (4, 3) and cfg.loops.radius_m == 6.0
    assert cfg.depth.sigma_m == 0.02 and cfg.smoother.lag_s == 1.5
    assert dataclasses.replace(cfg.frontend, min_inliers=15, coverage_grid=(8, 6)) == default.frontend
    assert cfg.smoother.prior_vel_sigma == default.smoother.prior_vel_sigma and cfg.pose_graph == default.pose_graph


def test_numbers_in_exponent_form_are_numbers(tmp_path):
    """YAML 1.1 (PyYAML) reads 1e-3 and 1.0e9 as strings; a float setting takes them as the numbers they are,
    and a word is still refused."""
    path = tmp_path / "rig.yaml"
    path.write_text("learned:\n  min_ratio_sigma: 1e-3\nloops:\n  max_structure_ratio: 1.0e9\n")
    assert yaml.safe_load(path.read_text())["learned"]["min_ratio_sigma"] == "1e-3"
    cfg = read_config(path)
    assert cfg.learned.min_ratio_sigma == 0.001 and cfg.loops.max_structure_ratio == 1e9
    path.write_text("learned:\n  min_ratio_sigma: small\n")
    with pytest.raises(MarvoError, match="min_ratio_sigma' is 'small'; write a number"):
        read_config(path)


@pytest.mark.parametrize("text, message", [
    ("frontend:\n  min_inlier: 30\n", r"rig.yaml: frontend: 'min_inlier' is not a setting of FrontendConfig"),
    ("smoother:\n  lag_s: long\n", r"rig.yaml: smoother: 'lag_s' is 'long'; write a number"),
    ("pgo: 1\n", r"'pgo' is 1; write true or false"),
    ("frontend:\n  min_inliers: 2.5\n", "write an integer"),
    ("frontend:\n  min_inliers: 2\n", "min_inliers must be at least 5"),
    ("loops:\n  rotation: images\n", "loops.rotation is 'yaw', 'estimate' or 'measured'"),
    ("loops:\n  candidate_rank: size\n", "loops.candidate_rank is 'appearance' or 'overlap'"),
    ("loops:\n  revisit_overlap: 1.5\n", "revisit_overlap a share of the view"),
    ("loops:\n  max_structure_ratio: 0.5\n", "loops.max_structure_ratio must be at least 1"),
    ("learned:\n  min_ratio_sigma: 0\n", "learned.min_ratio_sigma must be positive"),
    ("frontend:\n  ratio_fallback_factor: 0.5\n", "frontend.ratio_fallback_factor must be at least 1"),
    ("learned:\n  ratio_sigma_reference_variance: -1\n", "learned.ratio_sigma_reference_variance must be at least 0"),
    ("smoother:\n  body_velocity_sigma: [0.05, 0, 0.05]\n", "smoother.body_velocity_sigma must be three positive numbers"),
    ("smoother:\n  body_velocity_sigma: 0.05\n", "write a list of 3 values"),
    ("smoother:\n  min_still_gyro_bias_sigma: 0\n", "min_still_gyro_bias_sigma must be positive"),
    ("frontend: [1, 2]\n", "expected a mapping"),
    ("frontend:\n  ransac_px: [1\n", "not valid YAML"),
])
def test_a_bad_config_file_is_a_one_line_error_naming_the_setting(tmp_path, text, message):
    path = tmp_path / "rig.yaml"
    path.write_text(text)
    with pytest.raises(MarvoError, match=message) as err:
        read_config(path)
    assert "\n" not in str(err.value)


def test_a_run_takes_its_settings_from_the_file_under_its_flags_and_records_them(tmp_path):
    seq = write_dive(tmp_path / "seq", seconds=2.0)
    path = tmp_path / "rig.yaml"
    path.write_text("matcher: sift\npressure: false\nfrontend:\n  kf_max_interval_s: 0.3\n")
    assert main(["run", str(seq), "--out", str(tmp_path / "out"), "--config", str(path), "--matcher", "orb"]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["matcher"] == "orb" and summary["config"]["matcher"] == "orb"  # the flag over the file
    assert summary["pressure"] is False and summary["config"]["pressure"] is False
    assert summary["config"]["frontend"]["kf_max_interval_s"] == 0.3
    # a keyframe at least every 0.3 s instead of every 1 s (the defaults give 3 keyframes, 1 s apart, here)
    t_kf, _, _ = read_tum(tmp_path / "out" / "keyframes.tum")
    assert summary["keyframes"] >= 6 and np.diff(t_kf).max() < 0.45
    assert config_to_dict(config_from_dict(summary["config"], "summary")) == summary["config"]
