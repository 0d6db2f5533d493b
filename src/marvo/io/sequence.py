"""A sequence of camera frames with IMU, pressure and ground truth, whatever it was recorded in.

``Sequence.open(path)`` reads our EuRoC/ASL layout (with ``pressure0/``, ``depth0/``, ``water0/``), real
EuRoC/ASL folders, TUM RGB-D folders and ROS1/ROS2 bags into one API; frames load one at a time.
``SequenceWriter`` (re-exported here) writes our layout.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from marvo.errors import MarvoError
from marvo.io.calibration import CameraCalibration, ImuCalibration, PressureCalibration
from marvo.io.frames import Frame, FrameSource
from marvo.io.rotations import matrix_to_quat_wxyz, poses_to_matrices, wxyz_to_xyzw
from marvo.io.tables import ns_to_seconds
from marvo.io.writer import SequenceWriter

__all__ = ["Sequence", "SequenceWriter", "detect_format"]

BAG_SUFFIXES = (".bag", ".db3", ".mcap")


def detect_format(path: str | os.PathLike) -> tuple[str, Path]:
    """``(kind, root)``: kind is ``euroc``, ``tum_rgbd``, ``rosbag1`` or ``rosbag2``; root is what its loader opens."""
    path = Path(path)
    if not path.exists():
        raise MarvoError(f"{path}: sequence not found; pass a folder holding mav0/, a mav0/ folder, "
                         f"a TUM RGB-D folder (rgb.txt) or a rosbag")
    if path.is_file():
        if path.suffix == ".bag":
            return "rosbag1", path
        if path.suffix in (".db3", ".mcap"):
            return "rosbag2", path.parent
        raise MarvoError(f"{path}: a file that is not a bag (.bag, .db3, .mcap); pass the sequence folder")
    if (path / "mav0").is_dir():
        return "euroc", path / "mav0"
    if path.name == "mav0" or (path / "cam0").is_dir():
        return "euroc", path
    if (path / "rgb.txt").is_file():
        return "tum_rgbd", path
    if (path / "metadata.yaml").is_file():
        return "rosbag2", path
    bags = sorted(path.glob("*.bag"))
    if len(bags) == 1:
        return "rosbag1", bags[0]
    raise MarvoError(f"{path}: not a sequence: no mav0/ or cam0/ (EuRoC/ASL), rgb.txt (TUM RGB-D), "
                     f"metadata.yaml (ROS2 bag) or single .bag file inside; see docs/formats.md")


class Sequence:
    """A camera stream with its sensors. Open one with ``Sequence.open(path)``.

    Attributes:
        root: the folder or bag read.
        kind: ``euroc`` (our layout included), ``tum_rgbd``, ``rosbag1`` or ``rosbag2``.
        cam0: ``CameraCalibration`` (K, distortion, resolution, rate_hz, T_BS camera-to-body).
        frames: the ``FrameSource``: ``timestamps_ns (N,)``, ``paths`` (None for bags), lazy loaders.
        imu: ``(M, 7)`` float64 ``t_ns, w_x, w_y, w_z [rad/s], a_x, a_y, a_z [m/s^2]`` or None;
            ``imu_t_ns (M,)`` int64 holds the exact times.
        imu_params: the IMU's ``ImuCalibration`` (imu0/sensor.yaml: noise densities, random walks, rate_hz,
            T_BS, gravity) or None.
        pressure: ``(P, 2)`` float64 ``t_ns, absolute pressure [Pa]`` or None; ``pressure_t_ns`` exact.
        pressure_params: the ``PressureCalibration`` of pressure0/sensor.yaml or None.
        groundtruth: ``(G, 17)`` EuRoC layout (body pose in world, q w first; NaN where unknown) or None;
            ``groundtruth_t_ns`` exact.
    """

    def __init__(self, root: Path, kind: str, cam0: CameraCalibration, frames: FrameSource,
                 imu: tuple[np.ndarray, np.ndarray] | None = None, imu_params: ImuCalibration | None = None,
                 pressure: tuple[np.ndarray, np.ndarray] | None = None,
                 pressure_params: PressureCalibration | None = None,
                 groundtruth: tuple[np.ndarray, np.ndarray] | None = None):
        self.root = Path(root)
        self.kind = kind
        self.cam0 = cam0
        self.frames = frames
        self.imu_params = imu_params
        self.pressure_params = pressure_params
        self.imu_t_ns, self.imu = self._timed(imu)
        self.pressure_t_ns, self.pressure = self._timed(pressure)
        self.groundtruth_t_ns, self.groundtruth = (None, None) if groundtruth is None else groundtruth

    @staticmethod
    def _timed(table: tuple[np.ndarray, np.ndarray] | None) -> tuple[np.ndarray | None, np.ndarray | None]:
        if table is None:
            return None, None
        t_ns, values = table
        return t_ns, np.column_stack([t_ns.astype(np.float64), values])

    @classmethod
    def open(cls, path: str | os.PathLike, **options: Any) -> "Sequence":
        """Detect the format of ``path`` and open it.

        Options (all optional): ``intrinsics`` (fx, fy, cx, cy) and ``camera_yaml`` (a cam0-style
        sensor.yaml) for TUM RGB-D folders and bags; ``depth_scale`` (TUM depth units per metre, default
        5000); for bags ``image_topic``, ``imu_topic``, ``pressure_topic``, ``depth_topic``, ``camera_info_topic``,
        ``depth_image_topic``, ``imu_yaml``, ``water_density`` [kg/m^3] and ``atmospheric_pressure`` [Pa].
        """
        kind, root = detect_format(path)
        # Loaders import this module for the class, so they are imported here, when first needed.
        if kind == "euroc":
            from marvo.io.euroc import open_euroc

            return open_euroc(root, **options)
        if kind == "tum_rgbd":
            from marvo.io.tum_rgbd import open_tum_rgbd

            return open_tum_rgbd(root, **options)
        from marvo.io.rosbag import open_rosbag

        return open_rosbag(root, kind, **options)

    # frames ------------------------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.frames)

    def __iter__(self) -> Iterator[Frame]:
        """``Frame(index, t_ns, image)`` one at a time, images as stored."""
        return self.frames.iter_images()

    @property
    def timestamps_ns(self) -> np.ndarray:
        return self.frames.timestamps_ns

    def image(self, i: int, mode: str = "native") -> np.ndarray:
        """Frame ``i``: ``(H, W)`` mono or ``(H, W, 3)`` RGB uint8; ``mode`` native, gray or rgb."""
        return self.frames.image(i, mode)

    def depth(self, i: int) -> np.ndarray | None:
        """Metric z-depth of frame ``i`` ``(H, W)`` float32 (0 = no hit), or None."""
        return self.frames.depth(i)

    def water(self, i: int) -> dict[str, np.ndarray] | None:
        """Water fields of frame ``i``: ``beta``, ``B_inf`` ((H, W, 3) or (3,)), ``range (H, W)`` m; or None."""
        return self.frames.water(i)

    # derived streams ---------------------------------------------------------------------------------
    def depth_from_pressure(self) -> np.ndarray | None:
        """``(P, 2)``: ``t_ns, depth [m]`` below the surface, ``(p - p_atm) / (rho g)``; None without pressure."""
        if self.pressure is None or self.pressure_params is None:
            return None
        return np.column_stack([self.pressure[:, 0], self.pressure_params.depth(self.pressure[:, 1])])

    def camera_trajectory(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Ground-truth camera poses in the world, TUM-style ``(t [s], xyz, quat_xyzw)`` (T_WC = T_WB T_BS)."""
        if self.groundtruth is None:
            return None
        T_WB = poses_to_matrices(self.groundtruth[:, 1:4], self.groundtruth[:, 4:8])
        T_WC = T_WB @ self.cam0.T_BS
        quat = wxyz_to_xyzw(matrix_to_quat_wxyz(T_WC[:, :3, :3]))
        return ns_to_seconds(self.groundtruth_t_ns), T_WC[:, :3, 3].copy(), quat

    def groundtruth_at(self, times_s) -> np.ndarray:
        """The ground-truth rows ``(N, 17)`` (EuRoC layout) nearest to ``times_s`` (seconds)."""
        if self.groundtruth is None:
            raise MarvoError(f"{self.root}: no ground truth (state_groundtruth_estimate0); this check needs it")
        t_gt = ns_to_seconds(self.groundtruth_t_ns)
        near = np.abs(t_gt[None, :] - np.asarray(times_s, float).reshape(-1)[:, None]).argmin(axis=1)
        return self.groundtruth[near]

    def groundtruth_camera_poses(self, times_s) -> np.ndarray:
        """True camera poses T_WC (N, 4, 4) at the ground-truth samples nearest to ``times_s`` (seconds)."""
        gt = self.groundtruth_at(times_s)
        return poses_to_matrices(gt[:, 1:4], gt[:, 4:8]) @ self.cam0.T_BS

    # lifetime ----------------------------------------------------------------------------------------
    def close(self) -> None:
        self.frames.close()

    def __enter__(self) -> "Sequence":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        streams = [name for name, v in (("imu", self.imu), ("pressure", self.pressure),
                                        ("groundtruth", self.groundtruth)) if v is not None]
        streams += [name for name, on in (("depth", self.frames.has_depth), ("water", self.frames.has_water)) if on]
        return (f"Sequence({self.kind}, {self.root}, {len(self)} frames {self.cam0.width}x{self.cam0.height}, "
                f"{', '.join(streams) or 'camera only'})")
