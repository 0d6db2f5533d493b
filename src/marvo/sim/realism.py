"""How realistic the renders look, measured against real underwater photographs.

``contrast_table`` renders down-looking 320x240 views (fx = 240) at 3 m altitude over ten places of
``Seafloor(0)``, in air and through four draws of every Jerlov type, and measures the local contrast of
each beside that of the photographs; ``python -m marvo.commands.realism [PHOTO_GLOB]`` prints it (default
photos: the EUVP underwater set in ``../shared/data``).
Local contrast is the std of ``gray - GaussianBlur(gray, sigma 4 px)`` in 8-bit levels: the grain and
edges a matcher locks on to, independent of the overall brightness.
"""
from __future__ import annotations

import cv2
import numpy as np

from marvo.io.calibration import intrinsics_to_K
from marvo.io.progress import progress_bar
from marvo.physics.water import JERLOV_TYPES, sample_water, water_group
from marvo.sim.render import cast_view, shade_view, through_water
from marvo.sim.scene import Seafloor

WIDTH, HEIGHT, FOCAL, ALTITUDE_M = 320, 240, 240.0, 3.0


def local_contrast(rgb: np.ndarray, sigma_px: float = 4.0) -> float:
    """Std (8-bit levels) of the grey image minus its Gaussian blur: contrast at the few-pixel scale."""
    gray = cv2.cvtColor(np.asarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float64)
    return float((gray - cv2.GaussianBlur(gray, (0, 0), sigma_px)).std())


def down_views(scene: Seafloor, places, K: np.ndarray, width: int, height: int, altitude_m: float) -> list:
    """(geometry, in-air radiance) of straight-down views ``altitude_m`` above the ground at each (x, y)."""
    views = []
    for x, y in places:
        ground = float(scene.height_at(np.array([x]), np.array([y]))[0])
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # camera z down, x east, y south
        T[:3, 3] = [x, y, ground + altitude_m]
        geo = cast_view(scene, T, K, width, height)
        views.append((geo, shade_view(geo, K)))
    return views


def contrast_table(photos: list[str]) -> tuple[dict[str, list[float]], dict[str, float]]:
    """Local contrast of every frame by group (``in air``, each water group, ``real photos`` when any are
    given) and the largest per-channel frame mean per water group: down-looking views at ``ALTITUDE_M`` over
    ten places of ``Seafloor(0)``, through four draws of every Jerlov type."""
    K = intrinsics_to_K(FOCAL, FOCAL, WIDTH / 2, HEIGHT / 2)
    places = [(x, y) for x in np.linspace(-40, 40, 5) for y in (-20.0, 20.0)]
    views = down_views(Seafloor(0), places, K, WIDTH, HEIGHT, ALTITUDE_M)
    rows = {"in air": [local_contrast(through_water(g, r)["rgb"]) for g, r in views]}
    brightest = {}
    rng = np.random.default_rng(1)
    for name in progress_bar(JERLOV_TYPES, desc="water types", unit="type"):
        group = water_group(name)
        for k in range(4):
            water = sample_water(rng, name)
            for geo, radiance in views[k::4]:
                rgb = through_water(geo, radiance, water, rng)["rgb"]
                rows.setdefault(group, []).append(local_contrast(rgb))
                brightest[group] = max(brightest.get(group, 0.0), float(rgb.mean(axis=(0, 1)).max()))
    if photos:
        rows["real photos"] = [local_contrast(cv2.imread(f)[:, :, ::-1]) for f in photos]
    return rows, brightest


#: the lightings of the realism table: (label, ``synth_dive`` options). Daylight at the survey altitude the
#: trajectory draws (2.2-3 m down, 2.5-3.5 m forward); the vehicle's lamp pair at 1.5 m with the daylight of
#: 30 m depth (0.2 of the drawn ambient light) and marine snow, as a lit survey in murky water flies; each
#: for the down-looking camera and for the forward one, which sees the water column above the seabed
_LAMPS = {"lights": "pair", "altitude": 1.5, "daylight": 0.2, "snow": 100.0}
LIGHTINGS = (("daylight", {}), ("lamps at 1.5 m", _LAMPS),
             ("forward, daylight", {"camera": "forward"}), ("forward, lamps at 1.5 m", {"camera": "forward", **_LAMPS}))
SATURATED_LEVEL, DARK_LEVEL = 250, 10


def frame_statistics(rgb: np.ndarray) -> dict[str, float]:
    """Local contrast, the frame's median CIELAB a* and b* (OpenCV's 8-bit Lab, re-centred: 0 is neutral),
    the share of pixels with a channel at or above ``SATURATED_LEVEL`` and the share whose grey level is at
    or below ``DARK_LEVEL``."""
    rgb = np.asarray(rgb)
    lab = cv2.cvtColor(rgb, cv2.COLOR_RGB2LAB).reshape(-1, 3).astype(np.float64)
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    return {"contrast": local_contrast(rgb), "a": float(np.median(lab[:, 1]) - 128.0),
            "b": float(np.median(lab[:, 2]) - 128.0), "saturated": float((rgb >= SATURATED_LEVEL).any(axis=2).mean()),
            "dark": float((gray <= DARK_LEVEL).mean())}


