"""Pair sources on real RGB-D frames (tests/data/rgbd/kinect) and the benchmark's metrics and section."""
from pathlib import Path

import numpy as np
import pytest
import torch

from marvo.errors import MarvoError
from marvo.eval.bench_matching import SECTION, evaluate_pair, markdown_section
from marvo.io.atomic import replace_markdown_section as replace_section
from marvo.matching import get_matcher
from marvo.matching.pairs import RGBDPairSource
from marvo.matching.supervision import warp_points

KINECT = Path(__file__).resolve().parents[1] / "data" / "rgbd" / "kinect"


@pytest.fixture(scope="module")
def kinect_pair():
    return RGBDPairSource(KINECT, (160, 120), seed=0).pair(0, 1, water_type="II")


def test_rgbd_pair_geometry_aligns_the_real_images(kinect_pair):
    p = kinect_pair
    H, W = p["depth0"].shape
    ys, xs = np.mgrid[0:H, 0:W]
    pts = torch.from_numpy(np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float32))[None]
    t = lambda a: torch.from_numpy(np.asarray(a, np.float32))[None]  # noqa: E731
    valid, warped = warp_points(pts, t(p["depth0"]), t(p["depth1"]), t(p["T_0to1"]), t(p["K"]), t(p["K"]))
    valid, warped = valid[0].numpy(), warped[0].numpy()
    assert valid.mean() > 0.1  # the two real frames overlap (the camera turns by 25 degrees between them)
    # sampling image 1 where the ground truth says the pixels went reproduces image 0 far better than
    # sampling it at the same pixels: the real poses, depth and intrinsics are consistent
    g0 = p["image0"].mean(-1).ravel()[valid]
    g1 = p["image1"].mean(-1)
    wx, wy = np.round(warped[valid]).astype(int).T
    same = np.abs(g0 - g1.ravel()[valid]).mean()
    moved = np.abs(g0 - g1[wy, wx]).mean()
    assert moved < 0.7 * same
    assert p["B_inf"].shape == (3,) and p["beta0"].shape == (H, W, 3) and p["water"] == "II"


def test_rgbd_source_errors(tmp_path):
    with pytest.raises(MarvoError, match="no such folder"):
        RGBDPairSource(tmp_path / "none")
    (tmp_path / "color").mkdir()
    (tmp_path / "depth").mkdir()
    with pytest.raises(MarvoError):
        RGBDPairSource(tmp_path)


class _TruthMatcher:
    """Returns ground-truth correspondences of ``pair`` (a stand-in with a known answer)."""

    def __init__(self, pair):
        H, W = pair["depth0"].shape
        ys, xs = np.mgrid[0:H:4, 0:W:4]
        pts = torch.from_numpy(np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float32))[None]
        t = lambda a: torch.from_numpy(np.asarray(a, np.float32))[None]  # noqa: E731
        valid, warped = warp_points(pts, t(pair["depth0"]), t(pair["depth1"]), t(pair["T_0to1"]), t(pair["K"]), t(pair["K"]))
        self.k0, self.k1 = pts[0][valid[0]].numpy(), warped[0][valid[0]].numpy()

    def match(self, a, b):
        return {"keypoints0": self.k0, "keypoints1": self.k1, "confidence": np.ones(len(self.k0), np.float32)}


def test_true_matches_give_the_true_pose_and_shuffled_ones_fail(kinect_pair):
    truth = _TruthMatcher(kinect_pair)
    r = evaluate_pair(truth, kinect_pair)
    assert r["matches"] > 100 and r["inlier_ratio"] > 0.8
    assert r["error"] < 1.0  # degrees: the benchmark's pose convention agrees with the pairs'
    rng = np.random.default_rng(0)
    truth.k1 = truth.k1[rng.permutation(len(truth.k1))]
    assert evaluate_pair(truth, kinect_pair)["error"] > 5.0


