"""The simulated camera: pinhole intrinsics and the body-to-camera extrinsics of a down- or
forward-looking mount.

Body frame (the IMU frame, as in EuRoC): x forward, y left, z up. Camera frame: OpenCV, x right,
y down, z along the optical axis. ``T_BS`` maps camera (sensor) coordinates into body coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marvo.errors import MarvoError
from marvo.io.calibration import intrinsics_to_K

CAMERA_KINDS = ("down", "forward")
#: focal length as a fraction of the image width (67 degree horizontal field of view)
FOCAL_PER_WIDTH = 0.75
#: a real mount is never perfectly aligned: a small fixed misalignment (roll, pitch, yaw, degrees)
_MISALIGNMENT_DEG = (1.2, -1.8, 0.9)
_FORWARD_TILT_DEG = 25.0


def pinhole_px(x_c: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixels ``(N, 2)`` of camera-frame points ``(N, 3)``, depths under 1 um held at 1 um."""
    z = np.maximum(x_c[:, 2], 1e-6)
    return np.stack([K[0, 0] * x_c[:, 0] / z + K[0, 2], K[1, 1] * x_c[:, 1] / z + K[1, 2]], 1)


def _rot_xyz(rx: float, ry: float, rz: float) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


@dataclass(frozen=True)
class CameraRig:
    """One camera on the vehicle: image size, rate, intrinsics ``K`` and extrinsics ``T_BS``."""

    kind: str
    width: int
    height: int
    rate_hz: float

    def __post_init__(self):
        if self.kind not in CAMERA_KINDS:
            raise MarvoError(f"camera {self.kind!r} is unknown; use one of {', '.join(CAMERA_KINDS)}")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise MarvoError(f"resolution {self.width}x{self.height} is out of range; use 16..4096 pixels a side, e.g. 640x480")
        if not (0.1 <= self.rate_hz <= 100.0):
            raise MarvoError(f"camera rate {self.rate_hz} Hz is out of range; use 0.1..100 Hz, e.g. --rate 10")

    @property
    def K(self) -> np.ndarray:
        f = FOCAL_PER_WIDTH * self.width
        return intrinsics_to_K(f, f, 0.5 * (self.width - 1), 0.5 * (self.height - 1))

    @property
    def T_BS(self) -> np.ndarray:
        """Camera-to-body transform: the mount's axes, a small misalignment, and a lever arm."""
        if self.kind == "down":
            # image right = vehicle right (-y), image down = backwards (-x), optical axis = down (-z)
            axes = np.array([[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]).T
            lever = np.array([0.25, 0.02, -0.15])
        else:
            tilt = np.radians(_FORWARD_TILT_DEG)
            z = np.array([np.cos(tilt), 0.0, -np.sin(tilt)])
            x = np.array([0.0, -1.0, 0.0])
            axes = np.stack([x, np.cross(z, x), z], axis=1)
            lever = np.array([0.45, 0.0, -0.05])
        T = np.eye(4)
        T[:3, :3] = axes @ _rot_xyz(*np.radians(_MISALIGNMENT_DEG))
        T[:3, 3] = lever
        return T


#: recording formats a dive's frames may pass through (``marvo synth dive --compression``)
COMPRESSIONS = ("none", "jpeg")


def record(rgb: np.ndarray, compression: str = "none", quality: int | None = 85) -> np.ndarray:
    """The frame as the vehicle records it: ``jpeg`` encodes and decodes it at ``quality`` (OpenCV's libjpeg,
    4:2:0 chroma, 8x8 DCT blocks), whose quantisation erases faint texture as video and stills do."""
    if compression == "none":
        return rgb
    import cv2

    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
