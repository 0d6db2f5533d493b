"""Timestamped CSV tables of the EuRoC/ASL layout: ``#timestamp [ns],value,...``.

Timestamps are integer nanoseconds, parsed as integers (a float64 cannot hold 1403715273262142976
exactly, and cam0 file names are these integers). Readers check the column count row by row and refuse
timestamps that look like seconds or that are unsorted or duplicated.
"""
from __future__ import annotations

import io
import os
import warnings
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import IO

import numpy as np

from marvo.errors import MarvoError

# Steps shorter than this many ns would mean a sensor faster than 1 MHz: the column holds seconds or ms.
MIN_PLAUSIBLE_STEP_NS = 1000
# A time in seconds above this (year 33658) is a ns or ms count; so are poses more than a day apart
# (integer ns of a sequence that starts at t = 0, read as seconds).
MAX_PLAUSIBLE_SECONDS = 1e12
MAX_PLAUSIBLE_STEP_S = 86400.0


def ns_to_seconds(t_ns: np.ndarray) -> np.ndarray:
    """Float64 seconds of integer ns, rounded once (whole seconds and the fraction are converted apart)."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    return (t_ns // 1_000_000_000).astype(np.float64) + (t_ns % 1_000_000_000).astype(np.float64) * 1e-9


def nearest_within(t_query: np.ndarray, t_ref: np.ndarray, max_ns: int) -> np.ndarray:
    """For each query time the index of the nearest sorted ``t_ref`` time within ``max_ns``, else -1."""
    t_query, t_ref = np.asarray(t_query, dtype=np.int64), np.asarray(t_ref, dtype=np.int64)
    if not len(t_ref):
        return np.full(len(t_query), -1)
    right = np.clip(np.searchsorted(t_ref, t_query), 0, len(t_ref) - 1)
    left = np.maximum(right - 1, 0)
    nearest = np.where(np.abs(t_ref[left] - t_query) <= np.abs(t_ref[right] - t_query), left, right)
    return np.where(np.abs(t_ref[nearest] - t_query) <= max_ns, nearest, -1)


def check_timestamps_ns(t_ns: np.ndarray, path: Path, line_numbers: list[int] | None = None) -> None:
    """Refuse unsorted or duplicate timestamps, and integer columns that are seconds or ms in disguise."""
    if t_ns.size < 2:
        return
    steps = np.diff(t_ns)
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        where = f"line {line_numbers[k]}" if line_numbers else f"row {k}"
        kind = "duplicate" if steps[bad[0]] == 0 else "unsorted"
        raise MarvoError(f"{path}: {kind} timestamp {int(t_ns[k])} at {where}; timestamps must strictly "
                         f"increase: sort the rows and drop duplicates")
    median_step = float(np.median(steps))
    if median_step < MIN_PLAUSIBLE_STEP_NS:
        raise MarvoError(f"{path}: timestamps step by {median_step:g} ns (a >1 MHz sensor): they look like "
                         f"seconds or milliseconds; write integer nanoseconds (seconds x 1e9)")


def _data_lines(path: Path) -> list[tuple[int, str]]:
    if not path.is_file():
        raise MarvoError(f"{path}: file not found; check the sequence folder (see docs/formats.md)")
    rows = []
    with open(path, "r", encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            text = line.strip()
            if text and not text.startswith("#"):
                rows.append((number, text))
    return rows


def parse_timestamp_ns(field: str, path: Path, number: int) -> int:
    """One integer-nanosecond field; a decimal point or exponent means the file holds seconds."""
    try:
        return int(field)
    except ValueError:
        pass
    try:
        float(field)
    except ValueError:
        raise MarvoError(f"{path}: line {number}: timestamp {field!r} is not a number; write integer nanoseconds")
    raise MarvoError(f"{path}: line {number}: timestamp {field!r} looks like seconds; this file needs integer "
                     f"nanoseconds (seconds x 1e9)")


def parse_seconds_ns(field: str, path: Path, number: int) -> int:
    """Exact integer ns of a decimal-seconds field (``"1403715273.26214"`` -> ``1403715273262140000``).

    Parsed as a decimal, not a float, so a 10-digit Unix time keeps its nanoseconds.
    """
    try:
        seconds = Decimal(field)
    except InvalidOperation:
        raise MarvoError(f"{path}: line {number}: timestamp {field!r} is not a number; write seconds")
    if not seconds.is_finite():
        raise MarvoError(f"{path}: line {number}: timestamp {field!r} is not finite; fix that row")
    if abs(seconds) > MAX_PLAUSIBLE_SECONDS:
        raise MarvoError(f"{path}: line {number}: timestamp {field} looks like nanoseconds (or ms); this file "
                         f"holds seconds: divide the first column by 1e9")
    return int((seconds * 1_000_000_000).to_integral_value())


def check_seconds_steps(t_ns: np.ndarray, path: Path) -> None:
    """Refuse a seconds column whose median step exceeds a day: it holds nanoseconds."""
    if t_ns.size >= 2 and np.median(np.diff(t_ns)) > MAX_PLAUSIBLE_STEP_S * 1e9:
        raise MarvoError(f"{path}: timestamps step by more than a day: they look like nanoseconds; "
                         f"this file holds seconds: divide the first column by 1e9")


def read_timestamped_csv(path: str | os.PathLike, n_values: int, columns: str) -> tuple[np.ndarray, np.ndarray]:
    """Read ``t_ns,v1..vn`` rows: ``(t_ns (N,) int64, values (N, n_values) float64)``.

    ``columns`` names the expected columns for the error message, e.g. ``"timestamp,w_x,w_y,w_z,a_x,a_y,a_z"``.
    A well-formed file takes numpy's C parser; any problem re-reads it row by row to name the line at fault.
    """
    path = Path(path)
    if not path.is_file():
        raise MarvoError(f"{path}: file not found; check the sequence folder (see docs/formats.md)")
    row = np.dtype([("t", np.int64), ("v", np.float64, (n_values,))])
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpy warns on a header-only file, which is a valid empty stream
            table = np.loadtxt(path, delimiter=",", comments="#", dtype=row, ndmin=1, encoding="utf-8")
        t_ns, values = table["t"].copy(), table["v"].reshape(-1, n_values).copy()
        if np.all(np.isfinite(values)):
            check_timestamps_ns(t_ns, path)
            return t_ns, values
    except (ValueError, MarvoError):
        pass
    return _read_timestamped_csv_by_row(path, n_values, columns)


def _read_timestamped_csv_by_row(path: Path, n_values: int, columns: str) -> tuple[np.ndarray, np.ndarray]:
    """The slow reader behind ``read_timestamped_csv``: raises the first problem with its line number."""
    rows = _data_lines(path)
    t_ns = np.empty(len(rows), dtype=np.int64)
    values = np.empty((len(rows), n_values), dtype=np.float64)
    for k, (number, text) in enumerate(rows):
        fields = text.split(",")
        if len(fields) != n_values + 1:
            raise MarvoError(f"{path}: line {number} has {len(fields)} columns, expected {n_values + 1} "
                             f"({columns}); fix that row")
        t_ns[k] = parse_timestamp_ns(fields[0].strip(), path, number)
        try:
            values[k] = [float(v) for v in fields[1:]]
        except ValueError:
            raise MarvoError(f"{path}: line {number} holds a non-numeric value ({text[:60]!r}); fix that row")
    if not np.all(np.isfinite(values)):
        k = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])
        raise MarvoError(f"{path}: line {rows[k][0]} holds NaN or inf; remove or repair that row")
    check_timestamps_ns(t_ns, path, [n for n, _ in rows])
    return t_ns, values


def read_frame_csv(path: str | os.PathLike) -> tuple[np.ndarray, list[str]]:
    """Read a cam0-style ``#timestamp [ns],filename`` list: ``(t_ns (N,) int64, file names)``."""
    path = Path(path)
    rows = _data_lines(path)
    t_ns = np.empty(len(rows), dtype=np.int64)
    names = []
    for k, (number, text) in enumerate(rows):
        fields = [f.strip() for f in text.split(",")]
        if len(fields) != 2 or not fields[1]:
            raise MarvoError(f"{path}: line {number} has {len(fields)} columns, expected 2 "
                             f"(timestamp [ns],filename); fix that row")
        t_ns[k] = parse_timestamp_ns(fields[0], path, number)
        names.append(fields[1])
    check_timestamps_ns(t_ns, path, [n for n, _ in rows])
    return t_ns, names


def format_rows(t_ns: np.ndarray, values: np.ndarray) -> str:
    """``t_ns,v1,...`` lines with values at full float64 precision (``%.17g`` round-trips exactly)."""
    values = np.atleast_2d(np.asarray(values, dtype=np.float64))
    buf = io.StringIO()
    np.savetxt(buf, values, fmt="%.17g", delimiter=",")
    lines = buf.getvalue().splitlines()
    return "".join(f"{int(t)},{line}\n" for t, line in zip(t_ns, lines))


def write_table(f: IO[str], header: str, t_ns: np.ndarray, values: np.ndarray, chunk: int = 20000) -> None:
    """Write ``header`` then the rows to an open text file, a chunk at a time."""
    f.write(header.rstrip("\n") + "\n")
    for start in range(0, len(t_ns), chunk):
        f.write(format_rows(t_ns[start:start + chunk], values[start:start + chunk]))