def test_benchmark_section_replaces_only_its_own():
    results = {"when": "now", "quick": True, "torch_threads": 1, "load_average": 1.0, "missing": {"xfeat": "not installed"},
               "matchers": {"orb": {"parameters": 0, "seconds_320x240": {"wall": 0.01, "cpu": 0.01},
                                    "seconds_640x480": {"wall": 0.03, "cpu": 0.02},
                                    "splits": {"planar-clear": {"pairs": 2, "auc": [10.0, 20.0, 30.0],
                                                                "matches": 100.0, "inlier_ratio": 0.5}}}}}
    results["matchers"]["marvo"] = dict(results["matchers"]["orb"], parameters=2e6, working_size="160x120",
                                        seconds_shipped_320x240={"wall": 0.09, "cpu": 0.08})
    results["matchers"]["loftr"] = dict(results["matchers"]["marvo"], parameters=1.9e6)
    section = markdown_section(results, "marvo bench matching --quick")
    assert section.startswith(SECTION) and "10.0/20.0/30.0" in section and "xfeat" in section
    assert "| 160x120: 0.090 (0.080) |" in section and "native |" in section
    assert "as shipped (working size 160x120) on 320x240 inputs: 0.080 s CPU per pair on one thread (met)" in section
    text = "# Benchmarks\n\n## Physics\nphys\n\n## Matching\nold\n\n## VO\nvo\n"
    new = replace_section(text, section)
    assert "old" not in new and "## Physics\nphys" in new and new.endswith("## VO\nvo\n")
    assert replace_section("# Benchmarks\n", section).count(SECTION) == 1


def test_simulator_pairs_overlap_and_carry_every_field():
    from marvo.matching.sim_pairs import SimPairSource, overlap_fraction

    p = SimPairSource((96, 72), seed=2).sample(water_type="3C")
    assert p["image0"].shape == (72, 96, 3) and p["image0"].dtype == np.float32
    assert 0.0 <= p["image0"].min() and p["image0"].max() <= 1.0
    assert p["beta0"].shape == (72, 96, 3) and (p["range0"] > 0).all() and p["water"] == "3C"
    assert overlap_fraction(p["depth0"], p["depth1"], p["T_0to1"], p["K"]) >= 0.2


def test_simulator_pairs_take_named_seabeds_in_turn_and_look_at_a_structures_site(monkeypatch):
    """Scenes take the named seabeds in turn by scene seed; over a wreck the first view is drawn near the site,
    where the structure lies (not anywhere in 300 m); a name the simulator does not know is refused. The
    default stays the mixed seabed the benchmark's held-out pairs were drawn on."""
    import marvo.sim.scene as scene_module
    from marvo.errors import MarvoError
    from marvo.matching.sim_pairs import SITE_EXTENT_M, SimPairSource

    src = SimPairSource((96, 72), seed=5, seabeds=("sand", "wreck"))
    assert {src._scene_for(k).seabed for k in range(4)} == {"sand", "wreck"}
    drawn, original = [], scene_module.sample_pair_poses

    def recording(scene, rng, **kwargs):
        poses = original(scene, rng, **kwargs)
        drawn.append((scene.site, poses.T_wc0[:2, 3]))
        return poses

    monkeypatch.setattr(scene_module, "sample_pair_poses", recording)
    wreck = SimPairSource((96, 72), seed=5, seabeds=("wreck",))
    for _ in range(2):
        assert wreck.sample(water_type="3C")["seabed"] == "wreck"
    assert len(drawn) == 2
    for site, xy in drawn:
        assert site is not None and np.all(np.abs(xy - np.asarray(site[:2])) <= SITE_EXTENT_M)
    assert SimPairSource((96, 72), seed=2).sample(water_type="3C")["seabed"] == "mixed"
    with pytest.raises(MarvoError, match="--seabed 'coral'"):
        SimPairSource((96, 72), seabeds=("coral",))


