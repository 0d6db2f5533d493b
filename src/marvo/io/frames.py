"""Frame sources: the timestamps of a camera stream and lazy, one-at-a-time access to its frames.

A source holds only timestamps and file names (or bag offsets); each ``image(i)`` call reads one file, so
iterating a sequence of any length keeps one frame in memory.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import Iterator, NamedTuple

import numpy as np

from marvo.io.images import DEPTH_PNG_SCALE_MM, check_size, read_depth_png, read_image, read_water_npz


class Frame(NamedTuple):
    """One camera frame: its index in the sequence, its time [ns] and its image (uint8, RGB or mono)."""

    index: int
    t_ns: int
    image: np.ndarray


class FrameSource(ABC):
    """Base class: ``timestamps_ns (N,) int64`` plus per-frame loaders (subclasses define ``_load_image``)."""

    timestamps_ns: np.ndarray
    paths: list[Path] | None = None
    expected_hw: tuple[int, int] | None = None
    has_depth: bool = False
    has_water: bool = False

    def __len__(self) -> int:
        return int(self.timestamps_ns.size)

    def _index(self, i: int) -> int:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"frame {i} out of range for a sequence of {n} frames")
        return i % n

    @abstractmethod
    def _load_image(self, i: int, mode: str) -> np.ndarray:
        """Decode frame ``i`` (already range-checked) in ``mode``."""

    def image(self, i: int, mode: str = "native") -> np.ndarray:
        """Frame ``i`` as ``(H, W)`` mono or ``(H, W, 3)`` RGB uint8 (``mode``: native, gray or rgb)."""
        img = self._load_image(self._index(i), mode)
        check_size(img, self.expected_hw, self.describe(i), "image")
        return img

    def depth(self, i: int) -> np.ndarray | None:
        """``(H, W)`` float32 metres for frame ``i`` (0 = no hit), or None when the source has no depth."""
        return None

    def water(self, i: int) -> dict[str, np.ndarray] | None:
        """The water fields of frame ``i`` (``beta``, ``B_inf``, ``range``), or None when absent."""
        return None

    def iter_images(self, mode: str = "native") -> Iterator[Frame]:
        """Yield ``Frame(index, t_ns, image)`` one frame at a time."""
        for i in range(len(self)):
            yield Frame(i, int(self.timestamps_ns[i]), self.image(i, mode))

    def describe(self, i: int) -> str:
        """Where frame ``i`` comes from, for error messages."""
        return str(self.paths[self._index(i)]) if self.paths else f"frame {i}"

    def close(self) -> None:
        """Release open files (bags); file-backed sources hold none."""


class FileFrameSource(FrameSource):
    """Frames stored as one file each: image paths, and optional depth PNGs and water npz per frame."""

    def __init__(self, timestamps_ns: np.ndarray, image_paths: list[Path],
                 depth_paths: list[Path | None] | None = None, depth_units_per_metre: float = DEPTH_PNG_SCALE_MM,
                 water_paths: list[Path | None] | None = None, expected_hw: tuple[int, int] | None = None):
        self.timestamps_ns = np.asarray(timestamps_ns, dtype=np.int64)
        self.paths = list(image_paths)
        self.depth_paths = depth_paths
        self.depth_units_per_metre = depth_units_per_metre
        self.water_paths = water_paths
        self.expected_hw = expected_hw
        self.has_depth = depth_paths is not None and any(p is not None for p in depth_paths)
        self.has_water = water_paths is not None and any(p is not None for p in water_paths)

    def _load_image(self, i: int, mode: str) -> np.ndarray:
        return read_image(self.paths[i], mode)

    def depth(self, i: int) -> np.ndarray | None:
        if self.depth_paths is None or self.depth_paths[self._index(i)] is None:
            return None
        return read_depth_png(self.depth_paths[self._index(i)], self.depth_units_per_metre, self.expected_hw)

    def water(self, i: int) -> dict[str, np.ndarray] | None:
        if self.water_paths is None or self.water_paths[self._index(i)] is None:
            return None
        return read_water_npz(self.water_paths[self._index(i)], self.expected_hw)
