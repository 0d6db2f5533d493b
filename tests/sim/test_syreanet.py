"""marvo synth underwater: real RGB-D frames in, underwater frames and water fields out; every bad input."""
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from marvo.cli import main
from marvo.physics.water import JERLOV_TYPES

torch.set_num_threads(1)
RGBD = Path(__file__).resolve().parents[1] / "data" / "rgbd"
# intrinsics and depth scale from ../shared/data/README.md (kinect: mm; icl: 1/5000 m, negative fy)
KINECT = (518.0, 519.0, 325.5, 253.5, 1000.0)
ICL = (481.2, -480.0, 319.5, 239.5, 5000.0)


@pytest.mark.parametrize("name", ["kinect", "icl"])
def test_real_frames_convert_with_the_right_shapes_sizes_and_ranges(name, tmp_path):
    fx, fy, cx, cy, scale = KINECT if name == "kinect" else ICL
    out = tmp_path / "uw"
    flags = ["--water", "3C", "--seed", "4"] if name == "kinect" else []
    assert main(["synth", "underwater", str(RGBD / name), str(out), *flags]) == 0
    depth_files = sorted((RGBD / name / "depth").iterdir())
    assert sorted(p.stem for p in (out / "rgb").iterdir()) == [p.stem for p in depth_files] == ["1", "2"]
    types, veils = set(), []
    for depth_file in depth_files:
        rgb_in = cv2.imread(str(RGBD / name / "color" / f"{depth_file.stem}.png"))
        rgb_out = cv2.imread(str(out / "rgb" / f"{depth_file.stem}.png"), cv2.IMREAD_UNCHANGED)
        assert rgb_out.shape == rgb_in.shape == (480, 640, 3) and rgb_out.dtype == np.uint8
        assert not np.array_equal(rgb_out, rgb_in)
        fields = np.load(out / "water" / f"{depth_file.stem}.npz")
        depth = cv2.imread(str(depth_file), cv2.IMREAD_UNCHANGED) / scale
        assert fields["beta"].shape == (480, 640, 3) and fields["range"].shape == (480, 640)
        assert fields["B_inf"].shape == (3,) and np.all((0 <= fields["B_inf"]) & (fields["B_inf"] <= 1))
        assert np.all(fields["beta"] > 0) and np.all(fields["beta"] < 5)
        valid = fields["valid"]
        np.testing.assert_array_equal(valid, depth > 0)
        # range is metric along the ray: at least the z-depth, equal to it on the optical axis
        rng = fields["range"]
        assert np.all(rng[valid] >= depth[valid] * (1 - 1e-6))
        v, u = np.mgrid[0:480, 0:640]
        by_hand = depth * np.sqrt(((u - cx) / fx) ** 2 + ((v - cy) / fy) ** 2 + 1)
        np.testing.assert_allclose(rng[valid], by_hand[valid], rtol=1e-6)
        assert np.all(rng > 0) and rng.max() < 15
        types.add(str(fields["type"]))
        veils.append(fields["B_inf"])
    # one water draw for the whole input: both frames see the same water
    assert len(types) == 1 and types <= set(JERLOV_TYPES)
    np.testing.assert_array_equal(veils[0], veils[1])
    if name == "kinect":
        assert types == {"3C"}
    assert (out / "water.yaml").is_file() and (out / "pose.txt").read_text() == (RGBD / name / "pose.txt").read_text()
    assert [float(x) for x in (out / "intrinsics.txt").read_text().split()] == [fx, fy, cx, cy]


def _tiny_tum(root: Path, depth_shift_s=0.01):
    """A TUM RGB-D folder with three tiny frames; the third depth is 30 ms off (not associated)."""
    (root / "rgb").mkdir(parents=True)
    (root / "depth").mkdir()
    rgb_lines, depth_lines = [], []
    for i, t in enumerate((100.0, 100.1, 100.2)):
        cv2.imwrite(str(root / "rgb" / f"{t:.6f}.png"), np.full((6, 8, 3), 40 * (i + 1), np.uint8))
        cv2.imwrite(str(root / "depth" / f"{t:.6f}.png"), np.full((6, 8), 10000, np.uint16))
        rgb_lines.append(f"{t:.6f} rgb/{t:.6f}.png")
        shift = depth_shift_s if i < 2 else 0.03
        depth_lines.append(f"{t + shift:.6f} depth/{t:.6f}.png")
    (root / "rgb.txt").write_text("# timestamp filename\n" + "\n".join(rgb_lines) + "\n")
    (root / "depth.txt").write_text("# timestamp filename\n" + "\n".join(depth_lines) + "\n")


def test_tum_folder_associates_within_20ms_and_uses_scale_5000(tmp_path):
    _tiny_tum(tmp_path / "tum")
    out = tmp_path / "out"
    assert main(["synth", "underwater", str(tmp_path / "tum"), str(out), "--intrinsics", "4,4,3.5,2.5"]) == 0
    assert sorted(p.name for p in (out / "rgb").iterdir()) == ["100.000000.png", "100.100000.png"]
    fields = np.load(out / "water" / "100.000000.npz")
    assert fields["range"].min() == pytest.approx(2.0 * np.sqrt(1 + (0.5 / 4) ** 2 * 2), rel=1e-5)
    out2 = tmp_path / "out2"
    assert main(["synth", "underwater", str(tmp_path / "tum"), str(out2), "--intrinsics", "4,4,3.5,2.5",
                 "--depth-scale", "1000"]) == 0
    assert np.load(out2 / "water" / "100.000000.npz")["range"].min() == pytest.approx(10.0 * np.sqrt(1 + 2 / 64), rel=1e-5)