def lighting_table(out_dir, photos: list[str], waters=JERLOV_TYPES, seeds=(0, 1, 2, 3), seconds: float = 2.0,
                   rate: float = 2.5, lightings=LIGHTINGS) -> dict[str, list[dict[str, float]]]:
    """``frame_statistics`` of every frame of short 320x240 dives (``synth_dive``, every effect the lighting
    names, the mixed seabed) per water group and lighting (``lightings``: ``LIGHTINGS``' form), and of the
    ``photos``: ``{label: [stats, ...]}``. The dives go to ``out_dir`` (each one is regenerated)."""
    import re
    from pathlib import Path

    from marvo.sim.dive import synth_dive

    out_dir = Path(out_dir)
    rows: dict[str, list[dict[str, float]]] = {}
    jobs = [(w, label, opts, s) for label, opts in lightings for w in waters for s in seeds]
    for water, label, opts, seed in progress_bar(jobs, desc="realism dives", unit="dive"):
        d = out_dir / f"{water}-{re.sub(r'[^a-z0-9]+', '-', label)}-{seed}"
        synth_dive(d, seconds=seconds, seed=seed, water=water, resolution=(320, 240), rate=rate, progress=False,
                   overwrite=True, **opts)
        for f in sorted((d / "mav0" / "cam0" / "data").glob("*.png")):
            rgb = cv2.cvtColor(cv2.imread(str(f)), cv2.COLOR_BGR2RGB)
            rows.setdefault(f"{water_group(water)}, {label}", []).append(frame_statistics(rgb))
    if photos:
        rows["real photos"] = [frame_statistics(cv2.imread(f)[:, :, ::-1].copy()) for f in photos]
    return rows


def lighting_lines(rows: dict[str, list[dict[str, float]]]) -> list[str]:
    """The markdown table of ``lighting_table``: p10 / p50 / p90 of the local contrast, the p50 of a* and b*,
    the mean saturated and dark shares, and whether the p50 contrast lies inside the photos' p10-p90."""
    real = [r["contrast"] for r in rows.get("real photos", [])]
    lo, hi = (np.percentile(real, [10, 90]) if real else (np.nan, np.nan))
    lines = ["| frames | local contrast p10 / p50 / p90 | a* p50 | b* p50 | saturated | dark | p50 within the photos' p10-p90 |",
             "|---|---|---|---|---|---|---|"]
    for label, stats in rows.items():
        c = np.percentile([r["contrast"] for r in stats], [10, 50, 90])
        inside = "-" if label == "real photos" or not real else ("yes" if lo <= c[1] <= hi else "no")
        lines.append(f"| {label} ({len(stats)}) | {c[0]:.1f} / {c[1]:.1f} / {c[2]:.1f} | "
                     f"{np.median([r['a'] for r in stats]):+.1f} | {np.median([r['b'] for r in stats]):+.1f} | "
                     f"{100 * np.mean([r['saturated'] for r in stats]):.2f} % | "
                     f"{100 * np.mean([r['dark'] for r in stats]):.2f} % | {inside} |")
    return lines


def direct_share(seq_dir, every: int = 10, channel: int = 1) -> dict[str, float]:
    """How much of a generated dive's recorded signal is the seabed's direct signal, from its stored fields:
    per frame (every ``every``-th), the median over seabed pixels of ``(I - backscatter) / I`` in ``channel``
    (green by default), with ``I`` the recorded frame decoded to linear light (noise and compression in it)
    and the backscatter ``B_inf (1 - exp(-beta_B range))`` (``beta_B`` from ``dive.yaml``), or the stored
    ``backscatter`` field of a lit dive. Returns the median and the 10th / 90th percentile over the frames."""
    from pathlib import Path

    import yaml

    from marvo.errors import MarvoError
    from marvo.io.sequence import Sequence
    from marvo.physics.sensor import srgb_to_linear

    seq_dir = Path(seq_dir)
    if not (seq_dir / "dive.yaml").is_file():
        raise MarvoError(f"{seq_dir / 'dive.yaml'}: not found; pass a dive written by `marvo synth dive`")
    beta_B = np.asarray(yaml.safe_load((seq_dir / "dive.yaml").read_text())["water"]["beta_B"], np.float64)
    seq = Sequence.open(seq_dir)
    shares = []
    for i in range(0, len(seq), every):
        f = seq.water(i)
        linear = srgb_to_linear(seq.image(i, "rgb").astype(np.float64) / 255.0)
        hit = f["range"] > 0
        if "backscatter" in f:
            back = np.asarray(f["backscatter"], np.float64)
        else:
            back = np.asarray(f["B_inf"], np.float64) * (1.0 - np.exp(-beta_B * np.asarray(f["range"], np.float64)[..., None]))
        i_c, b_c = linear[..., channel][hit], back[..., channel][hit]
        ok = i_c > 0
        if ok.any():
            shares.append(float(np.median(np.clip((i_c[ok] - b_c[ok]) / i_c[ok], 0.0, 1.0))))
    seq.close()
    if not shares:
        raise MarvoError(f"{seq_dir}: no frame sees the seabed; the direct signal is nowhere")
    p10, p50, p90 = np.percentile(shares, [10, 50, 90])
    return {"frames": len(shares), "median": float(p50), "p10": float(p10), "p90": float(p90)}
