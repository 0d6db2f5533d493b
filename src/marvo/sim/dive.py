"""``marvo synth dive``: simulate a whole dive and write it as a sequence (DESIGN.md layout).

Camera frames (RGB through the water model, metric z-depth, water fields), a 200 Hz IMU, a 20 Hz pressure
sensor and ground truth at the IMU rate. Frames are rendered and written one at a time (memory stays
bounded whatever the length); the dive is fully determined by the arguments and the seed.
Besides ``mav0/`` the sequence root holds ``dive.yaml``: the arguments, the water draw and the sensor
truths a reader cannot see (pressure offset), so a frame can be rendered again (the contact sheet does).
"""
from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np
import yaml

from marvo.errors import MarvoError
from marvo.io.atomic import atomic_write_text
from marvo.io.progress import progress_bar
from marvo.io.units import parse_size
from marvo.sim.camera import CameraRig, Recorder, check_recording
from marvo.sim.imu import IMU_GRADES, ImuSimulator, SimulatedImu
from marvo.sim.pressure import PressureSensor
from marvo.sim.render import render_view
from marvo.sim.scene import Seafloor, check_seabed
from marvo.sim.trajectory import TrajectoryState, make_trajectory

#: first timestamp of every simulated dive (2023-11-14, a plausible clock; readers see nanoseconds)
T0_NS = 1_700_000_000_000_000_000
_IMU_CHUNK = 4000  # samples of trajectory state evaluated at a time (20 s at 200 Hz)
#: --snow above this (particles per cubic metre) is refused: every frame would be a wall of particles
MAX_SNOW_PER_M3 = 20000.0
#: the vehicle (body origin) must stay this far below the surface
MIN_VEHICLE_DEPTH_M = 0.5


def body_to_world(state: TrajectoryState) -> np.ndarray:
    """(N, 4, 4) body-to-world poses T_WB."""
    T = np.tile(np.eye(4), (len(state.t), 1, 1))
    T[:, :3, :3] = state.R_WB
    T[:, :3, 3] = state.p
    return T


def _streams(seed: int) -> dict[str, np.random.Generator]:
    # one independent stream per sensor: changing the camera rate leaves the IMU noise unchanged
    names = ("water", "imu", "pressure", "image")
    return {n: np.random.default_rng(s) for n, s in zip(names, np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 4]).spawn(len(names)))}


def sample_times_ns(seconds: float, rate_hz: float) -> np.ndarray:
    """Timestamps (ns) of a sensor running at ``rate_hz`` from t = 0 to ``seconds`` inclusive."""
    n = int(np.floor(seconds * rate_hz + 1e-9)) + 1
    return T0_NS + np.round(np.arange(n) * (1e9 / rate_hz)).astype(np.int64)


def _seconds(t_ns: np.ndarray) -> np.ndarray:
    return (np.asarray(t_ns) - T0_NS) * 1e-9