def test_reused_simulator_pairs_alternate_swapped_views_with_consistent_geometry():
    from marvo.matching.sim_pairs import SimPairSource, overlap_fraction

    src = SimPairSource((96, 72), seed=3, reuse=3)
    a, b, c, d = (src.sample() for _ in range(4))
    assert a is c and np.array_equal(b["image0"], a["image1"]) and np.array_equal(b["depth1"], a["depth0"])
    np.testing.assert_allclose(b["T_0to1"] @ a["T_0to1"], np.eye(4), atol=1e-5)
    # the swapped pair is a valid pair: image 1's cells land in image 0 with agreeing depth
    assert overlap_fraction(b["depth0"], b["depth1"], b["T_0to1"], b["K"]) >= 0.2
    assert not np.array_equal(d["image0"], a["image0"])  # the fourth draw is a fresh render


def test_degenerate_matches_count_as_a_failed_pose(kinect_pair):
    class Collinear:
        def match(self, a, b):
            k = np.stack([np.linspace(10, 100, 30), np.full(30, 50.0)], 1).astype(np.float32)
            return {"keypoints0": k, "keypoints1": k + 1.0, "confidence": np.ones(30, np.float32)}

    r = evaluate_pair(Collinear(), kinect_pair)
    assert r["matches"] == 30 and r["error"] > 5.0  # no crash, and no false success


def test_validation_run_scores_user_weights_on_pairs_apart_from_the_held_out_split(tmp_path, monkeypatch):
    from marvo.cli import main
    from marvo.eval.bench_matching import held_out_pairs, parse_weights, run_benchmark
    from marvo.matching.para_loftr import PARALoFTR
    from marvo.matching.presets import build_config
    from marvo.matching.weights import export_model

    monkeypatch.setenv("MARVO_CACHE", str(tmp_path / "cache"))
    val = next(held_out_pairs("sim-clear", 1, validation=True))
    test = next(held_out_pairs("sim-clear", 1))
    assert not np.allclose(val["image0"], test["image0"])
    with pytest.raises(MarvoError, match="no validation split"):
        next(held_out_pairs("rgbd-real", 1, validation=True))

    torch.manual_seed(0)
    path = export_model(PARALoFTR(build_config("tiny", "marvo")), tmp_path / "t.pt", {"steps": 7})
    res = run_benchmark(True, matchers=("orb",), pairs=1, validation=True, timing=False,
                        weights={"mine": str(path), **parse_weights([f"big={path},threshold=0.05,resolution=192x144"])})
    assert set(res["matchers"]) == {"orb", "mine", "big"} and res["matchers"]["mine"]["trained_steps"] == 7
    assert res["matchers"]["big"]["working_size"] == "192x144" and res["matchers"]["mine"]["working_size"] == "160x120"
    assert set(res["matchers"]["orb"]["splits"]) == {"sim-clear", "sim-coastal", "sim-turbid"}  # no RGB-D in validation
    section = markdown_section(res, "marvo bench matching --validation")
    assert "validation run" in section and "s/pair" not in section and "Targets" not in section

    assert parse_weights(["a=b=c", "x=/p,threshold=0.1"]) == {"a": {"path": "b=c"}, "x": {"path": "/p", "threshold": 0.1}}
    for bad in (["nolabel"], ["a=/p,threshold=high"], ["a=/p,resolution=320"], ["a=/p,colour=1"]):
        with pytest.raises(MarvoError, match="LABEL=PATH"):
            parse_weights(bad)
    # a matching-only option on another bench is a one-line error, not a TypeError
    assert main(["bench", "pgo", "--weights", "a=b", "--no-write"]) == 2
    assert main(["bench", "matching", "--weights", f"w={tmp_path / 'missing.pt'}", "--no-write"]) == 2


def test_time_matcher_runs_on_the_threads_it_is_given():
    from marvo.eval.bench_matching import time_matcher

    seen = []

    class Probe:
        def match(self, a, b):
            seen.append(torch.get_num_threads())
            return {}

    before = torch.get_num_threads()
    pairs = [{"image0": np.zeros((24, 32, 3)), "image1": np.zeros((24, 32, 3))}]
    time_matcher(Probe(), pairs, (32, 24), 2)
    time_matcher(Probe(), pairs, (32, 24), 1, threads=2)
    assert seen == [1, 1, 1, 2, 2] and torch.get_num_threads() == before


