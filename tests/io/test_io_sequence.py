"""Our EuRoC/ASL layout: SequenceWriter then Sequence.open round-trips every stream; bad files fail cleanly."""
import shutil

import cv2
import numpy as np
import pytest

from io_testdata import IMU_PARAMS, PRESSURE_PARAMS, T_BS, H, K, W
from marvo.errors import MarvoError
from marvo.io.rotations import quat_wxyz_to_matrix
from marvo.io.sequence import Sequence, SequenceWriter, detect_format


def test_writer_then_reader_round_trips_every_stream(small_sequence):
    root, data = small_sequence
    seq = Sequence.open(root)
    assert seq.kind == "euroc" and len(seq) == 4
    np.testing.assert_array_equal(seq.timestamps_ns, data["t_frames"])
    np.testing.assert_allclose(seq.cam0.K, K)
    np.testing.assert_allclose(seq.cam0.T_BS, T_BS)
    assert seq.cam0.resolution == (W, H) and seq.cam0.rate_hz == 10.0
    for k in range(len(seq)):
        np.testing.assert_array_equal(seq.image(k), data["rgb"][k])  # PNG is lossless
        # 16-bit millimetres: within half a millimetre of the metres written
        np.testing.assert_allclose(seq.depth(k), data["depth"][k], atol=5e-4 + 1e-6)
        water = seq.water(k)
        for key in ("beta", "B_inf", "range"):
            np.testing.assert_allclose(water[key], data["water"][k][key], rtol=1e-6)
    np.testing.assert_array_equal(seq.imu_t_ns, data["t_imu"])
    np.testing.assert_array_equal(seq.imu[:, 1:], np.hstack([data["gyro"], data["accel"]]))  # %.17g is exact
    assert {k: getattr(seq.imu_params, k) for k in IMU_PARAMS} == IMU_PARAMS
    np.testing.assert_array_equal(seq.pressure[:, 1], data["pa"])
    assert {k: getattr(seq.pressure_params, k) for k in PRESSURE_PARAMS} == PRESSURE_PARAMS
    np.testing.assert_array_equal(seq.groundtruth_t_ns, data["t_gt"])
    np.testing.assert_allclose(seq.groundtruth[:, 1:], np.hstack([data[k] for k in ("p", "q", "v", "bg", "ba")]),
                               rtol=0, atol=1e-15)


def test_folder_above_mav0_and_mav0_itself_open_the_same(small_sequence):
    root, _ = small_sequence
    assert detect_format(root) == ("euroc", root / "mav0")
    assert detect_format(root / "mav0") == ("euroc", root / "mav0")
    np.testing.assert_array_equal(Sequence.open(root / "mav0").image(2), Sequence.open(root).image(2))


def test_iteration_yields_each_frame_once_in_order(small_sequence):
    root, data = small_sequence
    frames = list(Sequence.open(root))
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert [f.t_ns for f in frames] == data["t_frames"].tolist()
    np.testing.assert_array_equal(frames[3].image, data["rgb"][3])


def test_image_modes_convert_between_rgb_and_gray(small_sequence):
    root, data = small_sequence
    seq = Sequence.open(root)
    gray = seq.image(0, "gray")
    np.testing.assert_array_equal(gray, cv2.cvtColor(data["rgb"][0], cv2.COLOR_RGB2GRAY))
    with pytest.raises(MarvoError, match="mode"):
        seq.image(0, "bgr")


def test_depth_from_pressure_inverts_the_hydrostatic_law(small_sequence):
    root, data = small_sequence
    depth = Sequence.open(root).depth_from_pressure()
    expected = (data["pa"] - 101325.0) / (1025.0 * 9.80665)
    np.testing.assert_allclose(depth[:, 1], expected, rtol=1e-12)


def test_camera_trajectory_composes_body_pose_and_extrinsics(small_sequence):
    root, data = small_sequence
    t, xyz, q_xyzw = Sequence.open(root).camera_trajectory()
    R_wb = quat_wxyz_to_matrix(data["q"][0])
    np.testing.assert_allclose(xyz[0], R_wb @ T_BS[:3, 3] + data["p"][0], atol=1e-12)
    R_wc = quat_wxyz_to_matrix(q_xyzw[0][[3, 0, 1, 2]])
    np.testing.assert_allclose(R_wc, R_wb @ T_BS[:3, :3], atol=1e-12)
    assert t[1] - t[0] == pytest.approx(0.01)


