"""``marvo bench synth``: rendering speed of the dive simulator, for BENCHMARKS.md (## Simulator).

Frames are rendered along a survey trajectory, one after another as a dive does (so the ground tiles
are baked once and then reused), after one warm-up frame. Reports wall-clock frames/s, CPU seconds per
frame (robust to other jobs on a shared machine), the geometry-only share, and peak RSS.
"""
from __future__ import annotations

import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from marvo.io.progress import progress_bar
from marvo.sim.camera import CameraRig
from marvo.sim.dive import body_to_world, single_torch_thread, synth_dive
from marvo.sim.render import cast_view, render_view, shade_view, through_water
from marvo.sim.scene import Seafloor
from marvo.sim.trajectory import make_trajectory

SECTION = "## Simulator"


def measure_render(width: int, height: int, frames: int, camera: str = "down", seed: int = 0,
                   lights: str = "none") -> dict:
    """Render ``frames`` consecutive 10 Hz frames of a survey at ``width x height``; timings per frame,
    whole and by stage (geometry = ray casting, shading = albedo and light, water = model + noise + sRGB).
    With ``lights`` (the lamp rig of ``sim.lights.light_rig``, 20 W each) the survey flies at 1.5 m and each
    frame is one ``render_view`` call (lamps, their haze and the lit fields), timed whole (no stages)."""
    from marvo.physics.water import sample_water
    from marvo.sim.lights import light_rig

    scene = Seafloor(seed)
    lamps = light_rig(lights, 20.0)
    traj = make_trajectory("survey", scene, 10.0 + frames / 10.0, seed, camera, 1.5 if lamps else None)
    rig = CameraRig(camera, width, height, 10.0)
    water = sample_water(np.random.default_rng(seed), "3C")
    noise = np.random.default_rng(seed + 1)
    poses = body_to_world(traj.state(5.0 + np.arange(frames + 1) / 10.0)) @ rig.T_BS
    render_view(scene, poses[0], rig.K, width, height, water, rng=noise, lamps=lamps)  # warm-up: bakes the ground
    stages = {"geometry": 0.0, "shading": 0.0, "water": 0.0}
    wall, cpu = time.perf_counter(), time.process_time()
    for T in progress_bar(poses[1:], desc=f"bench {width}x{height} {camera}", unit="frame", leave=False):
        if lamps:
            render_view(scene, T, rig.K, width, height, water, rng=noise, lamps=lamps)
            continue
        t0 = time.perf_counter()
        geo = cast_view(scene, T, rig.K, width, height)
        t1 = time.perf_counter()
        radiance = shade_view(geo, rig.K)
        t2 = time.perf_counter()
        through_water(geo, radiance, water, noise)
        t3 = time.perf_counter()
        for name, dt in zip(stages, (t1 - t0, t2 - t1, t3 - t2)):
            stages[name] += dt
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    return {"resolution": f"{width}x{height}", "camera": camera if not lamps else f"{camera}, lamps {lights} at 1.5 m",
            "frames": frames, "fps": frames / wall, "ms_per_frame": 1e3 * wall / frames,
            "cpu_ms_per_frame": 1e3 * cpu / frames,
            **{f"{k}_ms_per_frame": None if lamps else 1e3 * v / frames for k, v in stages.items()}}


def measure_dive(seconds: float, resolution: tuple[int, int], lights: str = "none") -> dict:
    """Write a whole dive (render + PNG + water npz + sensors) into a temporary folder; with ``lights`` the
    lamp rig at 20 W each and 1.5 m altitude, as ``measure_render``."""
    lit = {} if lights == "none" else {"lights": lights, "lamp_power": 20.0, "altitude": 1.5}
    with tempfile.TemporaryDirectory() as tmp:
        wall = time.perf_counter()
        synth_dive(Path(tmp) / "dive", seconds=seconds, seed=0, resolution=resolution, progress=False, **lit)
        wall = time.perf_counter() - wall
    frames = int(seconds * 10) + 1
    return {"resolution": f"{resolution[0]}x{resolution[1]}", "seconds": seconds, "frames": frames,
            "lights": "none" if not lit else f"{lights} at 1.5 m", "wall_s": wall, "fps": frames / wall}


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def render_section(results: dict, command: str) -> str:
    """The BENCHMARKS.md section text for ``results``."""
    lines = [SECTION, "",
             f"Dive simulator speed, measured {results['when']} with load average {results['load']:.1f} on the "
             f"{os.cpu_count()} cores (above 0, other work shared them: an idle machine is faster). "
             "RGB + depth + water fields per frame, numpy ray casting (coarse-to-fine) and the physics "
             "room's water model on one torch thread:", "", "```", command, "```", "",
             "| resolution | camera | frames | frames/s (wall) | ms/frame (wall) | CPU ms/frame | "
             "geometry / shading / water ms (wall) |",
             "|---|---|---|---|---|---|---|"]
    for r in results["render"]:
        lines.append(f"| {r['resolution']} | {r['camera']} | {r['frames']} | {r['fps']:.2f} | {r['ms_per_frame']:.0f} | "
                     f"{r['cpu_ms_per_frame']:.0f} | {_stages(r)} |")
    for d in results.get("dives") or []:
        lamps = "" if d["lights"] == "none" else f", lamps {d['lights']}"
        lines += ["", f"Whole dive written to disk (`synth_dive`, {d['resolution']}{lamps}, {d['seconds']:g} s, "
                      f"{d['frames']} frames incl. PNG and water npz): {d['wall_s']:.1f} s wall, {d['fps']:.2f} frames/s."]
    lines += ["", f"Peak RSS of the benchmark process: {results['peak_rss_mb']:.0f} MB.", ""]
    return "\n".join(lines)