def synth_dive(out, seconds: float = 30.0, seed: int = 0, water: str = "3C", trajectory: str = "survey",
               resolution=(640, 480), rate: float = 10.0, camera: str = "down", progress: bool = True,
               altitude: float | None = None, lights: str = "none", lamp_power: float = 20.0, daylight: float = 1.0,
               overwrite: bool = False, compression: str = "none", quality: int = 85,
               imu_grade: str = "adis16448", caustics: bool = False, snow: float = 0.0, exposure_ms: float = 0.0,
               seabed_depth: float = 15.0, forward_scatter: float = 0.0, auto_exposure: bool = False,
               exposure_tau: float = 0.5, exposure_jitter: float = 0.01, seabed: str = "mixed",
               imu_seed: int | None = None) -> Path:
    """Simulate a dive into the sequence folder ``out``; returns its path.

    ``altitude`` (m) replaces the drawn survey altitude; ``lights`` (``none``, ``spot``, ``pair``) fixes
    lamps to the camera with ``lamp_power`` each (``marvo.sim.lights``); ``daylight`` scales the ambient light
    on the seabed (``W`` and the veiling light it makes) before the camera meters the scene: 1 as drawn,
    small at depth or at night, where the lamps are the light. A folder that already holds a sequence is
    refused unless ``overwrite``, which deletes it first (its old frames would stay beside the new ones).
    ``compression`` ``jpeg`` records every frame through JPEG at ``quality`` (1-100), ``h264`` records the dive
    as one H.264 video stream (x264 at CRF 0.51 x (100 - quality), ``sim.camera.Recorder``; needs PyAV), as a
    vehicle's recorder does; the water fields stay those of the uncompressed image formation. ``imu_grade`` picks the IMU part
    (``sim.imu.IMU_GRADES``: ``adis16448``, EuRoC's, or a ``navigation``, ``tactical`` or ``mems`` part);
    ``imu_seed`` draws its noise and bias walks from ``numpy.random.default_rng(imu_seed)`` instead of the dive's
    seed, everything else unchanged: the same images, poses and pressure under another IMU noise draw.
    ``caustics`` lays the sunlight caustics of surface waves on the seabed's daylight (``sim.caustics``; they
    fade with depth: a shallow ``seabed_depth``, in metres, shows them); ``snow`` is the marine snow's density
    in particles per cubic metre (``sim.snow``); ``exposure_ms`` the shutter time, over which each frame is
    motion-blurred (``sim.motion_blur``; the frame's timestamp is the middle of its exposure).
    ``forward_scatter`` is the strength of the small-angle scattering blur of the direct signal (``sim.forward_scatter``;
    0 none, 0.5-0.9 physical). ``auto_exposure`` meters every frame and follows it with a first-order
    lag of ``exposure_tau`` seconds, each frame's exposure jittered by ``exposure_jitter`` (rms of the log gain),
    the noise growing with the analog gain (``sim.exposure``); the per-frame gains go to ``mav0/cam0/exposure.csv``.
    ``seabed`` names the ground (``sim.scene.SEABEDS``: ``mixed``, ``sand``, ``gravel``, ``reef``, ``mud``,
    ``seagrass``, ``pipeline``, ``wreck``); over a pipeline or a wreck the dive starts at the structure."""
    from marvo.sim.exposure import check_auto_exposure
    from marvo.sim.forward_scatter import check_strength

    from marvo.sim.lights import check_rig, light_rig

    lamps = light_rig(lights, float(lamp_power))
    check_rig(lamps)
    if not (np.isfinite(daylight) and 0.0 <= daylight <= 1.0) or (daylight == 0 and not lamps):
        raise MarvoError(f"--daylight {daylight}: use 0 to 1 (0 only with --lights spot or pair: nothing would light the seabed)")
    check_recording(compression, quality, parse_size(resolution))
    if imu_grade not in IMU_GRADES:
        raise MarvoError(f"--imu-grade {imu_grade!r}: use one of {', '.join(IMU_GRADES)}")
    if imu_seed is not None and (isinstance(imu_seed, bool) or not isinstance(imu_seed, (int, np.integer)) or imu_seed < 0):
        raise MarvoError(f"--imu-seed {imu_seed}: a whole number >= 0 (or leave it out: the dive's --seed draws the IMU noise)")
    if not (np.isfinite(snow) and 0.0 <= snow <= MAX_SNOW_PER_M3):
        raise MarvoError(f"--snow {snow}: a density in particles per cubic metre, from 0 (none) to {MAX_SNOW_PER_M3:g}")
    frame_ms = 1e3 / float(rate) if np.isfinite(rate) and rate > 0 else np.inf
    if not (np.isfinite(exposure_ms) and 0.0 <= exposure_ms <= frame_ms):
        raise MarvoError(f"--exposure-ms {exposure_ms}: a shutter time from 0 (no motion blur) to the frame period "
                         f"({frame_ms:g} ms at --rate {rate:g})")
    if not (np.isfinite(seabed_depth) and 2.0 <= seabed_depth <= 200.0):
        raise MarvoError(f"--seabed-depth {seabed_depth}: use 2 to 200 m below the surface")
    forward_scatter = check_strength(forward_scatter)
    check_seabed(seabed)
    exposure_tau, exposure_jitter = check_auto_exposure(exposure_tau, exposure_jitter)
    options = {"altitude": None if altitude is None else float(altitude), "lights": lights,
               "lamp_power": float(lamp_power), "daylight": float(daylight), "compression": compression,
               "quality": int(quality) if compression != "none" else None, "imu_grade": imu_grade,
               "imu_seed": None if imu_seed is None else int(imu_seed),
               "caustics": bool(caustics), "snow": float(snow), "exposure_ms": float(exposure_ms),
               "seabed_depth": float(seabed_depth), "forward_scatter": forward_scatter,
               "auto_exposure": bool(auto_exposure), "exposure_tau": exposure_tau, "exposure_jitter": exposure_jitter,
               "seabed": seabed}
    with single_torch_thread():
        return _synth_dive(out, seconds, seed, water, trajectory, resolution, rate, camera, progress, lamps, options,
                           overwrite)