def test_depth_beyond_16_bit_range_is_stored_as_no_hit(tmp_path):
    with SequenceWriter(tmp_path / "s") as w:
        w.write_camera_yaml(K, None, (W, H), 10.0, np.eye(4))
        depth = np.full((H, W), 2.0)
        depth[0, 0], depth[0, 1], depth[0, 2] = 70.0, np.nan, -1.0
        w.add_frame(1_000_000_000, np.zeros((H, W), np.uint8), depth_m=depth)
    d = Sequence.open(tmp_path / "s").depth(0)
    assert d[0, :3].tolist() == [0.0, 0.0, 0.0] and d[0, 3] == 2.0


def test_a_failed_writer_leaves_no_frame_list(tmp_path):
    with pytest.raises(RuntimeError):
        with SequenceWriter(tmp_path / "s") as w:
            w.write_camera_yaml(K, None, (W, H), 10.0, np.eye(4))
            w.add_frame(1_000_000_000, np.zeros((H, W, 3), np.uint8))
            raise RuntimeError("simulator crashed")
    assert not (tmp_path / "s" / "mav0" / "cam0" / "data.csv").exists()
    assert not list((tmp_path / "s" / "mav0" / "cam0").glob(".data.csv.*"))
    with pytest.raises(MarvoError, match="data.csv: file not found"):
        Sequence.open(tmp_path / "s")


def _frames(w, n=5, water=True):
    rng = np.random.default_rng(3)
    w.write_camera_yaml(K, None, (W, H), 10.0, np.eye(4))
    for k in range(n):
        fields = {"beta": rng.random((H, W, 3)), "B_inf": np.array([0.1, 0.2, 0.3]), "range": rng.random((H, W)) + 1}
        w.add_frame(1_000_000_000 + k * 100_000_000, rng.integers(0, 256, (H, W, 3), dtype=np.uint8),
                    depth_m=rng.random((H, W)) + 1, water=fields if water else None)


def test_a_background_writer_writes_the_same_files(tmp_path):
    """Frame files written in the writer's thread are byte for byte those written inline, and listed alike."""
    for name, background in (("inline", False), ("background", True)):
        with SequenceWriter(tmp_path / name, background=background) as w:
            _frames(w)
    inline = sorted(p.relative_to(tmp_path / "inline") for p in (tmp_path / "inline").rglob("*") if p.is_file())
    background = sorted(p.relative_to(tmp_path / "background") for p in (tmp_path / "background").rglob("*") if p.is_file())
    assert inline == background and len(inline) > 15
    for rel in inline:
        assert (tmp_path / "inline" / rel).read_bytes() == (tmp_path / "background" / rel).read_bytes(), rel
    assert len(Sequence.open(tmp_path / "background")) == 5


def test_a_background_write_that_fails_fails_the_close_and_leaves_no_frame_list(tmp_path):
    (tmp_path / "s" / "mav0" / "depth0").mkdir(parents=True)
    (tmp_path / "s" / "mav0" / "depth0" / "data").write_text("not a folder")  # the depth files cannot be written
    with pytest.raises(OSError):
        with SequenceWriter(tmp_path / "s", background=True) as w:
            _frames(w, n=1, water=False)
    assert not (tmp_path / "s" / "mav0" / "cam0" / "data.csv").exists()
    assert not list((tmp_path / "s" / "mav0" / "cam0").glob(".data.csv.*"))


def test_writer_refuses_to_close_without_a_camera_calibration(tmp_path):
    with pytest.raises(MarvoError, match="no calibration; call write_camera_yaml"):
        with SequenceWriter(tmp_path / "s") as w:
            w.add_frame(10, np.zeros((H, W, 3), np.uint8))


@pytest.mark.parametrize("call, message", [
    (lambda w: w.add_frame(5, np.zeros((H, W, 3), np.uint8)), "strictly increasing"),
    (lambda w: w.add_frame(20, np.zeros((H + 1, W, 3), np.uint8)), "camera resolution"),
    (lambda w: w.add_frame(20, np.zeros((H, W, 3), np.float32)), "uint8"),
    (lambda w: w.add_frame(20, np.zeros((H, W, 3), np.uint8), depth_m=np.ones((H, W + 2))), "image size"),
    (lambda w: w.add_frame(20, np.zeros((H, W, 3), np.uint8), water={"beta": np.ones(3)}), "missing"),
    (lambda w: w.write_imu([1, 2], np.zeros((2, 3)), np.zeros((3, 3)), IMU_PARAMS), "shape"),
    (lambda w: w.write_imu([1, 2], np.zeros((2, 3)), np.zeros((2, 3)), {"rate_hz": 200}), "missing"),
    (lambda w: w.write_pressure([2_000, 1_000], [1e5, 1e5], PRESSURE_PARAMS), "unsorted"),
    (lambda w: w.write_groundtruth([1], np.zeros((1, 3)), [[2.0, 0, 0, 0]], np.zeros((1, 3)), np.zeros((1, 3)),
                                   np.zeros((1, 3))), "not unit"),
])
def test_writer_refuses_bad_input(tmp_path, call, message):
    with SequenceWriter(tmp_path / "s") as w:
        w.write_camera_yaml(K, None, (W, H), 10.0, np.eye(4))
        w.add_frame(10, np.zeros((H, W, 3), np.uint8))
        with pytest.raises(MarvoError, match=message):
            call(w)