def _small_folder(root: Path, rgb_shape=(6, 8, 3), depth=None, intrinsics=True) -> Path:
    (root / "color").mkdir(parents=True)
    (root / "depth").mkdir()
    cv2.imwrite(str(root / "color" / "a.png"), np.full(rgb_shape, 90, np.uint8))
    cv2.imwrite(str(root / "depth" / "a.png"), np.full((6, 8), 1500, np.uint16) if depth is None else depth)
    if intrinsics:
        (root / "intrinsics.txt").write_text("4 4 3.5 2.5\n")
    return root


def _fails(args, capsys, *fragments):
    assert main(["synth", "underwater", *map(str, args)]) == 2
    err = capsys.readouterr().err.strip()
    # the progress bar may have started on stderr; the error is the one last line
    assert "Traceback" not in err
    err = err.splitlines()[-1]
    assert err.startswith("marvo: error: ") and err.count("\r") == 0
    for fragment in fragments:
        assert fragment in err
    return err


def test_small_folder_converts_deterministically(tmp_path):
    source = _small_folder(tmp_path / "in")
    for out in (tmp_path / "a", tmp_path / "b"):
        assert main(["synth", "underwater", str(source), str(out), "--water", "9C", "--seed", "2"]) == 0
    assert cv2.imread(str(tmp_path / "a" / "rgb" / "a.png")).shape == (6, 8, 3)
    assert (tmp_path / "a" / "rgb" / "a.png").read_bytes() == (tmp_path / "b" / "rgb" / "a.png").read_bytes()
    assert main(["synth", "underwater", str(source), str(tmp_path / "c"), "--water", "9C", "--seed", "3"]) == 0
    assert (tmp_path / "c" / "rgb" / "a.png").read_bytes() != (tmp_path / "a" / "rgb" / "a.png").read_bytes()


def test_bad_inputs_get_one_line_errors_naming_the_file(tmp_path, capsys):
    _fails([tmp_path / "nowhere", tmp_path / "o"], capsys, "nowhere", "no such folder")
    (tmp_path / "empty").mkdir()
    _fails([tmp_path / "empty", tmp_path / "o"], capsys, "empty", "color/")
    no_k = _small_folder(tmp_path / "no_k", intrinsics=False)
    _fails([no_k, tmp_path / "o"], capsys, "no_k", "--intrinsics")
    small = _small_folder(tmp_path / "small_depth", depth=np.full((3, 4), 1500, np.uint16))
    _fails([small, tmp_path / "o"], capsys, "small_depth/depth/a.png", "4x3", "8x6")
    broken = _small_folder(tmp_path / "broken")
    (broken / "color" / "a.png").write_bytes(b"not a png")
    _fails([broken, tmp_path / "o"], capsys, "broken/color/a.png", "cannot read")
    good = _small_folder(tmp_path / "good")
    _fails([good, tmp_path / "o", "--water", "8C"], capsys, "--water: unknown water type '8C'", "I IA IB II III 1C 3C 5C 7C 9C")
    zero = _small_folder(tmp_path / "zero", depth=np.zeros((6, 8), np.uint16))
    _fails([zero, tmp_path / "o"], capsys, "zero/depth/a.png", "all zero")
    eight_bit = _small_folder(tmp_path / "eight", depth=np.full((6, 8), 9, np.uint8))
    _fails([eight_bit, tmp_path / "o"], capsys, "eight/depth/a.png", "16-bit")
    metres = _small_folder(tmp_path / "metres")
    (metres / "depth" / "a.png").unlink()
    cv2.imwrite(str(metres / "depth" / "a.tiff"), np.full((6, 8), 1.5, np.float32))  # float, in metres
    _fails([metres, tmp_path / "o"], capsys, "metres/depth/a.tiff", "--depth-scale 1")
    _fails([good, tmp_path / "o", "--depth-scale", "1"], capsys, "good/depth/a.png", "median depth 1.5e+03 m")
    bad_k = _small_folder(tmp_path / "bad_k", intrinsics=False)
    (bad_k / "camera.yaml").write_text("fx: 4\nfy: 4\n")
    _fails([bad_k, tmp_path / "o"], capsys, "bad_k/camera.yaml", "fx, fy, cx, cy")
    _tiny_tum(tmp_path / "tum_bad")
    (tmp_path / "tum_bad" / "depth.txt").write_text("100.0\n")
    _fails([tmp_path / "tum_bad", tmp_path / "o", "--intrinsics", "4,4,3.5,2.5"], capsys, "depth.txt:1", "timestamp filename")
    assert not (tmp_path / "o" / "rgb").exists() or not any((tmp_path / "o" / "rgb").iterdir())


def test_holes_take_the_nearest_measured_value():
    from marvo.sim.syreanet import fill_from_nearest

    values = np.array([[1.0, 0.0, 0.0, 4.0], [0.0, 0.0, 0.0, 0.0], [7.0, 0.0, 0.0, 0.0]])
    filled = fill_from_nearest(values, values > 0)
    assert filled[0, 1] == 1.0 and filled[0, 2] == 4.0 and filled[2, 1] == 7.0 and filled[1, 3] == 4.0
    np.testing.assert_array_equal(filled[values > 0], values[values > 0])


def test_tum_association_is_one_to_one(tmp_path):
    from marvo.sim.syreanet import associate_tum

    (tmp_path / "rgb.txt").write_text("1.000 rgb/a.png\n1.005 rgb/b.png\n2.000 rgb/c.png\n")
    (tmp_path / "depth.txt").write_text("1.004 depth/x.png\n2.019 depth/y.png\n2.5 depth/z.png\n")
    pairs = associate_tum(tmp_path)
    # b is closer to x than a is; c pairs with y (19 ms); z has no RGB within 20 ms
    assert [(p.stem, p.depth.name) for p in pairs] == [("b", "x.png"), ("c", "y.png")]