def _stages(r: dict) -> str:
    if r["geometry_ms_per_frame"] is None:
        return "- (one render_view call)"
    return f"{r['geometry_ms_per_frame']:.0f} / {r['shading_ms_per_frame']:.0f} / {r['water_ms_per_frame']:.0f}"


def run_bench(quick: bool = False, sizes: tuple[tuple[int, int], ...] = ((640, 480), (320, 240))) -> dict:
    """Every measurement of the section (the ``--json`` content): rendering at each size (and the forward
    camera and the lamp pair at the first), the whole dive and the peak RSS; ``quick`` renders 5 frames per
    size and skips the forward camera, the lamps and the whole-dive run."""
    frames = 5 if quick else 30
    with single_torch_thread():
        render = [measure_render(w, h, frames) for w, h in sizes]
        if not quick:
            render.append(measure_render(*sizes[0], frames, camera="forward"))
            render.append(measure_render(*sizes[0], frames, lights="pair"))
    results = {"when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "load": os.getloadavg()[0],
               "render": render,
               "dives": [] if quick else [measure_dive(6.0, sizes[0]), measure_dive(6.0, sizes[0], lights="pair")]}
    results["peak_rss_mb"] = peak_rss_mb()
    return results


def summary_lines(results: dict) -> list[str]:
    """What ``marvo bench synth`` prints: one line per rendering row, the whole dive, memory and load."""
    lines = [f"{r['resolution']} {r['camera']}: {r['fps']:.2f} frames/s ({r['ms_per_frame']:.0f} ms wall, "
             f"{r['cpu_ms_per_frame']:.0f} ms CPU; geometry / shading / water {_stages(r)} ms)" for r in results["render"]]
    for d in results["dives"]:
        lines.append(f"whole dive {d['resolution']}, lamps {d['lights']}: {d['fps']:.2f} frames/s")
    lines.append(f"peak RSS {results['peak_rss_mb']:.0f} MB, load average {results['load']:.1f}")
    return lines


def blur_approximation_error(width: int = 640, height: int = 480, exposure_ms: float = 20.0, seed: int = 0,
                             t: float = 10.0, subframes: int = 16) -> dict:
    """The dive's motion blur (``motion_blur.reprojection_blur``) against the exact mean of ``subframes``
    renders over the exposure, on the frame at ``t`` s of a lit 3C survey 5 m deep (seed ``seed``, the pair
    at daylight 0.3): mean absolute differences in 8-bit sRGB levels, the blur's length, and the time each
    takes (the exact one renders ``subframes`` views)."""
    from marvo.physics.sensor import linear_to_srgb
    from marvo.physics.water import sample_water
    from marvo.sim.dive import exposed_water
    from marvo.sim.lights import light_rig
    from marvo.sim.motion_blur import blur_length_px, exposure_average

    scene = Seafloor(seed, seabed_depth_m=5.0)
    rig = CameraRig("down", width, height, 10.0)
    traj = make_trajectory("survey", scene, t + 1.0, seed, "down")
    lamps = light_rig("pair", 20.0)
    water = exposed_water(sample_water(np.random.default_rng(seed), "3C", nominal_range_m=None), 0.3, scene, traj,
                          rig, lamps)

    def pose(s: float) -> np.ndarray:
        return body_to_world(traj.state(np.array([s])))[0] @ rig.T_BS

    e = 1e-3 * exposure_ms
    with single_torch_thread():
        sharp = render_view(scene, pose(t), rig.K, width, height, water, lamps=lamps)
        wall = time.perf_counter()
        approx = render_view(scene, pose(t), rig.K, width, height, water, lamps=lamps, exposure_s=e, pose_at=pose,
                             time_s=t)["clean"]
        approx_s = time.perf_counter() - wall
        wall = time.perf_counter()
        exact = exposure_average(lambda dt: render_view(scene, pose(t + dt), rig.K, width, height, water,
                                                        lamps=lamps)["clean"], e, subframes)
        exact_s = time.perf_counter() - wall
    levels = {k: 255.0 * linear_to_srgb(np.clip(v, 0, 1)) for k, v in
              (("sharp", sharp["clean"]), ("approx", approx), ("exact", exact))}
    inner = (slice(8, -8), slice(8, -8))
    length = blur_length_px(sharp["depth"], rig.K, pose(t), pose(t - e / 2), pose(t + e / 2))
    return {"blur_px_median": float(np.median(length)), "blur_px_max": float(length.max()),
            "exact_vs_sharp_levels": float(np.abs(levels["exact"] - levels["sharp"])[inner].mean()),
            "approx_vs_exact_levels": float(np.abs(levels["approx"] - levels["exact"])[inner].mean()),
            "approx_vs_sharp_levels": float(np.abs(levels["approx"] - levels["sharp"])[inner].mean()),
            "approx_s": approx_s, "exact_s": exact_s}


