"""``Odometry``: the visual-inertial-barometric estimator, driven one measurement at a time.

A live vehicle (or a ROS node) calls ``step(imu=...)``, ``step(pressure=...)`` and ``step(frame=...)`` as its
messages arrive, in any interleaving, and ``finish()`` at the end of the dive. ``marvo run``
(``pipeline.run_sequence``) is a loop over a recorded ``Sequence`` that feeds the sensor logs first and then
the frames, and writes the reports. Only the current frame, the keyframe image and the growing sensor logs
are held; keyframe images are re-read for loop verification through ``image_source`` (a recorded
sequence), or kept JPEG-encoded in memory when there is none (a live run).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import gtsam
import numpy as np

from marvo.errors import MarvoError
from marvo.io.calibration import CameraCalibration, ImuCalibration, PressureCalibration
from marvo.odometry.config import LearnedFrontendConfig, OdometryConfig
from marvo.odometry.frontend import LOST, FrameTrack, FrontendConfig, KeyframeTracker
from marvo.odometry.imu import GyroRotation, preintegrate, preintegration_params, static_initialisation
from marvo.odometry.keyframes import KeyframeLog, make_constraint
from marvo.odometry.outputs import interpolate_poses
from marvo.odometry.preprocess import preprocessor_for
from marvo.odometry.sensors import depth_from_readings
from marvo.odometry.smoother import KeyframeEstimate, KeyframeSmoother

log = logging.getLogger("marvo.odometry")

#: IMU samples needed before the first keyframe (gravity and gyro bias come from them), and pressure
#: readings (the world's z is the first depth)
MIN_INIT_IMU_SAMPLES = 10
MIN_INIT_PRESSURE_READINGS = 3
#: s of frames the estimator waits for them (a live driver may start after the camera's)
SENSOR_WAIT_S = 2.0


#: The odometry's default matcher: PARA-LoFTR (`marvo`, the shipped weights), the same default as the matcher
#: registry's; `--matcher orb` runs ORB on CLAHE frames (docs/odometry.md, "The default front end", has the
#: measurements that chose it)
DEFAULT_MATCHER = "marvo"


#: learned (detector-free) matchers as the odometry runs them: each frame normalised with its keyframe's batch
#: statistics (``learned.encoding``, ``anchor_reuse``), and at most ``learned.max_matches`` coarse matches refined
LEARNED_MATCHERS = ("marvo", "marvo-nophys", "loftr")


def load_matcher(name: str | None, cfg: LearnedFrontendConfig | None = None):
    """The named matcher (default ``DEFAULT_MATCHER``) with the options the odometry runs it with."""
    from marvo.matching import get_matcher

    cfg = cfg or LearnedFrontendConfig()
    name = (name or DEFAULT_MATCHER).lower()
    if name not in LEARNED_MATCHERS:
        if cfg.weights:
            raise MarvoError(f"--weights {cfg.weights}: weights are for a learned matcher ({', '.join(LEARNED_MATCHERS)}), "
                             f"not {name}")
        return get_matcher(name)
    try:
        return get_matcher(name, encoding=cfg.encoding, anchor_reuse=cfg.anchor_reuse, max_matches=cfg.max_matches,
                           weights=cfg.weights or None)
    except MarvoError as err:
        raise MarvoError(f"{err}; or run the classical front end with --matcher orb") from err


def frontend_config(matcher, cfg: OdometryConfig | None = None) -> FrontendConfig:
    """The front end's settings for ``matcher``: learned matchers match only when a keyframe may be due, after
    degraded tracks too, a degraded track alone makes no keyframe, and their scale ratios take their own floor."""
    cfg = cfg or OdometryConfig()
    if getattr(matcher, "name", "") in LEARNED_MATCHERS:
        return replace(cfg.frontend, max_skipped_frames=cfg.learned.max_skipped_frames,
                       kf_when_degraded=cfg.learned.kf_when_degraded, skip_after_degraded=cfg.learned.skip_after_degraded,
                       min_ratio_sigma=cfg.learned.min_ratio_sigma,
                       ratio_sigma_reference_variance=cfg.learned.ratio_sigma_reference_variance)
    return cfg.frontend


class Faults:
    """One warning per fault: counts them for the summary and log."""

    def __init__(self):
        self.counts: dict[str, int] = {}

    def warn(self, kind: str, message: str, *args) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        log.warning(message, *args)


@dataclass
class Estimate:
    """What ``step`` returns: the newest keyframe's camera pose in the world and the last frame's tracking."""

    t: float | None  # s, the newest keyframe's time (None before the first frame)
    T_world_camera: np.ndarray | None  # (4, 4)
    keyframe: int  # its id (-1 before the first)
    state: str  # tracking state of the last frame matched: ok, degraded or lost
    new_keyframe: bool = False  # this step made a keyframe


@dataclass
class OdometryResult:
    """What ``finish`` returns: every frame's camera pose, the keyframes, loops and the summary's figures."""

    frame_t: np.ndarray  # (N,) s on the IMU clock
    frame_T: np.ndarray  # (N, 4, 4) camera in world
    frame_ns: np.ndarray  # (N,) the frames' own integer times on the IMU clock
    kf_t: np.ndarray  # (K,) s
    kf_T: np.ndarray  # (K, 4, 4)
    kf_ids: list[int]
    kf_frames: list[int]  # frame index of each keyframe
    loops: list
    pgo: dict
    log_rows: list[dict]
    summary: dict[str, Any] = field(default_factory=dict)
    #: (K, 9) each keyframe's velocity in the world and its gyro and accelerometer biases, as the smoother
    #: ended (before any pose-graph correction); None without an IMU
    kf_states: np.ndarray | None = None


class _Stream:
    """A sensor log that grows by appends into a buffer that doubles (amortised O(1) per sample, so an hour
    of 200 Hz IMU costs no copy per frame); ``array()`` is the (N, 1 + C) table of t_ns and values, in time
    order."""

    def __init__(self, columns: int):
        self.columns = columns
        self._buf = np.zeros((1024, 1 + columns))
        self._n = 0
        self._sorted = True
        self.version = 0

    def add(self, t_ns, *values) -> None:
        t = np.atleast_1d(np.asarray(t_ns, dtype=np.float64))
        cols = [np.asarray(v, dtype=np.float64).reshape(len(t), -1) for v in values]
        block = np.column_stack([t, *cols])
        if block.shape[1] != 1 + self.columns:
            raise MarvoError(f"a sensor sample needs {self.columns} values after its time, got {block.shape[1] - 1}")
        if not len(block):
            return
        need = self._n + len(block)
        if need > len(self._buf):
            grown = np.zeros((max(need, 2 * len(self._buf)), 1 + self.columns))
            grown[:self._n] = self._buf[:self._n]
            self._buf = grown
        if self._n and block[0, 0] < self._buf[self._n - 1, 0] or np.any(np.diff(block[:, 0]) < 0):
            self._sorted = False
        self._buf[self._n:need] = block
        self._n = need
        self.version += 1

    def array(self) -> np.ndarray:
        if not self._sorted:
            view = self._buf[:self._n]
            view[:] = view[np.argsort(view[:, 0], kind="stable")]
            self._sorted = True
        return self._buf[:self._n]

    def __len__(self) -> int:
        return self._n


class Odometry:
    """The estimator of ``marvo run`` (docs/odometry.md), one measurement at a time.

    ``camera`` is a ``CameraCalibration`` (its ``time_offset_s`` puts frames on the IMU clock); ``imu`` an
    ``ImuCalibration`` or None; ``pressure`` the pressure sensor's ``PressureCalibration``
    or None. ``matcher`` is a loaded matcher (default: ``pipeline.load_matcher(config.matcher)``).
    ``image_source(frame_index)`` re-reads a frame for loop verification; without it keyframe images are kept
    JPEG-encoded in memory. ``lens`` (a ``LensDistortion``) undistorts the matches of a camera that is not
    pinhole; ``faults`` collects the warnings.
    """

    def __init__(self, config: OdometryConfig | None = None, camera: CameraCalibration | None = None,
                 imu: ImuCalibration | None = None, pressure: PressureCalibration | None = None, matcher=None,
                 image_source: Callable[[int], np.ndarray] | None = None, lens=None, faults: Faults | None = None):
        if camera is None:
            raise MarvoError("Odometry needs the camera's calibration (CameraCalibration)")
        self.cfg = config or OdometryConfig()
        self.K = np.asarray(camera.K, dtype=float)
        self.T_bs = np.asarray(camera.T_BS, dtype=float)
        self.offset_ns = getattr(camera, "time_offset_ns", 0)
        self.noise = imu if self.cfg.imu else None
        self.pressure_params = pressure if self.cfg.pressure else None
        self.matcher = matcher if matcher is not None else load_matcher(self.cfg.matcher or None, self.cfg.learned)
        self.prepare = preprocessor_for(self.matcher)
        self.image_source = image_source
        self.lens = lens
        self.faults = faults or Faults()
        self.tracker = KeyframeTracker(self.matcher, self.K, camera.width, camera.height,
                                       frontend_config(self.matcher, self.cfg), lens=lens)
        self.imu_log = _Stream(6)
        self.pressure_log = _Stream(1)
        self._depth = None
        self._depth_version = -1
        self._imu_version = -1
        self.smoother: KeyframeSmoother | None = None  # built with the first frame, once the lever arm is known
        self.kf = KeyframeLog(constraint_cfg=self.cfg.constraints)
        self.gyro: GyroRotation | None = None
        self.R_bs = self.T_bs[:3, :3]
        self.R_bi = self.noise.T_BS[:3, :3] if self.noise is not None else np.eye(3)  # body <- IMU axes
        self.frame_t: list[float] = []
        self.frame_ns: list[int] = []
        self.frame_state: list[str] = []
        self.thumbs: list = []
        self._kf_jpeg: dict[int, bytes] = {}
        self.k = -1
        self.skipped: list[int] = []  # frames not matched since the last match: they take its tracking state
        self.last_state: str | None = None
        self._pending = None  # the newest frame, when it was skipped: finish() matches it
        self._estimate = None  # (the newest keyframe's pose, key, Estimate) of the last estimate() built
        self._unkeyed = None  # the newest frame, when it was matched but made no keyframe: finish() makes one
        self.lost_run = False
        self.matched = 0
        self.cost_s = {"read": 0.0, "match": 0.0, "two_view": 0.0, "backend": 0.0}
        self.started = time.perf_counter()

    # sensor streams ----------------------------------------------------------------------------------
    def _imu(self) -> np.ndarray:
        return self.imu_log.array()

    def _depth_sensor(self):
        """The depth sensor as the pressure log stands now (None without pressure)."""
        if self.pressure_params is None or len(self.pressure_log) < MIN_INIT_PRESSURE_READINGS:
            return None
        if self._depth_version != self.pressure_log.version:
            arr = self.pressure_log.array()
            self._depth = depth_from_readings(arr[:, 0], self.pressure_params.depth(arr[:, 1]),
                                              self.pressure_params, self.cfg.depth)
            self._depth_version = self.pressure_log.version
        return self._depth

    # the one entry point ----------------------------------------------------------------------------
    def step(self, frame=None, imu=None, pressure=None) -> Estimate:
        """Take any of: ``imu = (t_ns, gyro (3,) rad/s, accel (3,) m/s^2)`` (or arrays of M samples),
        ``pressure = (t_ns, pascals)`` (or arrays), ``frame = (t_ns, image)`` where ``image`` is an array, a
        callable that loads it (called only when the frame is matched), or None for an unreadable frame.
        Returns the current estimate."""
        if imu is not None and self.noise is not None:
            self.imu_log.add(imu[0], imu[1], imu[2])
        if pressure is not None and self.pressure_params is not None:
            self.pressure_log.add(pressure[0], pressure[1])
        new_kf = False
        if frame is not None:
            new_kf = self._frame(int(frame[0]), frame[1], last=False)
        return self.estimate(new_kf)

    def estimate(self, new_keyframe: bool = False) -> Estimate:
        """The current estimate; the same object while nothing it holds has changed (the IMU messages between
        two frames, 20 per frame at 200 Hz, build none)."""
        if self.k < 0 or self.smoother is None:
            return Estimate(t=None, T_world_camera=None, keyframe=-1, state=LOST)
        pose = self.smoother.estimates[self.kf.ids[-1]].pose  # a new object at every smoother read-back
        key = (self.kf.ids[-1], self.last_state, new_keyframe)
        if self._estimate is not None and self._estimate[0] is pose and self._estimate[1] == key:
            return self._estimate[2]
        T = pose.compose(gtsam.Pose3(self.T_bs)).matrix()
        out = Estimate(t=self.kf.times[-1], T_world_camera=T, keyframe=self.kf.ids[-1],
                       state=self.last_state or "ok", new_keyframe=new_keyframe)
        self._estimate = (pose, key, out)  # holding the pose keeps its identity from being reused
        return out

    # frames ------------------------------------------------------------------------------------------
    def _load(self, i: int, image):
        t_read = time.perf_counter()
        try:
            img = image() if callable(image) else image
            img = self.prepare(img) if img is not None else None
        except (MarvoError, OSError, ValueError) as err:
            self.faults.warn("unreadable_image", "frame %d unreadable (%s); its pose comes from IMU/pressure and its "
                             "neighbours", i, err)
            img = None
        self.cost_s["read"] += time.perf_counter() - t_read
        return img

    def _frame(self, t_ns: int, image, last: bool) -> bool:
        """Track one frame (index i = frames so far); True when it became a keyframe."""
        if not last:
            i = len(self.frame_t)
            t_ns = t_ns + self.offset_ns
            t = t_ns * 1e-9
            if self.frame_t and t <= self.frame_t[-1]:
                raise MarvoError(f"frame at t={t:.9f} s is not after the previous one ({self.frame_t[-1]:.9f} s); "
                                 "give frames in time order")
            self.frame_t.append(t)
            self.frame_ns.append(t_ns)
            self.frame_state.append(LOST)
            self._pending = self._unkeyed = None
        else:
            i = len(self.frame_t) - 1
            t = self.frame_t[i]
        tracker = self.tracker
        if self.k >= 0 and not last and not tracker.wants_match(t, self.last_state):
            self.skipped.append(i)
            self._pending = (i, image)
            return False
        if self.k < 0 and not self._sensors_ready(t):
            return False
        # without vision only the first frame is read (it starts the world); the others are lost by choice
        img = self._load(i, image) if self.cfg.vision or self.k < 0 else None
        if self.k < 0:
            if img is None:
                return False
            self.k = 0
            self._initialise(t)
            tracker.set_keyframe(img, t, 0)
            if self.gyro is not None:
                self.gyro.reset(t, self.smoother.estimates[0].bias.gyroscope())
            self.kf.add(0, i, t, FrameTrack(state="ok"), None, self.smoother)
            self._keep_keyframe(0, i, img)
            self.frame_state[i] = "ok"
            return True
        track = self._track(i, t, img)
        # without vision a keyframe only bounds the preintegration: one every kf_max_interval_s
        due = (tracker.keyframe_due(track, t) if self.cfg.vision
               else t - self.kf.times[-1] >= self.cfg.frontend.kf_max_interval_s - 1e-6)
        if due or (last and img is not None) or (last and t > self.kf.times[-1]):
            self._add_keyframe(i, t, img, track)
            return True
        self._unkeyed = (i, t, img, track)
        return False

    def _track(self, i: int, t: float, img) -> FrameTrack:
        """Match frame i against the keyframe (the gyro's rotation held) and book its tracking state."""
        R_prior = None
        if self.gyro is not None:
            if self._imu_version != self.imu_log.version:
                self.gyro.update(self._imu())
                self._imu_version = self.imu_log.version
            # gyro rotation keyframe -> frame, in camera axes as the tracker wants it (X_frame = R X_kf + t)
            R_b = self.R_bi @ self.gyro.advance(t) @ self.R_bi.T
            R_prior = (self.R_bs.T @ R_b @ self.R_bs).T
        up_kf = None
        kf_est = self.smoother.estimates.get(self.tracker.kf_id) if R_prior is not None else None
        if kf_est is not None:  # the world's up in the keyframe's camera, from the smoother's attitude
            up_kf = (kf_est.pose.rotation().matrix() @ self.R_bs)[2]
        t_track = time.perf_counter()
        track = self.tracker.track(img, R_prior, up_kf) if img is not None else FrameTrack(state=LOST)
        self.matched += img is not None
        self.cost_s["match"] += track.match_ms * 1e-3
        self.cost_s["two_view"] += time.perf_counter() - t_track - track.match_ms * 1e-3
        self.frame_state[i] = track.state
        for j in self.skipped:
            self.frame_state[j] = track.state
        self.skipped.clear()
        self.last_state = track.state
        if track.state == LOST and not self.lost_run and not self.cfg.vision:
            log.info("vision: false: no frame is read or matched, IMU and pressure carry the state")
        elif track.state == LOST and not self.lost_run:
            self.faults.warn("tracking_lost", "visual tracking lost at t=%.2f s (frame %d): IMU and pressure carry the state", t, i)
        elif track.state != LOST and self.lost_run:
            log.info("visual tracking re-initialised at t=%.2f s (frame %d)", t, i)
        self.lost_run = track.state == LOST
        return track

    def _add_keyframe(self, i: int, t: float, img, track: FrameTrack) -> None:
        """Frame i becomes keyframe k + 1: IMU preintegration, the visual constraint and the depth go to the
        smoother."""
        self._unkeyed = None
        self.k += 1
        k, kf, smoother, tracker = self.k, self.kf, self.smoother, self.tracker
        depth = self._depth_sensor()
        pim = None
        if self.noise is not None:
            pim = smoother.new_preintegration()
            preintegrate(pim, self._imu(), kf.times[-1], t)
        # the track is against the tracker's keyframe, which is older than k - 1 after an unreadable frame
        ref = tracker.kf_id
        u_pred = _predicted_camera_motion(smoother, pim, self.T_bs) if pim is not None and ref == k - 1 else None
        cons = make_constraint(track, ref, k, kf, self.K, tracker.cfg, u_predicted=u_pred)
        z = depth.z_at(t) if depth is not None else None
        t0 = time.perf_counter()
        smoother.add_keyframe(k, t, pim, [cons] if cons is not None else [], z_meas=z,
                              z_sigma=depth.sigma if depth is not None else 0.05)
        backend_ms = (time.perf_counter() - t0) * 1e3
        self.cost_s["backend"] += backend_ms * 1e-3
        kf.add(k, i, t, track, cons, smoother, backend_ms=backend_ms)
        if img is not None:
            tracker.set_keyframe(img, t, k, last_track=track)
            if self.gyro is not None:
                self.gyro.reset(t, smoother.estimates[k].bias.gyroscope())
        self._keep_keyframe(k, i, img)

    def _keep_keyframe(self, k: int, i: int, img) -> None:
        self.thumbs.append(_thumbnail(img) if img is not None else None)
        if self.image_source is None and img is not None:
            import cv2

            ok, buf = cv2.imencode(".jpg", img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2BGR),
                                   [cv2.IMWRITE_JPEG_QUALITY, 95])
            if ok:
                self._kf_jpeg[i] = buf.tobytes()

    def keyframe_image(self, i: int) -> np.ndarray:
        """Frame ``i`` (a keyframe) again, as the front end prepares it, for loop verification."""
        if self.image_source is not None:
            return self.prepare(self.image_source(i))
        import cv2

        if i not in self._kf_jpeg:
            raise MarvoError(f"frame {i} is not a kept keyframe")
        img = cv2.imdecode(np.frombuffer(self._kf_jpeg[i], np.uint8), cv2.IMREAD_UNCHANGED)
        return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    def _sensors_ready(self, t: float) -> bool:
        """Whether the first keyframe can start: gravity needs IMU samples and the world's z a depth reading.
        Live, those messages may come after the first frames: the estimator waits ``SENSOR_WAIT_S`` of frames
        for them, then goes on without the missing sensor, with a warning."""
        no_imu = self.noise is not None and len(self.imu_log) < MIN_INIT_IMU_SAMPLES
        no_depth = self.pressure_params is not None and len(self.pressure_log) < MIN_INIT_PRESSURE_READINGS
        if not (no_imu or no_depth):
            return True
        if t - self.frame_t[0] < SENSOR_WAIT_S:
            return False
        if no_imu:
            self.faults.warn("missing_imu", "no IMU samples in the first %.1f s of frames: running without IMU", SENSOR_WAIT_S)
            self.noise = None
        if no_depth:
            self.faults.warn("missing_pressure", "no pressure readings in the first %.1f s of frames: running without "
                             "the depth factor", SENSOR_WAIT_S)
            self.pressure_params = None
        return True

    def _initialise(self, t: float) -> None:
        """First keyframe: attitude and gyro bias from a still IMU window, position z from pressure."""
        noise, depth = self.noise, self._depth_sensor()
        self.smoother = KeyframeSmoother(self.T_bs, preintegration_params(noise) if noise is not None else None,
                                         depth.lever_arm if depth is not None else None, self.cfg.smoother)
        bias = gtsam.imuBias.ConstantBias()
        moving, gyro_sigma = False, None
        if noise is not None:
            imu_arr = self._imu()
            self.gyro = GyroRotation(imu_arr)
            self._imu_version = self.imu_log.version
            init = static_initialisation(imu_arr, t, R_bi=noise.T_BS[:3, :3])
            if not init.low_motion:
                self.faults.warn("no_static_window", "no still IMU window near t=%.2f s: gravity taken from the "
                                 "stillest second (%.2f-%.2f s)", t, *init.window)
            R_wb = init.R_wb
            # a still window's mean gyro is the bias; a moving one's is mostly the turn rate, so the bias
            # then starts at zero and is left to the smoother (with a wider prior)
            if init.low_motion:
                bias = gtsam.imuBias.ConstantBias(np.zeros(3), init.gyro_bias)
                gyro_sigma = init.gyro_bias_sigma
            else:
                moving = True
        else:
            # without an IMU the body is assumed level at the start: there is no gravity to tell otherwise
            R_wb = np.eye(3)
        z = depth.z_at(t, half_window=0.5) if depth is not None else None
        p = np.array([0.0, 0.0, 0.0 if z is None else z])
        if z is not None:
            p[2] -= (R_wb @ depth.lever_arm)[2]
        est = KeyframeEstimate(t=t, pose=gtsam.Pose3(gtsam.Rot3(R_wb), p), velocity=np.zeros(3), bias=bias)
        self.smoother.initialise(0, est, z_meas=z, z_sigma=depth.sigma if depth is not None else 0.05, moving=moving,
                                 gyro_bias_sigma=gyro_sigma)

    # the end of the dive -----------------------------------------------------------------------------
    def finish(self) -> OdometryResult:
        """Match the newest frame if it was skipped, close loops, optimise the keyframe pose graph, and give
        every frame a camera pose. The caller writes the reports (``pipeline.write_outputs``)."""
        from marvo.odometry.loop_closure import detect_loops
        from marvo.odometry.pose_graph import close_loops

        if self.k < 0:
            raise MarvoError("no camera frame could be read; check the frames")
        # the last frame is always matched and always a keyframe, as the trajectory's end
        if self._pending is not None:
            i, image = self._pending
            self.skipped = [j for j in self.skipped if j != i]
            self._frame(self.frame_ns[i], image, last=True)
        elif self._unkeyed is not None:
            i, t, img, track = self._unkeyed
            if img is not None or t > self.kf.times[-1]:
                self._add_keyframe(i, t, img, track)
        self._pending = self._unkeyed = None
        kf, smoother = self.kf, self.smoother
        t_batch = time.perf_counter()
        batch = smoother.refine()
        self.cost_s["final_batch"] = time.perf_counter() - t_batch
        t_loops = time.perf_counter()
        kf_T_cam = np.array([(smoother.estimates[j].pose.compose(gtsam.Pose3(self.T_bs))).matrix() for j in kf.ids])
        kf_t = np.array(kf.times)
        loops, pgo_info = [], {"method": None}
        if self.cfg.pgo and self.cfg.vision and len(kf.ids) > 2:
            loops = detect_loops(_KeyframeImages(self), kf, kf_T_cam, self.thumbs, self.matcher, self.K,
                                 cfg=self.cfg.loops, prepare=lambda image: image, lens=self.lens)
            if loops:
                depth = self._depth_sensor()
                kf_depths = [depth.z_at(t) for t in kf_t] if depth is not None else None
                kf_T_cam, pgo_info, loops = close_loops(kf.ids, kf_T_cam, loops, self.cfg.pose_graph, self.noise is not None,
                                                        kf_depths, self.T_bs, depth)
        times = np.asarray(self.frame_t)
        frame_T = interpolate_poses(kf_t, kf_T_cam, times)
        self.cost_s["loops_and_pgo"] = time.perf_counter() - t_loops
        wall_s = time.perf_counter() - self.started
        n = len(times)
        duration = float(times[-1] - times[0]) if n > 1 else 0.0
        backend = np.array(kf.backend_ms) if kf.backend_ms else np.zeros(1)
        states = np.asarray(self.frame_state, dtype=object)
        summary = {
            "frames": n, "keyframes": len(kf.ids), "matcher": getattr(self.matcher, "name", self.cfg.matcher),
            "imu": self.noise is not None, "pressure": self._depth_sensor() is not None, "pgo": pgo_info, "final_batch": batch,
            "loops": len(loops), "wall_s": wall_s, "duration_s": duration,
            "real_time_factor": duration / max(wall_s, 1e-9),
            "backend_ms_p50": float(np.percentile(backend, 50)), "backend_ms_p95": float(np.percentile(backend, 95)),
            "tracking": {s: int(np.sum(states == s)) for s in ("ok", "degraded", "lost")},
            "faults": self.faults.counts, "matched_frames": self.matched,
            "cost_ms_per_frame": {key: 1e3 * v / max(n, 1) for key, v in self.cost_s.items()},
        }
        kf_states = None
        if self.noise is not None:
            est = [smoother.estimates[j] for j in kf.ids]
            kf_states = np.array([np.r_[e.velocity, e.bias.gyroscope(), e.bias.accelerometer()] for e in est])
        return OdometryResult(frame_t=times, frame_T=frame_T, frame_ns=np.asarray(self.frame_ns, dtype=np.int64), kf_t=kf_t, kf_T=kf_T_cam, kf_ids=list(kf.ids),
                              kf_frames=list(kf.frames),
                              loops=loops, pgo=pgo_info, log_rows=kf.rows, summary=summary, kf_states=kf_states)


class _KeyframeImages:
    """What ``detect_loops`` reads keyframe images from: ``image(i)`` through the odometry."""

    def __init__(self, odometry: Odometry):
        self.odometry = odometry

    def image(self, i: int) -> np.ndarray:
        return self.odometry.keyframe_image(i)


def _predicted_camera_motion(smoother: KeyframeSmoother, pim, T_bs: np.ndarray) -> np.ndarray:
    """IMU-predicted position of the new keyframe's camera in the last keyframe's camera (metres)."""
    prev = smoother.estimates[smoother.last_keyframe]
    nav = pim.predict(gtsam.NavState(prev.pose, prev.velocity), prev.bias)
    Tbs = gtsam.Pose3(T_bs)
    return np.asarray(prev.pose.compose(Tbs).between(nav.pose().compose(Tbs)).translation())


def _thumbnail(image: np.ndarray) -> np.ndarray:
    """A 32x24 zero-mean unit-norm grayscale thumbnail: the appearance descriptor for loop candidates."""
    import cv2

    g = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    small = cv2.resize(g, (32, 24), interpolation=cv2.INTER_AREA).astype(np.float32).ravel()
    small -= small.mean()
    return small / max(float(np.linalg.norm(small)), 1e-6)
