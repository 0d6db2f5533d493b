"""Vehicle lights: lamps fixed to the camera that light the seabed through the water, and the light they
scatter back into the camera from the lit water in front of it.

The model is single scattering without shadows, the decomposition of Jaffe-McGlamery (J. S. Jaffe,
"Computer modeling and the design of optimal underwater imaging systems", IEEE J. Oceanic Eng. 15(2),
1990), in the units of Eq. 1 (docs/simulator.md, Vehicle lights):

- A lamp at ``p`` (camera frame, metres) aimed along ``a``, with a beam profile ``cos(theta)^m`` (``m``
  from the half-power half-angle), lights a seabed point ``X`` at distance ``d`` (unit direction
  ``l = (p - X) / d``, surface normal ``n``) with irradiance
  ``E = P * profile * max(n . l, 0) / d^2 * exp(-beta_D(d) d)``
  per channel. ``P`` is the on-axis irradiance at 1 m in units of the ambient light on the seabed (W = 1),
  so the lit point sends ``rho * E`` toward the camera where daylight sends ``rho * W * shading``, and
  Eq. 1's direct term then attenuates both by ``exp(-beta_D(r) r)``.
- The lit volume: at distance ``s`` along a camera ray, the lamps' irradiance ``E(s)`` (no ``n . l``) is
  scattered back toward the camera with coefficient ``beta_B`` and a Henyey-Greenstein phase function of
  ``g = 0.924`` (Petzold's average particle phase function: C. D. Mobley, "Light and Water", 1994) at
  the angle between the light's travel and the way back to the camera, then attenuated by
  ``exp(-beta_D(s) s)``: ``B_lamp = pi * int_0^r beta_B p(theta) E(s) exp(-beta_D(s) s) ds`` (the ``pi``
  puts volume radiance in the units of the Lambertian ``rho * E``). Along a ray fixed to the camera the
  integrand depends only on the lamps, the water and ``s``, not on where the ray ends: ``HazeTable`` holds
  its running integral (trapezoids on ``SAMPLES`` points log-spaced from ``S_MIN`` to the renderer's
  ``MAX_RANGE_M``) once per camera, rig and water, and a frame reads it at each ray's hit (open water:
  ``MAX_RANGE_M``), on a grid ``BACKSCATTER_STEP`` times coarser than the image (the lit haze is smooth),
  upsampled bilinearly.

The per-point work is written channel by channel on 1-D arrays: numpy's broadcasts over a trailing axis of
3 (``(N, 1) * (3,)``, ``.sum(axis=1)``) run about ten times slower than the same arithmetic on columns.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marvo.errors import MarvoError
from marvo.sim.render import MAX_RANGE_M

#: Henyey-Greenstein asymmetry of ocean particles (Petzold's average phase function)
HG_G = 0.924
#: the backscatter integral: samples per ray (from S_MIN to MAX_RANGE_M, spaced 10 % apart), first sample (m)
#: and the image grid it is computed on
SAMPLES = 64
S_MIN = 0.05
BACKSCATTER_STEP = 8


@dataclass(frozen=True)
class Lamp:
    """One lamp, in the camera frame (OpenCV: x right, y down, z forward), metres."""

    position: tuple[float, float, float]
    aim: tuple[float, float, float]
    half_angle_deg: float = 40.0
    power: float = 1.0

    def __post_init__(self):
        aim = np.asarray(self.aim, float)
        if not np.all(np.isfinite(aim)) or np.linalg.norm(aim) == 0:
            raise MarvoError(f"lamp aim {self.aim}: give a non-zero direction in the camera frame")
        if not 1.0 <= self.half_angle_deg <= 89.0:
            raise MarvoError(f"lamp half-angle {self.half_angle_deg} deg: use 1 to 89 deg")
        if not (np.isfinite(self.power) and self.power >= 0):
            raise MarvoError(f"lamp power {self.power}: must be a non-negative number")

    @property
    def axis(self) -> np.ndarray:
        a = np.asarray(self.aim, float)
        return a / np.linalg.norm(a)

    @property
    def exponent(self) -> float:
        """``m`` of the ``cos^m`` beam: half power at ``half_angle_deg``."""
        return float(np.log(0.5) / np.log(np.cos(np.radians(self.half_angle_deg))))


def light_rig(name: str, power: float = 20.0, half_angle_deg: float = 40.0) -> tuple[Lamp, ...]:
    """The lamps of ``--lights NAME``: ``none``; ``spot``, one lamp 0.2 m above the lens along the optical
    axis; ``pair``, two lamps 0.3 m either side and 0.1 m above it, toed in by 6 deg. ``power`` is each
    lamp's on-axis irradiance at 1 m relative to the ambient light on the seabed."""
    toe = np.tan(np.radians(6.0))
    rigs = {
        "none": (),
        "spot": (Lamp((0.0, -0.2, 0.0), (0.0, 0.0, 1.0), half_angle_deg, power),),
        "pair": (Lamp((-0.3, -0.1, 0.0), (toe, 0.0, 1.0), half_angle_deg, power),
                 Lamp((0.3, -0.1, 0.0), (-toe, 0.0, 1.0), half_angle_deg, power)),
    }
    if name not in rigs:
        raise MarvoError(f"--lights {name!r}: use one of {', '.join(rigs)}")
    return rigs[name]