@contextlib.contextmanager
def single_torch_thread():
    """Run the water model's torch kernels on one thread: on a shared CPU a second thread spins on
    locks (measured 4x slower per frame at load 11 on 2 cores), and frames are rendered one at a time."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def _synth_dive(out, seconds, seed, water, trajectory, resolution, rate, camera, progress, lamps, options,
                overwrite=False) -> Path:
    from marvo.io.writer import SequenceWriter
    from marvo.physics.water import sample_water

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise MarvoError(f"{out}: exists and is not a folder; pass a new folder for the sequence")
    if ((out / "mav0").exists() or (out / "dive.yaml").exists()) and not overwrite:
        raise MarvoError(f"{out}: already holds a sequence; pass a new folder, or --overwrite to replace it")
    width, height = parse_size(resolution)
    rig = CameraRig(camera, width, height, float(rate))
    seconds = float(seconds)
    streams = _streams(seed)
    scene = Seafloor(seed, seabed_depth_m=options["seabed_depth"], seabed=options["seabed"])
    traj = make_trajectory(trajectory, scene, seconds, seed, camera, options["altitude"])
    _check_submerged(traj, seconds, options["seabed_depth"])
    drawn = sample_water(streams["water"], water, nominal_range_m=None)
    water_params = exposed_water(drawn, options["daylight"], scene, traj, rig, lamps, options["auto_exposure"])
    imu_noise = IMU_GRADES[options["imu_grade"]]
    baro = PressureSensor()
    offset_pa = float(streams["pressure"].uniform(-baro.max_offset_pa, baro.max_offset_pa))
    if overwrite:
        import shutil

        shutil.rmtree(out / "mav0", ignore_errors=True)
        (out / "dive.yaml").unlink(missing_ok=True)

    with SequenceWriter(out, background=True) as writer:  # frame files written while the next frame renders
        writer.write_camera_yaml(rig.K, np.zeros(4), (width, height), rig.rate_hz, rig.T_BS)
        imu_rng = streams["imu"] if options["imu_seed"] is None else np.random.default_rng(options["imu_seed"])
        _write_inertial(writer, traj, imu_noise, imu_rng, seconds)
        t_p = sample_times_ns(seconds, baro.rate_hz)
        depth_true = baro.sensor_depth(traj.state(_seconds(t_p)))
        writer.write_pressure(t_p, baro.pressure(depth_true, offset_pa, streams["pressure"]), baro.sensor_yaml())
        t_cam = sample_times_ns(seconds, rig.rate_hz)
        effects = _effects_of(seed, water_params, options)
        auto = None
        if options["auto_exposure"]:
            from marvo.sim.exposure import AutoExposure, jitter_stream

            auto = AutoExposure(options["exposure_tau"], rig.rate_hz, float(water_params.exposure),
                                  options["exposure_jitter"], jitter_stream(seed))
        exposures = []
        recorder = Recorder(options["compression"], options["quality"], width, height, rig.rate_hz)

        def camera_pose(t: float) -> np.ndarray:
            return body_to_world(traj.state(np.array([t])))[0] @ rig.T_BS

        for t_ns in progress_bar(t_cam, desc=f"rendering {out.name}", unit="frame", disable=not progress):
            t_s = float(_seconds(t_ns))
            view, exposure = expose_frame(auto, water_params, lambda w, **kw: render_view(
                scene, camera_pose(t_s), rig.K, width, height, w, rng=streams["image"], lamps=lamps, time_s=t_s,
                pose_at=camera_pose, **effects, **kw))
            if exposure is not None:
                exposures.append((int(t_ns), exposure))
            fields = {k: view[k] for k in ("beta", "B_inf", "range", "illumination", "backscatter") if k in view}
            for rgb, (t_rec, depth, recorded_fields) in recorder.push(view["rgb"], (int(t_ns), view["depth"], fields)):
                writer.add_frame(t_rec, rgb, depth, recorded_fields)
        for rgb, (t_rec, depth, recorded_fields) in recorder.close():
            writer.add_frame(t_rec, rgb, depth, recorded_fields)
    if auto is not None:
        _write_exposures(out, exposures)
    _write_dive_yaml(out, seconds, seed, water_params, trajectory, (width, height), rate, camera, traj, offset_pa,
                     scene, options, effects, exposures, recorder)
    return out


#: the per-frame exposure record of an auto-exposed dive, beside the frames
EXPOSURE_CSV = "mav0/cam0/exposure.csv"
EXPOSURE_CSV_HEADER = "#timestamp [ns],target_gain,set_gain,applied_gain,sensor_gain"


def expose_frame(camera, water, render):
    """One frame through the camera's exposure: ``render(water, sensor_gain=...)`` renders the view through a
    ``WaterParams``; with an ``AutoExposure`` ``camera`` the water takes the frame's applied gain (``W``, ``B_inf``
    and the lamps' gain scale with it, so the stored fields are those of the frame as recorded), the noise its
    analog gain, and the camera meters the result. Returns ``(view, FrameExposure or None)``."""
    if camera is None:
        return render(water), None
    from marvo.physics.water import with_gain

    exposure = camera.next_frame()
    view = render(with_gain(water, exposure.applied / float(water.exposure)), sensor_gain=exposure.sensor_gain)
    camera.meter(view["clean"], exposure.applied)
    return view, exposure


def _write_exposures(out: Path, exposures: list) -> None:
    rows = [f"{t},{e.target:.9g},{e.set:.9g},{e.applied:.9g},{e.sensor_gain:.9g}" for t, e in exposures]
    atomic_write_text(out / EXPOSURE_CSV, "\n".join([EXPOSURE_CSV_HEADER, *rows]) + "\n")


def _check_submerged(traj, seconds: float, seabed_depth: float) -> None:
    t = np.linspace(0.0, seconds, max(2, int(seconds) + 1))
    top = float(traj.state(t).p[:, 2].max())
    if top > -MIN_VEHICLE_DEPTH_M:
        raise MarvoError(f"--seabed-depth {seabed_depth:g}: the vehicle would rise to {-top:.1f} m depth, less than "
                         f"{MIN_VEHICLE_DEPTH_M} m; use a deeper seabed or a lower --altitude")


def _effects_of(seed: int, water, options: dict) -> dict:
    """``render_view``'s effect arguments for the dive's options: the sea state of the caustics, the snow,
    the shutter time (each drawn from its own stream of the seed)."""
    from marvo.sim.caustics import Caustics
    from marvo.sim.render import SUN_DIRECTION
    from marvo.sim.snow import MarineSnow

    effects = {"caustics": Caustics.draw(seed, water, SUN_DIRECTION) if options["caustics"] else None,
               "snow": MarineSnow.draw(seed, options["snow"]) if options["snow"] > 0 else None,
               "exposure_s": 1e-3 * options["exposure_ms"]}
    if options["forward_scatter"] > 0:  # absent when off: render_view's own default, the frames as before
        effects["forward_scatter"] = options["forward_scatter"]
    return effects


def exposed_water(drawn, daylight: float, scene: Seafloor, traj, rig: CameraRig, lamps: tuple = (),
                  auto_exposure: bool = False):
    """A drawn water as the dive's camera records it: the daylight on the seabed (``W``, and the veiling light it
    makes) scaled by ``daylight``, then metered as the dive meters (``_metered_water``)."""
    if daylight != 1.0:
        from dataclasses import replace

        drawn = replace(drawn, W=drawn.W * daylight, B_inf=drawn.B_inf * daylight)
    return _metered_water(drawn, scene, traj, rig, lamps, frame_meter=auto_exposure)


def _metered_water(water, scene: Seafloor, traj, rig: CameraRig, lamps: tuple = (), frame_meter: bool = False):
    """The water with the camera's exposure locked at the start of the dive: metered on the median
    range of the first frame (a camera that auto-exposes at the bottom, then holds it), so frames sit
    near middle grey whatever the altitude, and a brighter or darker stretch later shows as such.

    With lamps the camera meters the lit first frame itself: its mean linear RGB to middle grey, with
    the brightest 1 % of pixels kept under the highlight headroom (``sim.exposure.metered_gain``); so does a camera
    that auto-exposes (``frame_meter``), on its first frame as it will on every later one."""
    from marvo.physics.water import NOMINAL_RANGE_M, expose, with_gain
    from marvo.sim.exposure import metered_gain
    from marvo.sim.lights import light_rig
    from marvo.sim.render import OPEN_WATER_RANGE_M, cast_view

    T_WC = body_to_world(traj.state(np.array([0.0])))[0] @ rig.T_BS
    if lamps or frame_meter:
        v = render_view(scene, T_WC, rig.K, rig.width, rig.height, water, lamps=lamps or light_rig("pair", 0.0))
        t = np.exp(-v["beta"] * np.where(v["range"] > 0, v["range"], OPEN_WATER_RANGE_M)[..., None])
        linear = v["albedo"] * v["illumination"] * t + v["backscatter"]
        return with_gain(water, metered_gain(linear))
    ranges = cast_view(scene, T_WC, rig.K, rig.width, rig.height)["range"]
    seen = ranges[np.isfinite(ranges)]
    return expose(water, float(np.median(seen)) if seen.size else NOMINAL_RANGE_M)


def _write_inertial(writer, traj, noise: SimulatedImu, rng: np.random.Generator, seconds: float) -> None:
    t_imu = sample_times_ns(seconds, noise.rate_hz)
    imu = ImuSimulator(noise, rng)
    gyro, accel, gt = [], [], []
    for start in range(0, len(t_imu), _IMU_CHUNK):
        state = traj.state(_seconds(t_imu[start:start + _IMU_CHUNK]))
        m = imu.measure(state)
        gyro.append(m["gyro"])
        accel.append(m["accel"])
        gt.append(np.hstack([state.p, state.quaternion_wxyz, state.v, m["bg"], m["ba"]]))
    writer.write_imu(t_imu, np.vstack(gyro), np.vstack(accel), noise.sensor_yaml())
    gt = np.vstack(gt)
    writer.write_groundtruth(t_imu, gt[:, 0:3], gt[:, 3:7], gt[:, 7:10], gt[:, 10:13], gt[:, 13:16])


def _write_dive_yaml(out: Path, seconds, seed, water, trajectory, resolution, rate, camera, traj, offset_pa, scene,
                     options, effects=None, exposures=(), recorder=None) -> None:
    record = {
        "generator": "marvo synth dive",
        "arguments": {"seconds": seconds, "seed": int(seed), "water": water.type_name, "trajectory": trajectory,
                      "resolution": f"{resolution[0]}x{resolution[1]}", "rate": float(rate), "camera": camera,
                      **options},
        "first_timestamp_ns": T0_NS,
        "scene": {"seabed_depth_m": scene.seabed_depth_m, "tile_size_m": scene.tile_size_m,
                  "resolution_m": scene.resolution_m, "seabed": scene.seabed,
                  **({"site_xy_heading": [round(v, 4) for v in scene.site]} if scene.site is not None else {})},
        "trajectory": {"speed_m_s": traj.speed, "altitude_m": traj.altitude, "path_length_m": traj.length,
                       "rest_s": traj.rest_s, "ramp_s": traj.ramp_s},
        "water": {"type": water.type_name, "beta_D_coeffs": np.asarray(water.beta_D_coeffs).tolist(),
                  "beta_B": np.asarray(water.beta_B).tolist(), "B_inf": np.asarray(water.B_inf).tolist(),
                  "W": np.asarray(water.W).tolist(), "exposure": float(water.exposure)},
        "truth": {"pressure_offset_pa": offset_pa},
    }
    drawn = {}
    if effects and effects["caustics"] is not None:
        c = effects["caustics"]
        drawn["caustics"] = {"wavelengths_m": (2 * np.pi / np.linalg.norm(c.wavenumbers, axis=1)).round(4).tolist(),
                             "contrast_at_seabed_depth": float(c.contrast(scene.seabed_depth_m))}
    if effects and effects["snow"] is not None:
        drawn["snow"] = {"velocity_m_s": [round(float(v), 6) for v in effects["snow"].velocity]}
    if options.get("forward_scatter", 0) > 0:
        from marvo.sim.forward_scatter import THETA0_RAD

        drawn["forward_scatter"] = {"model": "Wells small-angle MTF, normalised (sim.forward_scatter)",
                                    "theta0_rad": THETA0_RAD, "scattering_coefficient": "strength x min_c beta_D,c(range)"}
    if exposures:
        applied = np.array([e.applied for _, e in exposures])
        drawn["auto_exposure"] = {"frames": EXPOSURE_CSV, "start_gain": float(exposures[0][1].set),
                                  "applied_gain_range": [float(applied.min()), float(applied.max())],
                                  "sensor_gain_max": float(max(e.sensor_gain for _, e in exposures))}
    recording = recorder.summary() if recorder is not None else None
    if recording is not None:
        drawn["recording"] = recording
    if drawn:
        record["effects"] = drawn
    atomic_write_text(out / "dive.yaml", yaml.safe_dump(record, sort_keys=False))
