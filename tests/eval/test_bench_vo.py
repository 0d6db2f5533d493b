"""The benchmark's BENCHMARKS.md handling: only its own section changes; targets read off the rows."""
from marvo.eval.bench_vo import SECTION, markdown_section, target_lines
from marvo.io.atomic import replace_markdown_section as replace_section


def _row(method, **kw):
    row = {"method": method, "ate_sim3_m": 0.5, "ate_se3_m": 0.7, "rpe_deg_per_m": 0.2, "drift_pct": 1.5,
           "path_m": 40.0, "vertical_rmse_m": 0.01, "rtf": 1.2, "backend_p95_ms": 4.0, "matcher": "orb",
           "tracked": 1.0, "match_ms_per_frame": 20.0, "loops": 2}
    row.update(kw)
    return row


def _results():
    base = _row("ORB VO (frame-to-frame)", ate_se3_m=None, vertical_rmse_m=None, backend_p95_ms=None, tracked=None)
    return [{"dive": "survey 7C 60s seed 3 320x240", "rows": [_row("MARVO (orb)"), _row("MARVO (marvo)", ate_se3_m=0.1, rtf=0.8, match_ms_per_frame=120.0), base]},
            {"dive": "survey 9C 60s seed 6 640x480", "rows": [_row("MARVO (orb)", ate_sim3_m=1.5, tracked=0.1, ate_se3_m=20.0,
                                                                   sim3_scale=0.25),
                                                              _row("MARVO (marvo)", tracked=0.95, ate_se3_m=1.0), base]}]


def test_markdown_section_averages_over_dives_and_names_front_ends():
    md = markdown_section(_results(), "marvo bench vo", quick=False)
    from marvo.odometry.config import LearnedFrontendConfig

    # the learned rows say which weights and which front-end settings ran
    assert "`marvo-small.pt` (" in md and f"`learned.encoding: {LearnedFrontendConfig().encoding}`" in md
    assert md.startswith(SECTION + "\n")
    assert "| MARVO (orb) | 1.000 | 10.350 |" in md  # means of 0.5/1.5 and 0.7/20
    assert "| ORB VO (frame-to-frame) | 0.500 | n/a |" in md
    assert "320x240, 640x480" in md and "`marvo bench vo`" in md
    assert "| survey 9C 60s seed 6 640x480 | 40.0 | MARVO (orb) | 1.500 | 0.250 | 20.000 | 50.00 |" in md
    # a results file written before the rows held their Sim(3) scale reads n/a there
    assert "| survey 7C 60s seed 3 320x240 | 40.0 | MARVO (orb) | 0.500 | n/a | 0.700 |" in md


def test_replace_section_keeps_other_sections():
    other = "# Benchmarks\n\n## Matching\n\nkeep me\n\n"
    md = markdown_section(_results(), "marvo bench vo", quick=True)
    once = replace_section(other, md)
    assert once.startswith(other) and SECTION in once
    twice = replace_section(once + "## PGO\n\nalso keep\n", md.replace("1.000", "9.000"))
    assert twice.count(SECTION) == 1 and "9.000" in twice and "1.000" not in twice
    assert "keep me" in twice and "also keep" in twice
    assert replace_section("", md).startswith("# Benchmarks")


def test_target_lines_read_the_targets_off_the_rows():
    res = _results()
    slam = _row("ORB-SLAM3 mono", ate_sim3_m=2.0, ate_se3_m=None, vertical_rmse_m=None, backend_p95_ms=None, rtf=3.0)
    for d in res:
        d["rows"].append(dict(slam))
    text = "\n".join(target_lines(res))
    # 0.1 m of 40 m = 0.25 % for the learned front end, 0.7 m = 1.75 % for orb
    assert "MARVO (marvo), SE(3) ATE on 7C surveys: 0.25 % (survey 7C 60s seed 3 320x240) (target <= 0.5 %): met" in text
    assert "MARVO (orb), SE(3) ATE on 7C surveys: 1.75 %" in text and "MISSED" in text
    assert "MARVO (orb) on 9C surveys and transects: survey 9C 60s seed 6 640x480: 10 % tracked, 50.00 %" in text
    assert "MARVO (marvo) on 9C surveys and transects: survey 9C 60s seed 6 640x480: 95 % tracked, 2.50 % (target >= 90 % tracked and <= 3 %): met" in text
    assert "MARVO (marvo) no worse than MARVO (orb) (SE(3) ATE, same dive): met on every dive." in text
    assert "real-time factor 0.80-1.20 (target >= 1) and matcher cost 20-120 ms per frame" in text
    assert "median 0.50, worst 0.75 over 2 dives (target <= 0.4)" in text  # 0.5/2 and 1.5/2
    res[1]["rows"][1]["ate_se3_m"] = 30.0
    text = "\n".join(target_lines(res))
    # the missed dive shows both front ends' SE(3) and Sim(3) errors: here the learned path's shape is the better one
    assert ("MISSED on 1 dive(s): survey 9C 60s seed 6 640x480 (75.00 vs 50.00 %; Sim(3) ATE 0.500 m vs 1.500 m "
            "(scale 0.250))." in text)
    assert "Sim(3) ATE (the path's shape, without its metric scale) no worse than MARVO (orb)'s on 2 of 2 dives" in text
    res[1]["rows"][1]["ate_sim3_m"] = 2.0
    assert "on 1 of 2 dives" in "\n".join(target_lines(res))


