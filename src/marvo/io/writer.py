"""``SequenceWriter``: writes a sequence in our EuRoC/ASL layout, one frame at a time.

Frame files are written atomically as they arrive; each ``data.csv`` is streamed into a temporary file
beside it and renamed into place by ``close()``, so a crashed simulation leaves no half-listed sequence.
Use it as a context manager: on an exception the temporary lists are discarded. With ``background=True``
the frame files are encoded and written in a thread while the caller renders the next frame (at most
``PENDING_FRAMES`` wait; an error there is raised by the next ``add_frame`` or by ``close``).
"""
from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import os
from pathlib import Path
from typing import IO, Any

import numpy as np

from marvo.errors import MarvoError
from marvo.io.atomic import atomic_imwrite, atomic_open, atomic_save_npz
from marvo.io.calibration import (IMU_KEYS, PRESSURE_KEYS, PressureCalibration, write_camera_yaml, write_imu_yaml,
                                  write_pressure_yaml)
from marvo.io.images import LIT_KEYS, WATER_KEYS, check_water_fields, depth_to_png_mm
from marvo.io.tables import check_timestamps_ns, write_table
from marvo.io.trajectory import write_euroc_groundtruth
from marvo.io.yamlfile import write_euroc_yaml

FRAME_CSV_HEADER = "#timestamp [ns],filename"
IMU_CSV_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
                  "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")
PRESSURE_CSV_HEADER = "#timestamp [ns],pressure [Pa]"
#: frames a background writer holds at most before ``add_frame`` waits for the oldest to be on disk
PENDING_FRAMES = 2