def test_true_gamma_inverts_in_linear_light():
    """Gamma from the true fields is computed in linear light: on an image made by Eq. 6 in linear light it
    is mean_c J / I of the linear values, relative to its geometric mean as PARA bounds its own; for the
    first weights' sRGB grid image it decodes first (and not mean_c J / I of the encoded values)."""
    from marvo.eval.bench_matching import true_gamma
    from marvo.physics.formation import simplified_formation
    from marvo.physics.sensor import linear_to_srgb

    rng = np.random.default_rng(0)
    J = rng.uniform(0.2, 0.8, (6, 8, 3)).astype(np.float32)
    z = rng.uniform(1.0, 3.0, (6, 8)).astype(np.float32)
    beta = np.array([0.6, 0.3, 0.25], np.float32)
    B = np.array([0.05, 0.2, 0.25], np.float32)
    I_lin = simplified_formation(J, z, np.broadcast_to(beta, J.shape).copy(), B)
    ratio = (J / I_lin).mean(-1)
    wide = {"gamma_eps": 1e-6, "gamma_min": 0.0, "gamma_max": 1e9}
    g = true_gamma(I_lin, np.broadcast_to(beta, J.shape).copy(), B, z, {**wide, "physics": "linear"})
    np.testing.assert_allclose(g, ratio / np.exp(np.log(ratio).mean()), rtol=2e-3)
    old = true_gamma(linear_to_srgb(I_lin), np.broadcast_to(beta, J.shape).copy(), B, z, {**wide, "physics": "srgb-absolute"})
    np.testing.assert_allclose(old, ratio, rtol=2e-3)
    assert not np.allclose(old, (J / linear_to_srgb(I_lin)).mean(-1), rtol=0.05)
    clamped = true_gamma(I_lin, np.broadcast_to(beta, J.shape).copy(), B, z,
                         {"gamma_eps": 1e-6, "gamma_min": 0.25, "gamma_max": 1.05, "physics": "linear"})
    assert clamped.max() <= 1.05 and np.isclose(clamped.max(), 1.05)


def test_physics_heads_score_the_fields_against_an_independent_constant(tmp_path):
    """The constant baseline's beta L1, recomputed here from the cached validation and held-out pairs, and
    a model's fields scored on the same pairs."""
    from marvo.eval.bench_matching import cached_pairs, physics_heads, physics_lines, physics_fields
    from marvo.matching.learned import LearnedMatcher
    from marvo.matching.para_loftr import PARALoFTR
    from marvo.matching.presets import build_config

    torch.manual_seed(0)
    m = LearnedMatcher(PARALoFTR(build_config("tiny", "marvo")))
    res = physics_heads({"tiny": m, "orb": get_matcher("orb")}, ["sim-turbid"], 2, tmp_path)
    assert set(res) == {"tiny", "constant"}  # a matcher without PARA has no physics heads
    e, c = res["tiny"]["sim-turbid"], res["constant"]["sim-turbid"]
    assert e["pairs"] == c["pairs"] == 2 and e["beta_l1"] > 0 and -1 <= e["beta_corr"] <= 1

    val = list(cached_pairs("sim-turbid", 2, tmp_path, validation=True))
    by_type: dict[str, list] = {}
    for p in val:
        by_type.setdefault(p["water"], []).append(p["beta0"].reshape(-1, 3).mean(0))
    errs = []
    for p in cached_pairs("sim-turbid", 2, tmp_path):
        if p["water"] not in by_type:
            continue
        truth = physics_fields(m, p)["truth"]["beta"]
        errs.append(np.abs(np.mean(by_type[p["water"]], axis=0) - truth).ravel())
    assert np.isclose(c["beta_l1"], np.concatenate(errs).mean(), rtol=1e-5)

    text = "\n".join(physics_lines(res))
    assert "| tiny | sim-turbid (2) |" in text and "| constant | sim-turbid (2) |" in text
    verdict = "met" if e["beta_l1"] <= 0.7 * c["beta_l1"] else "MISSED"
    assert f"target 30 % lower: {verdict}" in text
