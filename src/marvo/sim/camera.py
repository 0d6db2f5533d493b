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
COMPRESSIONS = ("none", "jpeg", "h264")
#: an H.264 recording's group of pictures: an I frame every this many seconds, B frames between P frames
H264_KEYFRAME_S = 2.0
H264_BFRAMES = 2
#: x264 preset and lookahead, a recorder's real-time settings; the lookahead bounds how many frames wait
H264_PRESET = "veryfast"
H264_LOOKAHEAD = 10


def h264_crf(quality: int) -> int:
    """x264's constant rate factor for ``--quality`` 1-100: 0.51 x (100 - quality), so 100 is CRF 0 (lossless)
    and 1 is CRF 50 of x264's 0-51; quality 50 is CRF 26, near x264's default of 23."""
    return int(round(0.51 * (100 - int(quality))))


def record(rgb: np.ndarray, compression: str = "none", quality: int | None = 85) -> np.ndarray:
    """A still frame as the vehicle records it: ``jpeg`` encodes and decodes it at ``quality`` (OpenCV's libjpeg,
    4:2:0 chroma, 8x8 DCT blocks), whose quantisation erases faint texture as video and stills do. Video
    (``h264``) needs the frames around each one: ``Recorder``."""
    if compression == "none":
        return rgb
    if compression != "jpeg":
        raise ValueError(f"record: {compression!r} is not a still-image format; use Recorder")
    import cv2

    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def check_recording(compression: str, quality, resolution) -> None:
    """One-line errors for a recording the camera cannot make: an unknown format, a quality outside 1-100,
    H.264 at an odd size (4:2:0 chroma halves both axes) or without PyAV installed."""
    if compression not in COMPRESSIONS:
        raise MarvoError(f"--compression {compression!r}: use one of {', '.join(COMPRESSIONS)}")
    if not 1 <= int(quality) <= 100 or int(quality) != quality:
        raise MarvoError(f"--quality {quality}: a recording quality is an integer from 1 to 100")
    if compression != "h264":
        return
    if resolution[0] % 2 or resolution[1] % 2:
        raise MarvoError(f"--compression h264 at {resolution[0]}x{resolution[1]}: H.264's 4:2:0 chroma needs an even "
                         f"width and height; use e.g. {resolution[0] // 2 * 2}x{resolution[1] // 2 * 2}")
    try:
        import av  # noqa: F401
    except ImportError:
        raise MarvoError("--compression h264 needs PyAV (FFmpeg with x264): pip install 'marvo[video]'") from None


class Recorder:
    """The vehicle's recorder: frames go in in time order, each with a payload, and come out as recorded, in
    the same order, with their payloads.

    ``none`` and ``jpeg`` return every frame at once. ``h264`` encodes one video stream with x264 (PyAV) at
    CRF ``h264_crf(quality)``, an I frame every ``H264_KEYFRAME_S`` seconds, ``H264_BFRAMES`` B frames,
    4:2:0 chroma, one thread (the same bytes on every run), and decodes it again: a frame comes out once the
    encoder has emitted it, at most about ``H264_LOOKAHEAD + H264_BFRAMES`` frames later, so what waits is
    bounded whatever the dive's length. ``close`` drains the rest. ``bytes`` counts the encoded stream
    (``kbit_s``: its bitrate)."""

    def __init__(self, compression: str, quality: int | None, width: int, height: int, rate_hz: float):
        """``quality`` 1-100 (None with ``none``: nothing is encoded)."""
        self.compression, self.rate_hz = compression, float(rate_hz)
        self.quality = None if compression == "none" else int(quality)
        self.bytes, self.frames = 0, 0
        self._pending: list = []
        if compression != "h264":
            return
        from fractions import Fraction

        import av

        rate = Fraction(self.rate_hz).limit_denominator(1000)
        enc = av.CodecContext.create("libx264", "w")
        enc.width, enc.height, enc.pix_fmt = int(width), int(height), "yuv420p"
        enc.time_base, enc.framerate = 1 / rate, rate
        keyint = max(1, int(round(H264_KEYFRAME_S * self.rate_hz)))
        enc.options = {"crf": str(h264_crf(quality)), "preset": H264_PRESET,
                       "x264-params": f"keyint={keyint}:min-keyint={keyint}:scenecut=0:bframes={H264_BFRAMES}:"
                                      f"rc-lookahead={H264_LOOKAHEAD}:threads=1"}
        enc.open()
        self._encoder, self._decoder = enc, av.CodecContext.create("h264", "r")
        self._decoder.thread_count = 1

    def summary(self) -> dict | None:
        """What ``dive.yaml`` records of an H.264 recording (codec, CRF, GOP, bitrate); None for stills."""
        if self.compression != "h264":
            return None
        return {"codec": "H.264 (x264 via PyAV), 4:2:0", "crf": h264_crf(self.quality), "preset": H264_PRESET,
                "keyframe_interval_s": H264_KEYFRAME_S, "bframes": H264_BFRAMES, "kbit_s": round(float(self.kbit_s), 1)}

    @property
    def kbit_s(self) -> float | None:
        """The H.264 stream's bitrate so far (None for stills)."""
        return 8e-3 * self.bytes * self.rate_hz / self.frames if self.compression == "h264" and self.frames else None

    def push(self, rgb: np.ndarray, payload=None) -> list:
        """Record ``rgb`` (H, W, 3 uint8); returns the ``(recorded rgb, payload)`` pairs ready now, in order."""
        self.frames += 1
        if self.compression != "h264":
            return [(record(rgb, self.compression, self.quality), payload)]
        import av

        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        frame.pts = self.frames - 1
        self._pending.append(payload)
        return self._decode(self._encoder.encode(frame))

    def close(self) -> list:
        """The frames still inside the encoder, as ``push`` returns them."""
        if self.compression != "h264":
            return []
        out = self._decode(self._encoder.encode(None))
        out += self._drain(self._decoder.decode(None))
        if self._pending:
            raise RuntimeError(f"H.264 recording: {len(self._pending)} frames did not come back from the decoder")
        return out

    def _decode(self, packets) -> list:
        out = []
        for packet in packets:
            self.bytes += packet.size
            out += self._drain(self._decoder.decode(packet))
        return out

    def _drain(self, frames) -> list:
        # the decoder returns frames in display order, the order they went in
        return [(f.to_ndarray(format="rgb24"), self._pending.pop(0)) for f in frames]