class SequenceWriter:
    """Write ``root/mav0/{cam0, depth0, water0, imu0, pressure0, state_groundtruth_estimate0}``."""

    def __init__(self, root: str | os.PathLike, background: bool = False):
        """``background``: write frame files in a thread (the caller must not change the arrays it passed
        to ``add_frame`` afterwards; the simulator's are new every frame)."""
        root = Path(root)
        self.mav0 = root if root.name == "mav0" else root / "mav0"
        self.mav0.mkdir(parents=True, exist_ok=True)
        self._stack = contextlib.ExitStack()
        self._lists: dict[str, IO[str]] = {}
        self._last_t_ns: int | None = None
        self._resolution: tuple[int, int] | None = None
        self.frames_written = 0
        self._pool = concurrent.futures.ThreadPoolExecutor(1, "marvo-writer") if background else None
        self._pending: collections.deque[concurrent.futures.Future] = collections.deque()

    # camera ------------------------------------------------------------------------------------------
    def write_camera_yaml(self, K, distortion, resolution, rate_hz: float, T_BS, distortion_model: str = "radial-tangential",
                          time_offset_s: float = 0.0) -> None:
        """cam0/sensor.yaml; ``T_BS`` is camera-to-body. Later frames must have this ``resolution (w, h)``."""
        write_camera_yaml(self.mav0 / "cam0" / "sensor.yaml", K, distortion, resolution, rate_hz, T_BS,
                          distortion_model, time_offset_s)
        self._resolution = (int(resolution[0]), int(resolution[1]))

    def _frame_list(self, sensor: str) -> IO[str]:
        if sensor not in self._lists:
            f = self._stack.enter_context(atomic_open(self.mav0 / sensor / "data.csv", "w"))
            f.write(FRAME_CSV_HEADER + "\n")
            self._lists[sensor] = f
        return self._lists[sensor]

    def add_frame(self, t_ns: int, rgb_uint8: np.ndarray, depth_m: np.ndarray | None = None,
                  water: dict[str, np.ndarray] | None = None) -> None:
        """Write one frame: ``rgb_uint8 (H, W, 3)`` or ``(H, W)``, optional z-depth ``(H, W)`` metres, water fields."""
        t_ns = int(t_ns)
        if self._last_t_ns is not None and t_ns <= self._last_t_ns:
            raise MarvoError(f"{self.mav0 / 'cam0'}: frame time {t_ns} ns does not follow {self._last_t_ns} ns; "
                             f"add frames in strictly increasing time")
        rgb = np.asarray(rgb_uint8)
        if rgb.dtype != np.uint8 or rgb.ndim not in (2, 3) or (rgb.ndim == 3 and rgb.shape[2] != 3):
            raise MarvoError(f"{self.mav0 / 'cam0'}: frame at {t_ns} ns is {rgb.dtype} {rgb.shape}; "
                             f"pass (H, W, 3) or (H, W) uint8")
        hw = rgb.shape[:2]
        if self._resolution is not None and (hw[1], hw[0]) != self._resolution:
            raise MarvoError(f"{self.mav0 / 'cam0'}: frame at {t_ns} ns is {hw[1]}x{hw[0]}, sensor.yaml says "
                             f"{self._resolution[0]}x{self._resolution[1]}; render at the camera resolution")
        name = f"{t_ns}"
        if depth_m is not None:
            depth_m = np.asarray(depth_m)
            if depth_m.shape != hw:
                raise MarvoError(f"{self.mav0 / 'depth0'}: depth at {t_ns} ns has shape {depth_m.shape}, "
                                 f"the image {hw}; pass a depth map of the image size")
        if water is not None:
            missing = [k for k in WATER_KEYS if k not in water]
            if missing:
                raise MarvoError(f"{self.mav0 / 'water0'}: water fields {missing} missing at {t_ns} ns; "
                                 f"pass {list(WATER_KEYS)}")
            check_water_fields(water, hw, self.mav0 / "water0" / f"{name}.npz")
        def write_files() -> None:
            atomic_imwrite(self.mav0 / "cam0" / "data" / f"{name}.png", rgb)
            if depth_m is not None:
                atomic_imwrite(self.mav0 / "depth0" / "data" / f"{name}.png", depth_to_png_mm(depth_m))
            if water is not None:
                # float32 halves the files (the fields are model parameters, far coarser than float32 steps);
                # uncompressed because deflate gains ~15% on metric ranges at ten times the cost (100 vs 10 ms).
                # the vehicle lights' fields, when present, in float16 (two more colour images a frame)
                lit = {k: np.asarray(water[k], dtype=np.float16) for k in LIT_KEYS if k in water}
                atomic_save_npz(self.mav0 / "water0" / "data" / f"{name}.npz", compressed=False,
                                **{k: np.asarray(water[k], dtype=np.float32) for k in WATER_KEYS}, **lit)

        if self._pool is None:
            write_files()
        else:
            while self._pending and (self._pending[0].done() or len(self._pending) >= PENDING_FRAMES):
                self._pending.popleft().result()  # an error in an earlier frame's files surfaces here
            self._pending.append(self._pool.submit(write_files))
        self._frame_list("cam0").write(f"{t_ns},{name}.png\n")
        if depth_m is not None:
            self._frame_list("depth0").write(f"{t_ns},{name}.png\n")
        if water is not None:
            self._frame_list("water0").write(f"{t_ns},{name}.npz\n")
        self._last_t_ns = t_ns
        self.frames_written += 1

    def _drain(self) -> None:
        """Wait for the background writes; the first error among them is raised."""
        try:
            while self._pending:
                self._pending.popleft().result()
        finally:
            for f in self._pending:
                f.cancel()
            self._pending.clear()

    # other sensors -----------------------------------------------------------------------------------
    def write_imu(self, t_ns, gyro, accel, params_dict: dict[str, Any]) -> None:
        """imu0/data.csv (gyro rad/s then accel m/s^2, IMU frame) and imu0/sensor.yaml from ``params_dict``."""
        path = self.mav0 / "imu0" / "data.csv"
        t_ns = np.asarray(t_ns, dtype=np.int64).ravel()
        gyro, accel = np.asarray(gyro, dtype=np.float64), np.asarray(accel, dtype=np.float64)
        if gyro.shape != (t_ns.size, 3) or accel.shape != (t_ns.size, 3):
            raise MarvoError(f"{path}: write_imu needs gyro and accel of shape ({t_ns.size}, 3); got "
                             f"{gyro.shape} and {accel.shape}")
        missing = [k for k in IMU_KEYS if k not in params_dict]
        if missing:
            raise MarvoError(f"{path.parent / 'sensor.yaml'}: IMU parameters {missing} missing; pass them all")
        check_timestamps_ns(t_ns, path)
        write_imu_yaml(path.parent / "sensor.yaml", params_dict)
        with atomic_open(path, "w") as f:
            write_table(f, IMU_CSV_HEADER, t_ns, np.hstack([gyro, accel]))

    def write_pressure(self, t_ns, pa, params_dict: PressureCalibration | dict[str, Any]) -> None:
        """pressure0/data.csv (absolute Pa) and pressure0/sensor.yaml from ``params_dict`` (a
        ``PressureCalibration`` or a dict with its sensor.yaml keys)."""
        path = self.mav0 / "pressure0" / "data.csv"
        t_ns = np.asarray(t_ns, dtype=np.int64).ravel()
        pa = np.asarray(pa, dtype=np.float64).ravel()
        if pa.shape != t_ns.shape:
            raise MarvoError(f"{path}: write_pressure needs one pressure per timestamp; got {pa.size} for {t_ns.size}")
        missing = [] if isinstance(params_dict, PressureCalibration) else [k for k in PRESSURE_KEYS if k not in params_dict]
        if missing:
            raise MarvoError(f"{path.parent / 'sensor.yaml'}: pressure parameters {missing} missing; pass them all")
        check_timestamps_ns(t_ns, path)
        write_pressure_yaml(path.parent / "sensor.yaml", params_dict)
        with atomic_open(path, "w") as f:
            write_table(f, PRESSURE_CSV_HEADER, t_ns, pa[:, None])

    def write_groundtruth(self, t_ns, p, q_wxyz, v, bg, ba) -> None:
        """state_groundtruth_estimate0/data.csv: body pose in world (q w first), velocity, gyro/accel biases."""
        folder = self.mav0 / "state_groundtruth_estimate0"
        write_euroc_groundtruth(folder / "data.csv", t_ns, p, q_wxyz, v, bg, ba)
        write_euroc_yaml(folder / "sensor.yaml", {"sensor_type": "visual-inertial", "T_BS": np.eye(4)},
                         comment="simulated ground truth of the body (IMU) frame")

    # lifetime ----------------------------------------------------------------------------------------
    def close(self) -> None:
        """Wait for the frame files, then rename the streamed frame lists into place; refuse a sequence whose
        camera has no calibration. A frame file that failed to write fails the close (its lists are discarded)."""
        try:
            self._drain()
        except BaseException as err:
            self._discard(type(err), err, err.__traceback__)
            raise
        if self._pool is not None:
            self._pool.shutdown(wait=True)
        self._stack.close()
        self._lists.clear()
        if self.frames_written and not (self.mav0 / "cam0" / "sensor.yaml").is_file():
            raise MarvoError(f"{self.mav0 / 'cam0' / 'sensor.yaml'}: frames were written but no calibration; "
                             f"call write_camera_yaml before close")

    def __enter__(self) -> "SequenceWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            with contextlib.suppress(Exception):
                self._drain()
            self._discard(exc_type, exc, tb)

    def _discard(self, exc_type, exc, tb) -> None:
        # Hand the exception to each atomic_open so it deletes its temporary list instead of renaming it.
        self._stack.__exit__(exc_type, exc, tb)
        self._lists.clear()
        if self._pool is not None:
            self._pool.shutdown(wait=True)
