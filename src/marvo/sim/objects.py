"""Things that lie on the seafloor, as heightfield stamps: rocks, pipes, chains and frames.

Each object knows its bounding box and the height of its top surface over a grid of world points
(NaN where it is absent). The scene bakes them into its tiles by taking the higher of terrain and object,
so an object partly sinks where the ground rises, as real debris does.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marvo.sim.noise import fbm

# material ids baked per cell; the scene colours and textures each one
SAND, ROCK, PIPE, CHAIN, FRAME = 0, 1, 2, 3, 4


def _local(X: np.ndarray, Y: np.ndarray, cx: float, cy: float, angle: float) -> tuple[np.ndarray, np.ndarray]:
    c, s = np.cos(angle), np.sin(angle)
    dx, dy = X - cx, Y - cy
    return c * dx + s * dy, -s * dx + c * dy


@dataclass(frozen=True)
class Rock:
    """A rounded boulder: a flattened ellipsoid with rough skin, sunk by a third of its height."""

    cx: float
    cy: float
    rx: float
    ry: float
    angle: float
    height: float
    z_base: float
    seed: int
    material: int = ROCK

    def bbox(self) -> tuple[float, float, float, float]:
        r = max(self.rx, self.ry)
        return self.cx - r, self.cx + r, self.cy - r, self.cy + r

    def top(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        u, v = _local(X, Y, self.cx, self.cy, self.angle)
        q = (u / self.rx) ** 2 + (v / self.ry) ** 2
        dome = np.sqrt(np.clip(1.0 - q, 0.0, None)) ** 0.7
        rough = 0.12 * self.height * fbm(X, Y, self.seed, wavelength=max(self.rx, self.ry) * 0.6, octaves=3)
        z = self.z_base - 0.3 * self.height + self.height * dome + rough * dome
        return np.where(q < 1.0, z, np.nan)


@dataclass(frozen=True)
class Pipe:
    """A straight cylinder from A to B lying on the ground, sunk by 40 % of its radius."""

    ax: float
    ay: float
    bx: float
    by: float
    radius: float
    za: float
    zb: float
    material: int = PIPE

    def bbox(self) -> tuple[float, float, float, float]:
        r = self.radius
        return min(self.ax, self.bx) - r, max(self.ax, self.bx) + r, min(self.ay, self.by) - r, max(self.ay, self.by) + r

    def top(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        length = np.hypot(self.bx - self.ax, self.by - self.ay)
        u, v = _local(X, Y, self.ax, self.ay, np.arctan2(self.by - self.ay, self.bx - self.ax))
        along = u / length
        axis_z = self.za + (self.zb - self.za) * np.clip(along, 0.0, 1.0) + 0.6 * self.radius
        z = axis_z + np.sqrt(np.clip(self.radius**2 - v**2, 0.0, None))
        return np.where((np.abs(v) < self.radius) & (along >= 0.0) & (along <= 1.0), z, np.nan)


@dataclass(frozen=True)
class Chain:
    """A heavy mooring chain: links along a wavy path, alternately lying flat and standing on edge."""

    centres: np.ndarray  # (M, 2) link centres
    angles: np.ndarray   # (M,) link directions
    z_base: np.ndarray   # (M,) ground height under each link
    link_length: float
    material: int = CHAIN

    def bbox(self) -> tuple[float, float, float, float]:
        r = self.link_length
        return (self.centres[:, 0].min() - r, self.centres[:, 0].max() + r,
                self.centres[:, 1].min() - r, self.centres[:, 1].max() + r)

    def top(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        out = np.full(X.shape, np.nan)
        half = 0.5 * self.link_length
        for k, ((cx, cy), angle, zb) in enumerate(zip(self.centres, self.angles, self.z_base)):
            standing = k % 2 == 1
            width, height = (0.28 * half, 0.55 * half) if standing else (0.6 * half, 0.3 * half)
            u, v = _local(X, Y, cx, cy, angle)
            q = (u / half) ** 2 + (v / width) ** 2
            z = zb + height * np.sqrt(np.clip(1.0 - q, 0.0, None))
            inside = q < 1.0
            out = np.where(inside & ~(out >= z), z, out)
        return out


@dataclass(frozen=True)
class Frame:
    """A welded rectangular frame of square beams with one cross beam, resting on the ground."""

    cx: float
    cy: float
    size_x: float
    size_y: float
    angle: float
    beam_width: float
    beam_height: float
    z_base: float
    material: int = FRAME

    def bbox(self) -> tuple[float, float, float, float]:
        r = 0.5 * np.hypot(self.size_x, self.size_y) + self.beam_width
        return self.cx - r, self.cx + r, self.cy - r, self.cy + r

    def top(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        u, v = _local(X, Y, self.cx, self.cy, self.angle)
        hx, hy, hw = 0.5 * self.size_x, 0.5 * self.size_y, 0.5 * self.beam_width
        in_box = (np.abs(u) <= hx + hw) & (np.abs(v) <= hy + hw)
        on_rim = in_box & ((np.abs(np.abs(u) - hx) <= hw) | (np.abs(np.abs(v) - hy) <= hw))
        # the cross beam runs along the long diagonal
        diag = np.abs(u * hy - v * hx) / np.hypot(hx, hy)
        on_cross = in_box & (diag <= hw)
        return np.where(on_rim | on_cross, self.z_base + self.beam_height, np.nan)
