"""The benchmark's report: targets judged from rows, our section replaced and the others kept."""
from marvo.io.atomic import write_markdown_section as write_section
from marvo.pgo.bench import SECTION, check_targets, render_section


def _rows():
    rows = []
    for method, F, s in (("lm", 100.0, 1.0), ("shonan+lm", 50.0, 9.0), ("rl+lm b=0.5 select", 80.0, 3.0),
                         ("default", 50.2, 5.0)):
        rows.append({"graph": "M3500a (+0.1 rad)", "poses": 3500, "edges": 5453, "method": method, "F": F,
                     "seconds": s, "error": None})
    return rows


def test_targets_are_judged_from_the_rows():
    lines = "\n".join(check_targets(_rows()))
    assert "within 1%" in lines and "NOT within" not in lines
    assert "rl+lm (b=0.5, select) F 80 vs lm 100: lower" in lines and "not slower" in lines
    bad = _rows()
    bad[3]["F"] = 60.0
    assert "NOT within 1%" in "\n".join(check_targets(bad))


def test_section_replaces_only_ours(tmp_path):
    path = tmp_path / "BENCHMARKS.md"
    path.write_text(f"# Benchmarks\n\n## Matching\n\nkeep me\n\n{SECTION}\n\nold numbers\n\n## VO\n\nkeep too\n")
    write_section(path, render_section(_rows(), quick=True))
    text = path.read_text()
    assert "keep me" in text and "keep too" in text and "old numbers" not in text
    assert text.count(SECTION) == 1 and "| M3500a (+0.1 rad) | 3500 | 5453 |" in text
    assert "marvo bench pgo --quick" in text