def forward_scatter_figures(width: int = 320, height: int = 240, seed: int = 0, altitudes=(1.5, 3.0),
                            waters=("3C", "7C", "9C"), strengths=(0.5, 1.0)) -> list[dict]:
    """What ``--forward-scatter`` does to down-looking views over ``Seafloor(seed)`` (ten places, the water drawn
    from ``seed`` and metered at the view's median range, daylight only, noise-free): per water, altitude and
    strength the median scattering depth ``L`` over the hit pixels, the share that stays sharp ``e^-L``, and the
    median local contrast (``realism.local_contrast``, 8-bit levels) without and with the blur; and the time the
    blur adds to one frame (``render_view`` with and without it, same view)."""
    from marvo.physics.water import expose, sample_water
    from marvo.sim.forward_scatter import scattering_depth
    from marvo.sim.pairs import look_pose
    from marvo.sim.realism import local_contrast

    scene = Seafloor(seed)
    rig = CameraRig("down", width, height, 10.0)
    places = np.random.default_rng(seed).uniform(-40, 40, (10, 2))
    rows = []
    with single_torch_thread():
        for kind in waters:
            drawn = sample_water(np.random.default_rng(seed), kind, nominal_range_m=None)
            for altitude in altitudes:
                poses = [look_pose(np.array([x, y, float(scene.height_at(x, y)) + altitude]), 0.4, np.pi / 2 - 0.05)
                         for x, y in places]
                base = [render_view(scene, T, rig.K, width, height, expose(drawn, 1.1 * altitude)) for T in poses]
                for strength in strengths:
                    cost, contrast, L_med = [], [], []
                    for T, view in zip(poses, base):
                        water = expose(drawn, 1.1 * altitude)
                        t0 = time.perf_counter()
                        blurred = render_view(scene, T, rig.K, width, height, water, forward_scatter=strength)
                        cost.append(time.perf_counter() - t0)
                        hit = view["range"] > 0
                        L_med.append(float(np.median(scattering_depth(view["range"], view["beta"], strength)[hit])))
                        contrast.append((local_contrast(view["rgb"]), local_contrast(blurred["rgb"])))
                    contrast = np.array(contrast)
                    rows.append({"water": kind, "altitude_m": altitude, "strength": strength,
                                 "L_median": float(np.median(L_med)), "sharp_share": float(np.exp(-np.median(L_med))),
                                 "contrast_without": float(np.median(contrast[:, 0])),
                                 "contrast_with": float(np.median(contrast[:, 1])),
                                 "render_s_with": float(np.median(cost))})
    return rows


def auto_exposure_figures(out_dir, seconds: float = 20.0, seed: int = 0, resolution=(320, 240), **dive) -> dict:
    """A dive rendered twice, exposure locked and ``--auto-exposure`` (defaults), into ``out_dir``: the spread of
    the frames' mean grey level (8-bit) in each, and the auto-exposed camera's gains from its exposure.csv."""
    import cv2

    from marvo.sim.dive import EXPOSURE_CSV

    out_dir = Path(out_dir)
    result = {}
    for name, auto in (("locked", False), ("auto", True)):
        seq = synth_dive(out_dir / name, seconds=seconds, seed=seed, resolution=resolution, progress=False,
                         overwrite=True, auto_exposure=auto, **dive)
        means = np.array([cv2.imread(str(p), cv2.IMREAD_GRAYSCALE).mean()
                          for p in sorted((seq / "mav0" / "cam0" / "data").glob("*.png"))])
        result[name] = {"grey_mean": float(means.mean()), "grey_std": float(means.std()),
                        "grey_min": float(means.min()), "grey_max": float(means.max())}
        if auto:
            rows = np.loadtxt(seq / EXPOSURE_CSV, delimiter=",", comments="#")
            result[name].update({"applied_gain_min": float(rows[:, 3].min()), "applied_gain_max": float(rows[:, 3].max()),
                                 "sensor_gain_max": float(rows[:, 4].max()),
                                 "jitter_rms": float(np.log(rows[:, 3] / rows[:, 2]).std())})
    return result


