"""Deterministic procedural noise on the plane: hashed lattice value noise and its fractal sums.

Every function is a pure function of world coordinates and an integer seed, so a tile baked today and
its neighbour baked tomorrow agree on their shared edge, and the seafloor needs no stored state.
"""
from __future__ import annotations

import numpy as np

def hash2(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """A well-mixed uint32 hash of integer lattice coordinates and a seed (xxhash-style avalanche)."""
    # uint32 products wrap modulo 2**32, which is exactly the arithmetic the hash is defined in
    with np.errstate(over="ignore"):
        h = (ix.astype(np.uint32) * np.uint32(374761393) + iy.astype(np.uint32) * np.uint32(668265263)
             + np.uint32((seed * 2246822519) & 0xFFFFFFFF))
        h = (h ^ (h >> np.uint32(13))) * np.uint32(1274126177)
        h = (h ^ (h >> np.uint32(16))) * np.uint32(2246822519)
        return h ^ (h >> np.uint32(15))


def _fade(t: np.ndarray) -> np.ndarray:
    # quintic fade: C2 across lattice cells, so heights have continuous slopes and curvature
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def value_noise(x: np.ndarray, y: np.ndarray, seed: int) -> np.ndarray:
    """Lattice value noise with unit cell size, values in [-1, 1], C2-smooth."""
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = _fade(x - x0)
    fy = _fade(y - y0)
    # lattice indices wrap modulo 2**32 (a period of 4e9 cells), harmless for a seafloor
    ix = x0.astype(np.int64).astype(np.uint32)
    iy = y0.astype(np.int64).astype(np.uint32)
    scale = 2.0 / 4294967295.0

    def corner(dx: int, dy: int) -> np.ndarray:
        with np.errstate(over="ignore"):
            return hash2(ix + np.uint32(dx), iy + np.uint32(dy), seed).astype(np.float64) * scale - 1.0

    top = corner(0, 0) + (corner(1, 0) - corner(0, 0)) * fx
    bottom = corner(0, 1) + (corner(1, 1) - corner(0, 1)) * fx
    return top + (bottom - top) * fy


def fbm(x: np.ndarray, y: np.ndarray, seed: int, wavelength: float, octaves: int = 4, gain: float = 0.5) -> np.ndarray:
    """Fractal sum of value noise, largest wavelength ``wavelength`` metres, normalised to about [-1, 1].

    Each octave is rotated by an irrational angle so lattice axes do not line up across octaves.
    """
    total = np.zeros(np.broadcast(x, y).shape)
    amplitude, norm, freq = 1.0, 0.0, 1.0 / wavelength
    for octave in range(octaves):
        angle = 0.7853981 * octave + 0.318
        c, s = np.cos(angle), np.sin(angle)
        u = (c * x - s * y) * freq
        v = (s * x + c * y) * freq
        total += amplitude * value_noise(u, v, seed * 131 + octave)
        norm += amplitude
        amplitude *= gain
        freq *= 2.0
    return total / norm


def catmull_rom_upsample(coarse: np.ndarray, factor: int, n_fine: int) -> np.ndarray:
    """Upsample a 2-D grid ``factor`` times with Catmull-Rom (C1, so shading from slopes has no creases).

    ``coarse`` holds one extra sample before the first fine sample and two after the last, on both axes.
    Written as 4-tap gathers, not matrix products: multi-threaded BLAS stalls on a shared CPU.
    """
    pos = np.arange(n_fine) / factor
    base = np.floor(pos).astype(int)
    t = pos - base
    taps = ((-t + 2 * t**2 - t**3) / 2, (2 - 5 * t**2 + 3 * t**3) / 2,
            (t + 4 * t**2 - 3 * t**3) / 2, (-t**2 + t**3) / 2)
    rows = sum(w[:, None] * coarse[base + k] for k, w in enumerate(taps))
    return sum(w[None, :] * rows[:, base + k] for k, w in enumerate(taps))


def smoothstep(edge0: float, edge1: float, x: np.ndarray) -> np.ndarray:
    """Cubic Hermite step from 0 at ``edge0`` to 1 at ``edge1``."""
    t = np.clip((x - edge0) / (edge1 - edge0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)
