"""TUM RGB-D folders: lists in seconds, depth at 5000 units per metre, intrinsics from an argument or a file."""
import cv2
import numpy as np
import pytest

from marvo.errors import MarvoError
from marvo.io.sequence import Sequence
from marvo.io.tum_rgbd import FREIBURG_CAMERAS

W, H = 40, 30
T0 = 1305031102.175304


def _tum_folder(root, n=4, depth_offset_s=0.012, name="scene"):
    """A TUM RGB-D folder with ``n`` colour frames at 30 Hz, depth ``depth_offset_s`` later, and ground truth."""
    folder = root / name
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    rng = np.random.default_rng(4)
    rgb_lines, depth_lines, gt_lines = ["# color images"], ["# depth maps"], ["# ground truth"]
    content = {"rgb": [], "depth": []}
    for k in range(n):
        t = T0 + k / 30.0
        rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        depth = rng.integers(0, 40000, (H, W), dtype=np.uint16)
        cv2.imwrite(str(folder / "rgb" / f"{t:.6f}.png"), rgb[:, :, ::-1])
        cv2.imwrite(str(folder / "depth" / f"{t + depth_offset_s:.6f}.png"), depth)
        rgb_lines.append(f"{t:.6f} rgb/{t:.6f}.png")
        depth_lines.append(f"{t + depth_offset_s:.6f} depth/{t + depth_offset_s:.6f}.png")
        gt_lines.append(f"{t:.4f} {k * 0.1} 0.5 1.5 0 0 0 1")
        content["rgb"].append(rgb)
        content["depth"].append(depth)
    (folder / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (folder / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    (folder / "groundtruth.txt").write_text("\n".join(gt_lines) + "\n")
    return folder, content


def test_tum_rgbd_reads_colour_depth_and_groundtruth(tmp_path):
    folder, content = _tum_folder(tmp_path)
    seq = Sequence.open(folder, intrinsics=(35.0, 36.0, 20.0, 15.0))
    assert seq.kind == "tum_rgbd" and len(seq) == 4
    assert seq.timestamps_ns[0] == 1305031102175304000
    assert seq.cam0.resolution == (W, H) and seq.cam0.rate_hz == pytest.approx(30.0, rel=1e-4)
    np.testing.assert_array_equal(seq.cam0.T_BS, np.eye(4))  # TUM's ground truth is the camera itself
    np.testing.assert_array_equal(seq.image(2), content["rgb"][2])
    np.testing.assert_allclose(seq.depth(2), content["depth"][2] / 5000.0, rtol=1e-6)
    assert seq.groundtruth.shape == (4, 17) and seq.groundtruth[3, 1] == pytest.approx(0.3)
    t, xyz, _ = seq.camera_trajectory()
    np.testing.assert_allclose(xyz[:, 2], 1.5)


def test_depth_scale_option_rescales(tmp_path):
    folder, content = _tum_folder(tmp_path)
    seq = Sequence.open(folder, intrinsics=(35.0, 36.0, 20.0, 15.0), depth_scale=1000.0)
    np.testing.assert_allclose(seq.depth(0), content["depth"][0] / 1000.0, rtol=1e-6)


def test_depth_further_than_20_ms_is_not_associated(tmp_path):
    folder, _ = _tum_folder(tmp_path, depth_offset_s=0.025)
    seq = Sequence.open(folder, intrinsics=(35.0, 36.0, 20.0, 15.0))
    # frame k's depth is 25 ms after it and 8 ms before frame k+1, so k+1 takes it and frame 0 gets none
    assert seq.depth(0) is None and seq.depth(1) is not None


def test_intrinsics_from_camera_txt_and_camera_yaml(tmp_path):
    folder, _ = _tum_folder(tmp_path)
    (folder / "camera.txt").write_text("35.5 36.5 19.5 14.5 0.1 -0.2 0.001 0.002 0.05\n")
    cam = Sequence.open(folder).cam0
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (35.5, 36.5, 19.5, 14.5)
    np.testing.assert_allclose(cam.distortion, [0.1, -0.2, 0.001, 0.002, 0.05])
    (folder / "camera.yaml").write_text("%YAML:1.0\nintrinsics: [30.0, 31.0, 20.0, 15.0]\n")
    assert Sequence.open(folder).cam0.fx == 30.0  # a yaml wins over a txt


def test_freiburg_folders_take_the_published_calibration(tmp_path):
    folder, _ = _tum_folder(tmp_path, name="rgbd_dataset_freiburg2_xyz")
    cam = Sequence.open(folder).cam0
    assert cam.fx == FREIBURG_CAMERAS["freiburg2"][0] and cam.distortion[0] == pytest.approx(0.231222)


def test_error_no_intrinsics(tmp_path):
    folder, _ = _tum_folder(tmp_path)
    with pytest.raises(MarvoError, match="no intrinsics"):
        Sequence.open(folder)


def test_error_nanosecond_timestamps_in_a_seconds_list(tmp_path):
    folder, _ = _tum_folder(tmp_path)
    (folder / "rgb.txt").write_text("1305031102175304000 rgb/a.png\n")
    with pytest.raises(MarvoError, match=r"rgb.txt: line 1: .*looks like nanoseconds"):
        Sequence.open(folder, intrinsics=(35.0, 36.0, 20.0, 15.0))


def test_error_wrong_columns_and_missing_files(tmp_path):
    folder, _ = _tum_folder(tmp_path)
    text = (folder / "rgb.txt").read_text()
    (folder / "rgb.txt").write_text(text + "1305031103.0 rgb/x.png extra\n")
    with pytest.raises(MarvoError, match="3 columns, expected 2"):
        Sequence.open(folder, intrinsics=(35.0, 36.0, 20.0, 15.0))
    (folder / "rgb.txt").write_text(text + "1305031103.0 rgb/missing.png\n")
    with pytest.raises(MarvoError, match="missing.png: listed in .*rgb.txt but missing"):
        Sequence.open(folder, intrinsics=(35.0, 36.0, 20.0, 15.0))


def test_error_depth_map_of_the_wrong_size(tmp_path):
    folder, _ = _tum_folder(tmp_path)
    first_depth = (folder / "depth.txt").read_text().splitlines()[1].split()[1]
    cv2.imwrite(str(folder / first_depth), np.zeros((H, W + 1), np.uint16))
    with pytest.raises(MarvoError, match="depth map is 41x30, the camera is 40x30"):
        Sequence.open(folder, intrinsics=(35.0, 36.0, 20.0, 15.0)).depth(0)
