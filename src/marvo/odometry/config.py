"""One configuration for the odometry: a tree of the rooms' own dataclasses, read from YAML.

``OdometryConfig()`` holds today's defaults. ``marvo run --config FILE.yaml`` overrides any subset, and
``marvo config show`` prints the whole tree as YAML with each field's comment from the code. Every run
records the configuration it ran in ``summary.json``.
"""
from __future__ import annotations

import dataclasses
import inspect
import io
import re
import tokenize
import types
import typing
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from marvo.errors import MarvoError
from marvo.odometry.frontend import FrontendConfig
from marvo.odometry.keyframes import ConstraintConfig
from marvo.odometry.loop_closure import CANDIDATE_RANKS, LoopConfig
from marvo.odometry.pose_graph import PoseGraphConfig
from marvo.odometry.sensors import DepthConfig
from marvo.odometry.smoother import SmootherConfig


@dataclass
class LearnedFrontendConfig:
    """How a learned (detector-free) matcher runs in the front end (docs/odometry.md)."""

    max_skipped_frames: int = 3  # frames left unmatched in a row while no keyframe is due (the IMU carries them)
    # in turbid water most learned tracks are degraded (15-59 inliers): a keyframe at each and no skipping after
    # one matched 450 of 601 frames of the 60 s 9C survey (real-time factor 0.30; 224 and 0.58 without)
    kf_when_degraded: bool = False
    skip_after_degraded: bool = True  # frames may be skipped after a degraded track (never after a lost one)
    max_matches: int = 400  # coarse matches refined by the fine stage per pair, the most confident per region
    # how a frame and its keyframe are encoded: "anchored" normalises each frame with its keyframe's batch
    # statistics (one backbone pass a frame), "pair" encodes the two together (the pair's statistics, as in
    # training: two passes a frame). On six tracked dives anchored changed SE(3) ATE by -0.28 to +0.07 points and
    # raised the real-time factor by 10-38 % (docs/odometry.md, "One backbone pass a frame"). Each image
    # normalised with its own statistics put loop directions 10-25 deg off (docs/odometry.md)
    encoding: str = "anchored"
    # a frame that becomes the keyframe keeps the encoding it had (with its keyframe's statistics) this many
    # times in a row, then the keyframe is encoded on its own and its statistics are taken: 4 saves 4 of 5
    # keyframe passes (7C survey 0.129 -> 0.125 %); statistics never renewed gave 1.23 %
    anchor_reuse: int = 4
    weights: str = ""  # a weights file (marvo train matcher's export) instead of the shipped ones; empty: shipped
    # the floor of a scale ratio's sigma (frontend.min_ratio_sigma for classical matchers): the learned matches'
    # ratios were right to 0.0026 (MAD against the truth) on the 60 s 3C survey, where ORB's were right to 0.0076,
    # so the classical floor of 0.01 left the IMU free to bend the speed (docs/odometry.md, "Scale ratios")
    min_ratio_sigma: float = 0.003
    # ... held by pairs whose mean adaptive variance scale is at most this, and grown in proportion above it
    # (frontend.ratio_sigma_reference_variance for classical matchers): a learned ratio's error grows with its
    # pairs' variance scales (fewer, weaker matches), not with its points' spread. On five bench dives the
    # ratios' median error was 0.0015 at variance scale 0.25 and 0.096 near 6, where the spread gave the 60 s
    # 9C survey sigmas 2.4x too small (SE(3) ATE 6.14 -> 2.92 %; docs/odometry.md, "Scale ratios between weak
    # pairs"); 0 keeps the floor fixed
    ratio_sigma_reference_variance: float = 0.25


@dataclass
class OdometryConfig:
    """Every tunable of ``marvo run``, by room."""

    matcher: str = ""  # front end: orb, sift, marvo, marvo-nophys, loftr...; empty: the odometry's default
    imu: bool = True  # fuse the IMU when the sequence has one
    pressure: bool = True  # fuse the pressure depth when the sequence has it
    pgo: bool = True  # loop closures and pose-graph optimisation at the end
    vision: bool = True  # match the frames; false: IMU, pressure and the vehicle model only (what the images add is measured against it)
    frontend: FrontendConfig = field(default_factory=FrontendConfig)
    learned: LearnedFrontendConfig = field(default_factory=LearnedFrontendConfig)
    constraints: ConstraintConfig = field(default_factory=ConstraintConfig)
    smoother: SmootherConfig = field(default_factory=SmootherConfig)
    depth: DepthConfig = field(default_factory=DepthConfig)
    loops: LoopConfig = field(default_factory=LoopConfig)
    pose_graph: PoseGraphConfig = field(default_factory=PoseGraphConfig)


