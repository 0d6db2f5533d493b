"""Reader of TUM RGB-D folders: ``rgb.txt``, ``depth.txt`` (``timestamp filename``, seconds) and
``groundtruth.txt`` (TUM trajectory of the colour camera).

The camera is the body here (``T_BS`` = identity): TUM's ground truth is the pose of the colour camera's
optical centre. Depth frames are paired with colour frames by nearest timestamp within 20 ms, the
tolerance of TUM's own ``associate.py``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from marvo.errors import MarvoError
from marvo.io.calibration import CameraCalibration, camera_from_dict, intrinsics_to_K
from marvo.io.frames import FileFrameSource
from marvo.io.images import read_image
from marvo.io.sequence import Sequence
from marvo.io.tables import check_seconds_steps, check_timestamps_ns, nearest_within, parse_seconds_ns
from marvo.io.trajectory import groundtruth_from_tum
from marvo.io.yamlfile import read_yaml

TUM_DEPTH_UNITS_PER_METRE = 5000.0
MAX_ASSOCIATION_NS = 20_000_000
CAMERA_YAML_NAMES = ("camera.yaml", "sensor.yaml", "calibration.yaml")
CAMERA_TXT_NAMES = ("camera.txt", "intrinsics.txt", "calib.txt")
# The published calibrations of the three TUM Kinects (fx, fy, cx, cy, k1, k2, p1, p2, k3), picked by the
# folder name as TUM's sequences are named (rgbd_dataset_freiburg1_xyz ...); freiburg3 images are undistorted.
FREIBURG_CAMERAS = {
    "freiburg1": (517.306408, 516.469215, 318.643040, 255.313989, 0.262383, -0.953104, -0.005358, 0.002628, 1.163314),
    "freiburg2": (520.908620, 521.007327, 325.141442, 249.701764, 0.231222, -0.784899, -0.003257, -0.000105, 0.917205),
    "freiburg3": (535.4, 539.2, 320.1, 247.6, 0.0, 0.0, 0.0, 0.0, 0.0),
}


def read_file_list(path: Path) -> tuple[np.ndarray, list[Path]]:
    """A TUM ``timestamp filename`` list: ``(t_ns (N,) int64, absolute paths)``."""
    if not path.is_file():
        raise MarvoError(f"{path}: file not found; a TUM RGB-D folder needs rgb.txt (and depth.txt for depth)")
    t_ns, paths, lines = [], [], []
    with open(path, "r", encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            text = line.strip()
            if not text or text.startswith("#"):
                continue
            fields = text.split()
            if len(fields) != 2:
                raise MarvoError(f"{path}: line {number} has {len(fields)} columns, expected 2 "
                                 f"(timestamp [s] filename); fix that row")
            t_ns.append(parse_seconds_ns(fields[0], path, number))
            paths.append(path.parent / fields[1])
            lines.append(number)
    t = np.asarray(t_ns, dtype=np.int64)
    check_seconds_steps(t, path)
    check_timestamps_ns(t, path, lines)
    for p in paths:
        if not p.is_file():
            raise MarvoError(f"{p}: listed in {path} but missing; restore the file or drop its row")
    return t, paths


def _camera_from_txt(path: Path) -> tuple[np.ndarray, np.ndarray]:
    values = path.read_text().replace(",", " ").split()
    try:
        numbers = [float(v) for v in values]
    except ValueError:
        numbers = []
    if len(numbers) not in (4, 8, 9):
        raise MarvoError(f"{path}: expected 'fx fy cx cy' optionally followed by 4 or 5 distortion "
                         f"coefficients (k1 k2 p1 p2 [k3]); found {len(values)} values")
    return intrinsics_to_K(*numbers[:4]), np.asarray(numbers[4:], dtype=np.float64)


def _camera(root: Path, intrinsics, camera_yaml, resolution: tuple[int, int], rate_hz: float) -> CameraCalibration:
    """The calibration from, in order: ``intrinsics``, ``camera_yaml``, a camera file in ``root``, its name."""
    K = dist = None
    if intrinsics is not None:
        values = np.asarray(intrinsics, dtype=np.float64).ravel()
        if values.size != 4:
            raise MarvoError(f"{root}: intrinsics {list(values)} must be four numbers fx, fy, cx, cy")
        K, dist = intrinsics_to_K(*values), np.zeros(0)
    else:
        yaml_path = Path(camera_yaml) if camera_yaml is not None else next(
            (root / n for n in CAMERA_YAML_NAMES if (root / n).is_file()), None)
        txt_path = next((root / n for n in CAMERA_TXT_NAMES if (root / n).is_file()), None)
        if yaml_path is not None:
            data = read_yaml(yaml_path)
            data.setdefault("resolution", list(resolution))
            cam = camera_from_dict(data, yaml_path)
            K, dist = cam.K, cam.distortion
        elif txt_path is not None:
            K, dist = _camera_from_txt(txt_path)
        else:
            known = next((v for name, v in FREIBURG_CAMERAS.items() if name in root.resolve().name), None)
            if known is None:
                raise MarvoError(f"{root}: no intrinsics: pass intrinsics=(fx, fy, cx, cy), or put camera.yaml "
                                 f"(intrinsics: [fx, fy, cx, cy]) or camera.txt ('fx fy cx cy') in the folder")
            K, dist = intrinsics_to_K(*known[:4]), np.asarray(known[4:])
    return CameraCalibration(K=K, distortion=dist, resolution=resolution, rate_hz=rate_hz, T_BS=np.eye(4))


def open_tum_rgbd(root: Path, intrinsics=None, camera_yaml=None, depth_scale: float | None = None,
                  **options) -> Sequence:
    """Open a TUM RGB-D folder; ``depth_scale`` is depth units per metre (TUM: 5000)."""
    given = sorted(k for k, v in options.items() if v is not None)
    if given:
        raise MarvoError(f"{root}: options {given} do not apply to a TUM RGB-D folder; drop them")
    rgb_t, rgb_paths = read_file_list(root / "rgb.txt")
    if not len(rgb_t):
        raise MarvoError(f"{root / 'rgb.txt'}: lists no frames; add 'timestamp rgb/<name>.png' rows")
    first = read_image(rgb_paths[0])
    resolution = (first.shape[1], first.shape[0])
    rate = 1e9 / float(np.median(np.diff(rgb_t))) if len(rgb_t) > 1 else 0.0
    cam0 = _camera(root, intrinsics, camera_yaml, resolution, rate)
    depth_paths = None
    if (root / "depth.txt").is_file():
        depth_t, depth_files = read_file_list(root / "depth.txt")
        nearest = nearest_within(rgb_t, depth_t, MAX_ASSOCIATION_NS)
        depth_paths = [depth_files[k] if k >= 0 else None for k in nearest]
    scale = TUM_DEPTH_UNITS_PER_METRE if depth_scale is None else float(depth_scale)
    if not scale > 0:
        raise MarvoError(f"{root}: depth_scale {depth_scale} must be positive (depth units per metre)")
    frames = FileFrameSource(rgb_t, rgb_paths, depth_paths=depth_paths, depth_units_per_metre=scale,
                             expected_hw=(cam0.height, cam0.width))
    groundtruth = groundtruth_from_tum(root / "groundtruth.txt") if (root / "groundtruth.txt").is_file() else None
    return Sequence(root, "tum_rgbd", cam0, frames, groundtruth=groundtruth)