def forward_scatter_inversion(width: int = 320, height: int = 240, waters=("3C", "7C"), strengths=(0.5, 1.0)) -> list:
    """What the stored fields' inversion ``(I - backscatter) exp(beta range) / illumination`` undoes with forward
    scattering: a lit down view (the pair at power 20, daylight 0.1, each water drawn from seed 3 at gain 1) 1.2 m
    above ``Seafloor(5)`` at (10, 5), noise-free, green channel: the median error of its 16x16 block means against
    the albedo's, and its fine contrast (std of the image minus a 2 px Gaussian blur) over the albedo's, beside
    the sharp share ``e^-L`` of the median pixel."""
    import cv2
    from dataclasses import replace

    from marvo.physics.water import sample_water, with_gain
    from marvo.sim.forward_scatter import scattering_depth
    from marvo.sim.lights import light_rig
    from marvo.sim.pairs import look_pose

    K = CameraRig("down", width, height, 10.0).K
    scene = Seafloor(5)
    T = look_pose(np.array([10.0, 5.0, float(scene.height_at(10.0, 5.0)) + 1.2]), 0.4, np.pi / 2 - 0.05)

    def blocks(a):
        return a[:height // 16 * 16, :width // 16 * 16].reshape(height // 16, 16, width // 16, 16).mean((1, 3))

    def fine(a):
        return float((a - cv2.GaussianBlur(a, (0, 0), 2.0))[8:-8, 8:-8].std())

    rows = []
    with single_torch_thread():
        for kind in waters:
            w = sample_water(np.random.default_rng(3), kind, nominal_range_m=None)
            w = with_gain(replace(w, W=w.W * 0.1, B_inf=w.B_inf * 0.1), 1.0)
            for strength in strengths:
                v = render_view(scene, T, K, width, height, w, lamps=light_rig("pair", 20.0), forward_scatter=strength)
                lit = v["illumination"] * np.exp(-v["beta"] * v["range"][..., None])
                recovered = ((v["clean"] - v["backscatter"]) / np.where(lit > 0, lit, 1.0))[..., 1]
                albedo = v["albedo"][..., 1]
                L = float(np.median(scattering_depth(v["range"], v["beta"], strength)[v["range"] > 0]))
                rows.append({"water": kind, "strength": strength, "L_median": L, "sharp_share": float(np.exp(-L)),
                             "block_mean_error": float(np.median(np.abs(blocks(recovered) / blocks(albedo) - 1))),
                             "fine_contrast_ratio": fine(recovered) / fine(albedo)})
    return rows


def seabed_figures(out_dir, seed: int = 5, seconds: float = 4.1, water: str = "3C", resolution=(320, 240),
                   rate: float = 5.0) -> dict:
    """A short dive over every named seabed (``scene.SEABEDS``) into ``out_dir/NAME``, the p50 local contrast
    of its frames (``sim.realism.local_contrast``), and ``out_dir/seabeds.png``: each dive's last frame,
    labelled, four to a row (docs/simulator.md, "Named seabeds")."""
    import cv2

    from marvo.sim.realism import local_contrast
    from marvo.sim.scene import SEABEDS

    out_dir = Path(out_dir)
    tiles, contrast = [], {}
    for name in SEABEDS:
        d = out_dir / name
        synth_dive(d, seconds=seconds, seed=seed, water=water, resolution=resolution, rate=rate, progress=False,
                   seabed=name, overwrite=True)
        frames = [cv2.imread(str(f)) for f in sorted((d / "mav0" / "cam0" / "data").glob("*.png"))]
        contrast[name] = float(np.median([local_contrast(cv2.cvtColor(f, cv2.COLOR_BGR2RGB)) for f in frames]))
        img = frames[-1].copy()
        cv2.putText(img, name, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (255, 255, 255), 2, cv2.LINE_AA)
        tiles.append(img)
    rows = [np.hstack(tiles[k:k + 4]) for k in range(0, len(tiles), 4)]
    cv2.imwrite(str(out_dir / "seabeds.png"), np.vstack(rows))
    return contrast