def test_a_jpeg_recorded_dive_counts_for_no_worse_than_orb_but_not_for_the_7c_survey_target():
    res = _results()
    res.append({"dive": "survey 7C 20s seed 4 320x240 JPEG q50",
                "rows": [_row("MARVO (orb)", ate_se3_m=100.0, tracked=0.45), _row("MARVO (marvo)", ate_se3_m=0.8)]})
    text = "\n".join(target_lines(res))
    assert "JPEG" not in text.split("7C surveys:")[1].split("\n")[0]  # 2 % there would miss the 0.5 % target
    assert "MARVO (marvo), SE(3) ATE on 7C surveys: 0.25 % (survey 7C 60s seed 3 320x240) (target <= 0.5 %): met" in text
    assert "met on every dive" in text
    res[-1]["rows"][1]["ate_se3_m"] = 200.0
    assert "MISSED on 1 dive(s): survey 7C 20s seed 4 320x240 JPEG q50 (500.00 vs 250.00 %" in "\n".join(target_lines(res))
    assert "320x240, 640x480" in markdown_section(res, "marvo bench vo --quick", quick=True)


def test_loop_precision_and_recall_are_read_off_the_rows():
    res = _results()
    res[0]["rows"][0].update(loop_precision=1.0, loop_recall=0.9, true_revisits=40)
    res[0]["rows"][1].update(loop_precision=0.5, loop_recall=0.5, true_revisits=40)
    res[1]["rows"][0].update(loop_precision=None, loop_recall=None, true_revisits=0, loops=0)
    res[1]["rows"][1].update(loop_precision=1.0, loop_recall=None, true_revisits=0)
    text = "\n".join(target_lines(res))
    assert ("MARVO (orb) loops: precision 1.00 at worst (target 1.00 on every dive), recall 0.90 "
            "(survey 7C 60s seed 3 320x240) (target >= 0.80): met.") in text
    assert "MARVO (marvo) loops: precision 0.50 at worst" in text and text.count("MISSED") >= 1
    # no dive that revisits a place: recall is not claimed
    for d in res:
        for r in d["rows"]:
            r["loop_recall"] = None
    res[0]["rows"][1]["loop_precision"] = 1.0
    assert "precision met, recall not measured (no dive revisits a place)" in "\n".join(target_lines(res))
    md = markdown_section(res, "marvo bench vo", quick=False)
    assert "| 2 (P 1.00, R n/a of 40) |" in md and "| 0 (P n/a, R n/a of 0) |" in md


def test_an_interrupted_bench_resumes_from_its_results_file(tmp_path, monkeypatch):
    """Results are written after each dive; ``resume`` keeps those dives and runs only the rest, in order."""
    import json
    import sys

    import pytest

    from marvo.errors import MarvoError
    from marvo.eval import bench_vo

    dives = [("survey", "7C", 1.0, (32, 24)), ("transect", "9C", 1.0, (32, 24)), ("loop", "3C", 1.0, (32, 24))]
    monkeypatch.setattr(bench_vo, "QUICK_DIVES", dives)
    monkeypatch.setattr(bench_vo, "_synth", lambda out, *a, **k: out)
    monkeypatch.setitem(sys.modules, "pyorbslam3", None)  # no ORB-SLAM3 vocabulary to build
    ran = []

    def methods(seq, work, vocabulary, quick):
        ran.append(seq.name)
        if len(ran) == 2 and not resumed:
            raise KeyboardInterrupt  # the machine went away during the second dive
        return [_row("MARVO (orb)", ate_se3_m=0.1 * len(ran))]

    monkeypatch.setattr(bench_vo, "run_dive_methods", methods)
    path = tmp_path / "vo.json"
    resumed = False
    with pytest.raises(KeyboardInterrupt):
        bench_vo.run_bench(quick=True, progress_json=path)
    first = json.loads(path.read_text())
    assert [r["dive"] for r in first] == ["survey 7C 1s seed 0 32x24"]
    resumed = True
    ran.clear()
    results = bench_vo.run_bench(quick=True, progress_json=path, resume=True)
    assert ran == ["dive1", "dive2"]  # the first dive was kept, not run again
    assert [r["dive"] for r in results] == [bench_vo._dive_name(n, d) for n, d in enumerate(dives)]
    assert results[0] == first[0] and json.loads(path.read_text()) == results
    path.write_text("not json")
    with pytest.raises(MarvoError, match="vo.json: not a `marvo bench vo --json` results file"):
        bench_vo.run_bench(quick=True, progress_json=path, resume=True)
    with pytest.raises(MarvoError, match="--resume needs --json"):
        bench_vo.run_bench(quick=True, resume=True)