def check_rig(lamps: tuple[Lamp, ...]) -> None:
    """Refuse a lamp that cannot light anything the camera sees (aimed backwards, off the field of view)."""
    for lamp in lamps:
        if lamp.axis[2] <= 0.05:  # more than ~87 deg off the optical axis
            raise MarvoError(f"lamp at {lamp.position} aimed {lamp.aim} points away from the field of view; "
                             "aim it forward (positive z in the camera frame)")


def _attenuation(water, dist: np.ndarray) -> np.ndarray:
    """``exp(-beta_D(d) d)`` per channel, ``dist`` any shape -> shape + (3,); 1 without water."""
    if water is None:
        return np.ones(np.shape(dist) + (3,), np.float32)
    from marvo.physics.water import transmission

    d = np.asarray(dist, np.float32)
    return transmission(water.beta_D(d), d)


def _beam(lamp: Lamp, to_point: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """The lamp's profile toward points at ``to_point`` (N, 3) = X - p, distances ``dist`` (N,)."""
    cos_t = (to_point @ lamp.axis.astype(np.float32)) / np.maximum(dist, 1e-6)
    return np.maximum(cos_t, 0.0) ** np.float32(lamp.exponent)


def _columns(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a = np.asarray(a, np.float32)
    return a[..., 0], a[..., 1], a[..., 2]


def _from_lamp(lamp: Lamp, x: np.ndarray, y: np.ndarray, z: np.ndarray):
    """Points with coordinates ``x, y, z`` (camera frame, any one shape) seen from ``lamp``: the offsets
    ``vx, vy, vz`` from it, the distance ``d`` (at least 1 mm) and the beam profile ``cos^m`` toward them."""
    lx, ly, lz = np.asarray(lamp.position, np.float32)
    vx, vy, vz = x - lx, y - ly, z - lz
    d = np.maximum(np.sqrt(vx * vx + vy * vy + vz * vz), np.float32(1e-3))
    ax, ay, az = lamp.axis.astype(np.float32)
    beam = np.maximum((vx * ax + vy * ay + vz * az) / d, 0.0) ** np.float32(lamp.exponent)
    return vx, vy, vz, d, beam


def irradiance(lamps: tuple[Lamp, ...], points: np.ndarray, normals: np.ndarray, water=None) -> np.ndarray:
    """Irradiance ``(N, 3)`` the lamps give at surface points ``points (N, 3)`` with unit ``normals (N, 3)``,
    both in the camera frame, through ``water`` (a ``WaterParams``, or None for air)."""
    px, py, pz = _columns(points)
    nx, ny, nz = _columns(normals)
    total = np.zeros(px.shape + (3,), np.float32)
    for lamp in lamps:
        vx, vy, vz, d, beam = _from_lamp(lamp, px, py, pz)
        incidence = np.maximum(-(vx * nx + vy * ny + vz * nz) / d, 0.0)
        e = np.float32(lamp.power) * beam * incidence / (d * d)
        t = _attenuation(water, d)
        for k in range(3):
            total[:, k] += e * t[:, k]
    return total


def _hg(cos_theta: np.ndarray, g: float = HG_G) -> np.ndarray:
    """Henyey-Greenstein phase function (1/sr) at the scattering angle's cosine."""
    return (1 - g * g) / (4 * np.pi * (1 + g * g - 2 * g * cos_theta) ** 1.5)


class HazeTable:
    """The lit water's radiance along fixed unit camera rays ``rays (N, 3)`` as a function of the range at
    which each ray ends: the running integral of the module docstring's ``B_lamp`` from ``S_MIN`` to each of
    ``SAMPLES`` log-spaced ranges up to ``MAX_RANGE_M`` (trapezoids), read at a range by linear interpolation
    between its two neighbours (``at``). Built once per camera, rig and water; a frame costs a gather."""

    def __init__(self, lamps: tuple[Lamp, ...], rays: np.ndarray, water):
        rays = np.asarray(rays, np.float32)
        self.s = (S_MIN * (MAX_RANGE_M / S_MIN) ** np.linspace(0.0, 1.0, SAMPLES)).astype(np.float32)  # (S,)
        self.cumulative = np.zeros((len(rays), SAMPLES, 3), np.float32)
        if not lamps or water is None:
            return
        s = self.s
        beta_B = np.asarray(water.beta_B, np.float32)
        back = _attenuation(water, s)  # (S, 3), the camera path
        f = np.zeros((len(rays), SAMPLES, 3), np.float32)
        rx, ry, rz = (c[:, None] for c in _columns(rays))
        for lamp in lamps:
            vx, vy, vz, d, beam = _from_lamp(lamp, s * rx, s * ry, s * rz)  # (N, S) sample points
            # scattering angle: light travels along v / d, the scattered light goes back along -ray
            phase = _hg(-(vx * rx + vy * ry + vz * rz) / d).astype(np.float32)
            e = np.float32(lamp.power) * beam * phase / (d * d)
            t = _attenuation(water, d)
            for k in range(3):
                f[..., k] += e * t[..., k] * back[:, k]
        f *= np.float32(np.pi) * beta_B
        steps = 0.5 * (f[:, 1:] + f[:, :-1]) * np.diff(s)[None, :, None]
        self.cumulative[:, 1:] = np.cumsum(steps, axis=1)

    def at(self, ranges: np.ndarray) -> np.ndarray:
        """``(N, 3)`` radiance of the lit water in front of hits at ``ranges (N,)`` metres (inf or nan: open
        water, read at ``MAX_RANGE_M``; under ``S_MIN``: none)."""
        r = np.asarray(ranges, np.float32)
        r = np.minimum(np.where(np.isfinite(r) & (r > 0), r, MAX_RANGE_M), MAX_RANGE_M)
        j = np.clip(np.searchsorted(self.s, r) - 1, 0, SAMPLES - 2)
        w = np.clip((r - self.s[j]) / (self.s[j + 1] - self.s[j]), 0.0, 1.0)[:, None]
        rows = np.arange(len(r))
        lo, hi = self.cumulative[rows, j], self.cumulative[rows, j + 1]
        return np.where((r >= S_MIN)[:, None], lo + w * (hi - lo), 0.0).astype(np.float32)


def volume_backscatter(lamps: tuple[Lamp, ...], rays: np.ndarray, ranges: np.ndarray, water) -> np.ndarray:
    """The lit water's radiance ``(N, 3)`` along unit camera rays ``rays (N, 3)`` up to ``ranges (N,)``
    metres (the hit's range; inf or nan for open water), single scattering (module docstring). A renderer
    that sees the same rays frame after frame keeps the ``HazeTable`` instead."""
    return HazeTable(lamps, rays, water).at(ranges)
