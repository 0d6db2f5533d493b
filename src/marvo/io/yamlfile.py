"""Reading and writing the sensor.yaml files of EuRoC/ASL sequences.

EuRoC files start with the OpenCV directive ``%YAML:1.0``, which PyYAML rejects (a YAML directive is
``%YAML 1.1`` followed by ``---``), and OpenCV-written files may tag matrices ``!!opencv-matrix``.
The reader drops the directive and reads OpenCV tags as plain mappings; the writer emits the same
``%YAML:1.0`` header so EuRoC tools built on ``cv::FileStorage`` read our files too.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from marvo.errors import MarvoError
from marvo.io.atomic import atomic_write_text


class _EurocLoader(yaml.SafeLoader):
    """A safe loader that reads OpenCV's ``!!opencv-matrix`` (and other unknown tags) as plain data."""


def _construct_unknown_tag(loader: yaml.SafeLoader, tag_suffix: str, node: yaml.Node) -> Any:
    if isinstance(node, yaml.MappingNode):
        return loader.construct_mapping(node, deep=True)
    if isinstance(node, yaml.SequenceNode):
        return loader.construct_sequence(node, deep=True)
    return loader.construct_scalar(node)


_EurocLoader.add_multi_constructor("tag:yaml.org,2002:opencv-", _construct_unknown_tag)
_EurocLoader.add_multi_constructor("!", _construct_unknown_tag)


def read_yaml(path: str | os.PathLike) -> dict:
    """Read a sensor.yaml (EuRoC ``%YAML:1.0`` header allowed) into a dict."""
    path = Path(path)
    if not path.is_file():
        raise MarvoError(f"{path}: file not found; every sensor folder needs its sensor.yaml")
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    # OpenCV's "%YAML:1.0" directive and the optional "---" that follows it are not YAML PyYAML accepts.
    body = [ln for ln in lines if not ln.lstrip().startswith("%YAML")]
    try:
        data = yaml.load("\n".join(body), Loader=_EurocLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}" if mark is not None else ""
        raise MarvoError(f"{path}:{where} is not valid YAML ({getattr(exc, 'problem', exc)}); fix the syntax")
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise MarvoError(f"{path}: expected 'key: value' entries at the top level, found {type(data).__name__}")
    return data


def matrix_from_yaml(value: Any, rows: int, cols: int, path: Path, key: str) -> np.ndarray:
    """A ``{rows, cols, data}`` entry (or a flat / nested list) as a float ``(rows, cols)`` array."""
    data = value.get("data") if isinstance(value, dict) else value
    try:
        arr = np.asarray(data, dtype=np.float64).reshape(rows, cols)
    except (TypeError, ValueError):
        raise MarvoError(f"{path}: '{key}' must hold {rows * cols} numbers "
                         f"({key}: {{cols: {cols}, rows: {rows}, data: [...]}})")
    if not np.all(np.isfinite(arr)):
        raise MarvoError(f"{path}: '{key}' holds a non-finite number; write finite values")
    return arr


def _format_value(value: Any) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_format_value(v) for v in np.asarray(value).ravel().tolist()) + "]"
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


def write_euroc_yaml(path: str | os.PathLike, entries: dict[str, Any], comment: str = "") -> None:
    """Write ``entries`` as a EuRoC sensor.yaml; 4x4 arrays become ``{cols: 4, rows: 4, data: [...]}``."""
    out = ["%YAML:1.0"]
    if comment:
        out.append(f"# {comment}")
    for key, value in entries.items():
        if isinstance(value, np.ndarray) and value.ndim == 2:
            rows, cols = value.shape
            out.append(f"{key}:")
            out.append(f"  cols: {cols}")
            out.append(f"  rows: {rows}")
            out.append(f"  data: {_format_value(value)}")
        else:
            out.append(f"{key}: {_format_value(value)}")
    atomic_write_text(path, "\n".join(out) + "\n")