def test_the_full_runs_lit_and_shallow_dives_pass_their_options_to_the_simulator(tmp_path, monkeypatch):
    """Every option a bench dive names is one ``synth_dive`` takes, reaches it, and names the dive."""
    import inspect

    import marvo.sim.dive as dive_module
    from marvo.eval import bench_vo

    accepted = set(inspect.signature(dive_module.synth_dive).parameters)
    extra = [d for d in bench_vo.FULL_DIVES if len(d) > 5]
    assert {d[5]["label"] for d in extra} == {"lit 1.5 m", "shallow caustics", "H.264 q50"}
    seen = []
    monkeypatch.setattr(dive_module, "synth_dive", lambda **kw: seen.append(kw))
    for n, d in enumerate(bench_vo.FULL_DIVES):
        if len(d) > 5:
            assert set(d[5]) - {"label"} <= accepted, set(d[5]) - accepted
            bench_vo._synth(tmp_path / "d", d[2], n, d[1], d[0], d[3], d[4], d[5])
            assert {k: seen[-1][k] for k in d[5] if k != "label"} == {k: v for k, v in d[5].items() if k != "label"}
            assert "label" not in seen[-1] and bench_vo._dive_name(n, d).endswith(" " + d[5]["label"])
    assert seen[0]["lights"] == "pair" and seen[0]["altitude"] == 1.5 and seen[1]["caustics"] is True
    assert seen[2]["compression"] == "h264" and seen[2]["quality"] == 50  # the options replace the JPEG default
    assert seen[0]["compression"] == "none"


def test_without_pyav_the_video_dive_is_left_out_and_the_others_keep_their_seeds(tmp_path, monkeypatch):
    import sys

    from marvo.eval import bench_vo

    monkeypatch.setitem(sys.modules, "av", None)
    monkeypatch.setitem(sys.modules, "pyorbslam3", None)
    ran = []
    monkeypatch.setattr(bench_vo, "FULL_DIVES", [("survey", "3C", 1.0, (32, 24)), ("survey", "7C", 1.0, (32, 24), None,
                                                bench_vo.H264_7C), ("loop", "3C", 1.0, (32, 24))])
    monkeypatch.setattr(bench_vo, "_synth", lambda out, seconds, seed, *a: ran.append(seed) or out)
    monkeypatch.setattr(bench_vo, "run_dive_methods", lambda seq, out, vocabulary, quick: [])
    results = bench_vo.run_bench(quick=False)
    assert ran == [0, 2]  # the loop keeps seed 2
    assert [r["dive"] for r in results] == ["survey 3C 1s seed 0 32x24", "loop 3C 1s seed 2 32x24"]


def test_what_the_images_add_is_read_against_the_no_vision_row():
    from marvo.eval.bench_vo import NO_VISION

    res = _results()
    res[1]["rows"].append(_row(NO_VISION, ate_se3_m=1.2, tracked=0.0))
    res[1]["seabed_transmission"] = [6.5e-4, 9.2e-4, 1.2e-6]
    text = "\n".join(target_lines(res))
    # 1.2 m of 40 m without vision, orb 20 m = 50 %, marvo 1.0 m = 2.5 %; the 7C dive has no such row
    assert ("What the images add (SE(3) ATE % with and without vision): survey 9C 60s seed 6 640x480: no vision "
            "3.00 %, orb 50.00 %, marvo 2.50 %, seabed transmission G 9.2e-04.") in text
    assert "survey 7C 60s seed 3 320x240: no vision" not in text
    assert "survey 9C 60s seed 6 640x480: 95 % tracked, 2.50 % (seabed transmission G 9.2e-04)" in text


def test_seabed_transmission_is_the_median_of_the_stored_fields(tmp_path):
    """Against exp(-beta range) computed here: two frames, a sky pixel (range 0) that must not count."""
    import numpy as np

    from marvo.eval.bench_vo import seabed_transmission

    d = tmp_path / "mav0" / "water0" / "data"
    d.mkdir(parents=True)
    rng = np.array([[2.0, 3.0], [4.0, 0.0]], np.float32)
    for n, b in enumerate((0.5, 1.0)):
        np.savez(d / f"{n}.npz", range=rng, beta=np.full((2, 2, 3), b, np.float32) * [1.0, 2.0, 3.0],
                 B_inf=np.zeros(3, np.float32))
    got = seabed_transmission(tmp_path, every=1)
    # per frame the median over the 3 seabed pixels is the one at 3 m; then the median of the two frames
    want = [np.median([np.exp(-0.5 * c * 3.0), np.exp(-1.0 * c * 3.0)]) for c in (1.0, 2.0, 3.0)]
    np.testing.assert_allclose(got, want, rtol=1e-6)
    assert seabed_transmission(tmp_path / "nowhere") is None
