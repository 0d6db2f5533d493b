"""The benchmark's BENCHMARKS.md handling: only its own section changes."""
from marvo.eval.bench_vo import SECTION, markdown_section
from marvo.io.atomic import replace_markdown_section as replace_section


def _results():
    row = {"method": "MARVO", "ate_sim3_m": 0.5, "ate_se3_m": 0.7, "rpe_deg_per_m": 0.2, "drift_pct": 1.5,
           "path_m": 40.0, "vertical_rmse_m": 0.01, "rtf": 1.2, "backend_p95_ms": 4.0, "matcher": "sift"}
    base = dict(row, method="ORB VO (frame-to-frame)", ate_se3_m=None, vertical_rmse_m=None, backend_p95_ms=None)
    return [{"dive": "survey 7C", "rows": [row, base]}, {"dive": "loop 7C", "rows": [dict(row, ate_sim3_m=1.5), base]}]


def test_markdown_section_averages_over_dives():
    md = markdown_section(_results(), "marvo bench vo", quick=False)
    assert md.startswith(SECTION + "\n")
    assert "| MARVO | 1.000 | 0.700 |" in md  # mean of 0.5 and 1.5
    assert "| ORB VO (frame-to-frame) | 0.500 | n/a |" in md
    assert "`marvo bench vo`" in md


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
    from marvo.eval.bench_vo import target_lines

    res = _results()
    slam = {"method": "ORB-SLAM3 mono", "ate_sim3_m": 2.0, "ate_se3_m": None, "rpe_deg_per_m": 1.0,
            "drift_pct": 5.0, "path_m": 40.0, "vertical_rmse_m": None, "rtf": 3.0, "backend_p95_ms": None, "matcher": "orb"}
    for d in res:
        d["rows"].append(dict(slam))
    res[0]["dive"] = "survey 7C 60s seed 1"
    text = "\n".join(target_lines(res))
    assert "1.75 % of the path (target < 1 %): MISSED" in text  # 0.7 m SE(3) ATE over 40 m
    assert "median 0.50, worst 0.75 over 2 dives (target <= 0.4)" in text  # 0.5/2 and 1.5/2
    assert "4.0-4.0 ms" in text and "1.20-1.20" in text