def _plain(value):
    """A setting's value as a plain YAML/JSON type: tuples become lists, numpy scalars Python numbers."""
    if isinstance(value, tuple):
        return list(value)
    return value.item() if hasattr(value, "item") else value


def config_to_dict(cfg) -> dict[str, Any]:
    """The config as plain YAML/JSON types (tuples become lists)."""
    out = {}
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        out[f.name] = config_to_dict(value) if dataclasses.is_dataclass(value) else _plain(value)
    return out


def _coerce(value, hint, where: str):
    """``value`` as the field's type ``hint``, or a one-line error."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(value, inner[0], where)
    if origin is tuple:
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise MarvoError(f"{where} is {value!r}; write a list of {len(args)} values")
        return tuple(_coerce(v, a, where) for v, a in zip(value, args))
    if hint is bool:
        if not isinstance(value, bool):
            raise MarvoError(f"{where} is {value!r}; write true or false")
        return value
    if hint is float and isinstance(value, str):
        # YAML 1.1 reads 1e-3 (no dot) and 1.0e9 (no sign) as strings
        try:
            value = float(value)
        except ValueError:
            pass
    if hint in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (hint is int and value != int(value)):
            raise MarvoError(f"{where} is {value!r}; write {'an integer' if hint is int else 'a number'}")
        return hint(value)
    if hint is str:
        if not isinstance(value, str):
            raise MarvoError(f"{where} is {value!r}; write a string")
        return value
    return value


def config_from_dict(data: dict, source: str = "config", base=None):
    """An ``OdometryConfig`` (or ``base``'s type) with ``data`` overriding ``base`` (default: the defaults).

    Unknown keys and wrong types are one-line errors naming ``source`` and the key."""
    base = base if base is not None else OdometryConfig()
    if data is None:
        return base
    if not isinstance(data, dict):
        raise MarvoError(f"{source}: expected a mapping of settings, got {type(data).__name__}; see marvo config show")
    hints = typing.get_type_hints(type(base))
    names = {f.name for f in dataclasses.fields(base)}
    changes = {}
    for key, value in data.items():
        where = f"{source}: '{key}'"
        if key not in names:
            raise MarvoError(f"{where} is not a setting of {type(base).__name__}; known: {', '.join(sorted(names))} "
                             "(marvo config show lists them all)")
        current = getattr(base, key)
        if dataclasses.is_dataclass(current):
            changes[key] = config_from_dict(value, f"{source}: {key}", current)
        else:
            changes[key] = _coerce(value, hints[key], where)
    return dataclasses.replace(base, **changes)


def read_config(path) -> OdometryConfig:
    """``OdometryConfig`` from a YAML file holding any subset of ``marvo config show``'s tree."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise MarvoError(f"{path}: config file not found; write one with marvo config show > {path.name}")
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        raise MarvoError(f"{path}: not valid YAML{f' (line {mark.line + 1})' if mark else ''}; fix the file")
    cfg = config_from_dict(data, str(path))
    validate_config(cfg, str(path))
    return cfg


def validate_config(cfg: OdometryConfig, source: str = "config") -> None:
    """Refuse settings that cannot work (a one-line error naming the setting)."""
    checks = [
        (cfg.frontend.min_inliers >= 5, "frontend.min_inliers must be at least 5 (two-view models need them)"),
        (cfg.frontend.ransac_px > 0, "frontend.ransac_px must be positive"),
        (0 < cfg.frontend.kf_min_interval_s <= cfg.frontend.kf_max_interval_s,
         "frontend.kf_min_interval_s must be positive and at most kf_max_interval_s"),
        (cfg.smoother.lag_s > 0, "smoother.lag_s must be positive"),
        (min(cfg.smoother.prior_rot_sigma, cfg.smoother.prior_accel_bias_sigma, cfg.smoother.prior_gyro_bias_sigma,
             cfg.smoother.min_still_gyro_bias_sigma, cfg.smoother.prior_gyro_bias_sigma_moving) > 0,
         "smoother.prior_rot_sigma, prior_accel_bias_sigma, prior_gyro_bias_sigma, prior_gyro_bias_sigma_moving and "
         "min_still_gyro_bias_sigma must be positive (a noise-free still window would otherwise hold its bias exactly)"),
        (cfg.loops.radius_m >= 0 and cfg.loops.max_candidates >= 0, "loops.radius_m and max_candidates must be >= 0"),
        (cfg.loops.rotation in ("yaw", "estimate", "measured"), "loops.rotation is 'yaw', 'estimate' or 'measured'"),
        (cfg.loops.candidate_rank in CANDIDATE_RANKS, "loops.candidate_rank is 'appearance' or 'overlap'"),
        (cfg.loops.max_revisit_candidates >= 0 and 0 < cfg.loops.revisit_overlap <= 1,
         "loops.max_revisit_candidates must be >= 0 and revisit_overlap a share of the view, over 0 and at most 1"),
        (cfg.loops.max_structure_ratio >= 1.0, "loops.max_structure_ratio must be at least 1 (a factor either way)"),
        (cfg.learned.max_skipped_frames >= 0 and cfg.learned.max_matches > 0,
         "learned.max_skipped_frames must be >= 0 and max_matches positive"),
        (cfg.learned.encoding in ("pair", "anchored"), "learned.encoding is 'pair' or 'anchored'"),
        (cfg.learned.anchor_reuse >= 0, "learned.anchor_reuse must be >= 0"),
        (cfg.frontend.min_ratio_sigma > 0 and cfg.learned.min_ratio_sigma > 0,
         "frontend.min_ratio_sigma and learned.min_ratio_sigma must be positive"),
        (cfg.vision or cfg.imu, "vision: false needs the IMU (imu: true): without both nothing measures the motion"),
        (all(v > 0 for v in cfg.smoother.body_velocity_sigma) or not any(cfg.smoother.body_velocity_sigma),
         "smoother.body_velocity_sigma must be three positive numbers, or zeros for no vehicle model"),
        (cfg.frontend.ratio_sigma_reference_variance >= 0.0 and cfg.learned.ratio_sigma_reference_variance >= 0.0,
         "frontend.ratio_sigma_reference_variance and learned.ratio_sigma_reference_variance must be at least 0 "
         "(0 keeps the ratio sigma's floor fixed)"),
        (cfg.frontend.ratio_fallback_factor >= 1.0,
         "frontend.ratio_fallback_factor must be at least 1 (1 turns the wider radius off)"),
        (cfg.depth.window_s > 0, "depth.window_s must be positive"),
        (0 < cfg.constraints.variance_scale_min <= cfg.constraints.variance_scale_max,
         "constraints.variance_scale_min must be positive and at most variance_scale_max"),
    ]
    for ok, message in checks:
        if not ok:
            raise MarvoError(f"{source}: {message}")


@lru_cache(maxsize=None)
def _field_comments(cls) -> dict[str, str]:
    """Each field's comment in the class's source: the comment lines above it and the one after it."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    comments: dict[str, str] = {}
    pending: list[str] = []
    lines = source.splitlines()
    inline = {tok.start[0]: tok.string.lstrip("# ").strip()
              for tok in tokenize.generate_tokens(io.StringIO(source).readline) if tok.type == tokenize.COMMENT}
    for n, line in enumerate(lines, start=1):
        stripped = line.strip()
        if stripped.startswith("#"):
            pending.append(stripped.lstrip("# ").strip())
            continue
        m = re.match(r"\s+(\w+)\s*:", line)
        if m and "=" in line:
            text = pending + ([inline[n]] if n in inline else [])
            comments[m.group(1)] = " ".join(t for t in text if t)
        pending = []
    return comments


def config_yaml(cfg=None, indent: int = 0) -> str:
    """The config as commented YAML (``marvo config show``): every field, its value and its comment."""
    import yaml

    cfg = cfg if cfg is not None else OdometryConfig()
    comments = _field_comments(type(cfg))
    pad = "  " * indent
    out = []
    if indent == 0:
        out.append("# marvo run --config FILE.yaml: any subset of these settings overrides the defaults")
    for f in dataclasses.fields(cfg):
        value = getattr(cfg, f.name)
        note = comments.get(f.name, "")
        if dataclasses.is_dataclass(value):
            doc = (inspect.getdoc(type(value)) or "").splitlines()
            out.append(f"{pad}{f.name}:" + (f"  # {doc[0]}" if doc else ""))
            out.append(config_yaml(value, indent + 1))
            continue
        text = yaml.safe_dump(_plain(value), default_flow_style=True).strip().removesuffix("...").strip()
        out.append(f"{pad}{f.name}: {text}" + (f"  # {note}" if note else ""))
    return "\n".join(out)
