import cv2
import numpy as np
import pytest

from marvo.errors import MarvoError
from marvo.io.atomic import replace_markdown_section as replace_section
from marvo.commands.bench import synth_command
from marvo.sim.bench import SECTION
from marvo.sim.contact_sheet import write_contact_sheet
from marvo.sim.scene import sample_pair_poses


@pytest.mark.parametrize("camera", ["down", "forward"])
def test_pair_poses_overlap_at_survey_altitudes(scene, camera):
    rng = np.random.default_rng(7)
    K = np.array([[60.0, 0, 39.5], [0, 60.0, 29.5], [0, 0, 1]])
    pair = sample_pair_poses(scene, rng, K, 80, 60, camera=camera, extent_m=20.0)
    assert pair.overlap >= 0.3 and pair.camera == camera
    for T in (pair.T_wc0, pair.T_wc1):
        np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9)
        altitude = T[2, 3] - float(scene.height_at(T[0, 3], T[1, 3]))
        assert 1.0 <= altitude <= 6.0
        looks_down = -T[2, 2]  # world z of the optical axis, negated
        assert looks_down > (0.9 if camera == "down" else 0.1)
    with pytest.raises(MarvoError):
        sample_pair_poses(scene, rng, K, 80, 60, camera="up")


def test_contact_sheet_is_one_png(small_dive, tmp_path):
    out = write_contact_sheet(small_dive, tmp_path / "sheet.png", other_water="7C")
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] > 400 and img.shape[1] > 800
    with pytest.raises(MarvoError, match="dive.yaml"):
        write_contact_sheet(tmp_path, tmp_path / "none.png")


def test_bench_writes_only_its_section(tmp_path):
    path = tmp_path / "BENCHMARKS.md"
    path.write_text("# Benchmarks\n\n## Physics\n\nphysics numbers\n\n## Zeta\n\nlast\n")
    synth_command(quick=True, json=str(tmp_path / "b.json"), benchmarks_path=path, sizes=((48, 36),))
    text = path.read_text()
    assert "physics numbers" in text and "## Zeta\n\nlast" in text and text.count(SECTION) == 1
    assert "48x36" in text and (tmp_path / "b.json").is_file()
    # replacing again keeps one section and the others untouched
    again = replace_section(text, SECTION + "\n\nnew\n")
    assert again.count(SECTION) == 1 and "new" in again and "physics numbers" in again and "## Zeta" in again


def test_a_lit_render_row_is_timed_whole_and_printed_without_stages():
    """The lamp row times one render_view call a frame (lamps and haze are not split into the stages) and
    its survey flies at 1.5 m; the section and the summary print it without stage figures."""
    from marvo.sim.bench import measure_dive, measure_render, render_section, summary_lines

    lit = measure_render(48, 36, 2, lights="pair")
    plain = measure_render(48, 36, 2)
    assert lit["camera"] == "down, lamps pair at 1.5 m" and lit["geometry_ms_per_frame"] is None
    assert lit["ms_per_frame"] > 0 and plain["geometry_ms_per_frame"] > 0
    dive = measure_dive(0.2, (48, 36), lights="pair")
    assert dive["frames"] == 3 and dive["lights"] == "pair at 1.5 m" and dive["fps"] > 0
    results = {"when": "now", "load": 0.0, "render": [plain, lit], "dives": [dive], "peak_rss_mb": 1.0}
    section = render_section(results, "marvo bench synth")
    assert "| 48x36 | down, lamps pair at 1.5 m | 2 |" in section and "- (one render_view call)" in section
    assert "Whole dive written to disk (`synth_dive`, 48x36, lamps pair at 1.5 m, 0.2 s, 3 frames" in section
    assert any("lamps pair" in line for line in summary_lines(results))


def test_contact_sheet_title_names_the_options_that_differ_from_the_defaults():
    from marvo.sim.contact_sheet import _flags

    assert _flags({"altitude": 1.5, "lights": "pair", "daylight": 0.2, "seabed": "mixed", "snow": 0.0,
                   "auto_exposure": True}) == " --altitude 1.5 --lights pair --daylight 0.2 --auto-exposure"
    assert _flags({"altitude": None, "lights": "none", "daylight": 1.0, "seabed": "mixed"}) == ""