@pytest.fixture
def broken(small_sequence):
    """A fresh copy of the small sequence's mav0 to damage."""
    root, data = small_sequence
    return root / "mav0", data


def _replace_line(path, k, text):
    lines = path.read_text().splitlines()
    lines[k] = text
    path.write_text("\n".join(lines) + "\n")


def test_error_missing_sequence_folder(tmp_path):
    with pytest.raises(MarvoError, match="sequence not found"):
        Sequence.open(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(MarvoError, match="not a sequence"):
        Sequence.open(tmp_path / "empty")


def test_error_missing_image_file(broken):
    mav0, data = broken
    (mav0 / "cam0" / "data" / f"{data['t_frames'][2]}.png").unlink()
    with pytest.raises(MarvoError, match=r"\.png: listed in .*data.csv but missing"):
        Sequence.open(mav0)


def test_error_unreadable_image(broken):
    mav0, data = broken
    (mav0 / "cam0" / "data" / f"{data['t_frames'][1]}.png").write_bytes(b"not a png at all")
    seq = Sequence.open(mav0)
    with pytest.raises(MarvoError, match="unreadable image"):
        seq.image(1)


def test_error_image_of_the_wrong_size(broken):
    mav0, data = broken
    cv2.imwrite(str(mav0 / "cam0" / "data" / f"{data['t_frames'][0]}.png"), np.zeros((H, W + 4), np.uint8))
    with pytest.raises(MarvoError, match="camera is 32x24"):
        Sequence.open(mav0).image(0)


def test_error_depth_map_of_the_wrong_size(broken):
    mav0, data = broken
    cv2.imwrite(str(mav0 / "depth0" / "data" / f"{data['t_frames'][3]}.png"), np.ones((H // 2, W // 2), np.uint16))
    seq = Sequence.open(mav0)
    with pytest.raises(MarvoError, match=r"depth map is 16x12, the camera is 32x24"):
        seq.depth(3)


def test_error_depth_map_not_16_bit(broken):
    mav0, data = broken
    cv2.imwrite(str(mav0 / "depth0" / "data" / f"{data['t_frames'][0]}.png"), np.ones((H, W), np.uint8))
    with pytest.raises(MarvoError, match="16-bit"):
        Sequence.open(mav0).depth(0)


def test_error_depth_rows_must_use_camera_timestamps(broken):
    mav0, data = broken
    _replace_line(mav0 / "depth0" / "data.csv", 1, f"{data['t_frames'][0] + 7},{data['t_frames'][0]}.png")
    with pytest.raises(MarvoError, match="has no cam0 frame"):
        Sequence.open(mav0)


def test_error_wrong_column_count(broken):
    mav0, _ = broken
    _replace_line(mav0 / "imu0" / "data.csv", 3, "1700000000010000000,0.1,0.2,0.3,0.1,0.2")
    with pytest.raises(MarvoError, match=r"imu0/data.csv: line 4 has 6 columns, expected 7"):
        Sequence.open(mav0)


def test_error_csv_timestamps_in_seconds(broken):
    mav0, data = broken
    rows = [f"{t * 1e-9:.6f},{p}" for t, p in zip(data["t_pressure"], data["pa"])]
    (mav0 / "pressure0" / "data.csv").write_text("#timestamp [ns],pressure [Pa]\n" + "\n".join(rows) + "\n")
    with pytest.raises(MarvoError, match="looks like seconds"):
        Sequence.open(mav0)


def test_error_integer_seconds_or_milliseconds_in_an_ns_column(broken):
    mav0, data = broken
    rows = [f"{k * 100},{k * 100}.png" for k in range(len(data["t_frames"]))]
    (mav0 / "cam0" / "data.csv").write_text("#timestamp [ns],filename\n" + "\n".join(rows) + "\n")
    for k in range(len(rows)):
        shutil.copy(mav0 / "cam0" / "data" / f"{data['t_frames'][0]}.png", mav0 / "cam0" / "data" / f"{k * 100}.png")
    with pytest.raises(MarvoError, match="seconds or milliseconds"):
        Sequence.open(mav0)


@pytest.mark.parametrize("swap, kind, line", [(True, "unsorted", 4), (False, "duplicate", 3)])
def test_error_unsorted_or_duplicate_timestamps(broken, swap, kind, line):
    mav0, data = broken
    t = data["t_frames"]
    second = f"{t[0]},{t[0]}.png" if not swap else f"{t[2]},{t[2]}.png"
    third = f"{t[1]},{t[1]}.png" if swap else f"{t[2]},{t[2]}.png"
    (mav0 / "cam0" / "data.csv").write_text(f"#timestamp [ns],filename\n{t[0]},{t[0]}.png\n{second}\n{third}\n")
    with pytest.raises(MarvoError, match=f"{kind} timestamp .* at line {line}"):
        Sequence.open(mav0)


def test_error_yaml_without_intrinsics(broken):
    mav0, _ = broken
    text = (mav0 / "cam0" / "sensor.yaml").read_text().splitlines()
    (mav0 / "cam0" / "sensor.yaml").write_text("\n".join(l for l in text if not l.startswith("intrinsics")))
    with pytest.raises(MarvoError, match=r"cam0/sensor.yaml: no 'intrinsics'"):
        Sequence.open(mav0)


def test_error_pressure_not_in_pascals(broken):
    mav0, data = broken
    rows = [f"{t},{p / 1000.0}" for t, p in zip(data["t_pressure"], data["pa"])]
    (mav0 / "pressure0" / "data.csv").write_text("#timestamp [ns],pressure [Pa]\n" + "\n".join(rows) + "\n")
    with pytest.raises(MarvoError, match="not absolute pascals"):
        Sequence.open(mav0)


def test_a_gauge_sensor_with_zero_atmosphere_reads_the_same_depths(broken):
    """Gauge pressure (0 at the surface) with ``atmospheric_pressure_pa: 0`` is accepted and gives the depths
    of the absolute log; with the default atmosphere it is refused, not read 10 m off."""
    mav0, data = broken
    depth_absolute = Sequence.open(mav0).depth_from_pressure()
    rows = [f"{t},{p - 101325.0}" for t, p in zip(data["t_pressure"], data["pa"])]
    (mav0 / "pressure0" / "data.csv").write_text("#timestamp [ns],pressure [Pa]\n" + "\n".join(rows) + "\n")
    with pytest.raises(MarvoError, match="atmospheric_pressure_pa: 0"):
        Sequence.open(mav0)
    yaml_path = mav0 / "pressure0" / "sensor.yaml"
    yaml_path.write_text(yaml_path.read_text().replace("atmospheric_pressure_pa: 101325.0", "atmospheric_pressure_pa: 0.0"))
    assert np.allclose(Sequence.open(mav0).depth_from_pressure(), depth_absolute, atol=1e-9)


def test_error_accelerometer_in_g(broken):
    mav0, data = broken
    acc_g = data["accel"] / 9.81
    rows = [f"{t}," + ",".join(f"{v:.9g}" for v in (*g, *a)) for t, g, a in zip(data["t_imu"], data["gyro"], acc_g)]
    (mav0 / "imu0" / "data.csv").write_text("#timestamp [ns],w,a\n" + "\n".join(rows) + "\n")
    with pytest.raises(MarvoError, match="in g"):
        Sequence.open(mav0)


def test_error_missing_sensor_yaml(broken):
    mav0, _ = broken
    (mav0 / "imu0" / "sensor.yaml").unlink()
    with pytest.raises(MarvoError, match=r"imu0/sensor.yaml: file not found"):
        Sequence.open(mav0)


def test_error_missing_water_field_file(broken):
    mav0, data = broken
    (mav0 / "water0" / "data" / f"{data['t_frames'][1]}.npz").unlink()
    with pytest.raises(MarvoError, match="missing"):
        Sequence.open(mav0)


def test_error_options_that_do_not_apply(small_sequence):
    root, _ = small_sequence
    with pytest.raises(MarvoError, match="do not apply"):
        Sequence.open(root, intrinsics=(1, 1, 1, 1))
    assert len(Sequence.open(root, intrinsics=None)) == 4
