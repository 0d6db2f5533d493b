"""Sunlight caustics: the moving pattern that surface waves focus onto a shallow seabed.

The sea surface is a sum of ``N_WAVES`` plane waves (the sum-of-sines water of M. Finch, "Effective water
simulation from physical models", GPU Gems, ch. 1, 2004) with deep-water dispersion ``omega = sqrt(g k)``.
Where the refracting surface focuses the sun, its zero crossings on the bottom form the bright net of
lines that caustic textures draw (J. Stam, "Random caustics: natural textures and wave theory
revisited", SIGGRAPH 1996 technical sketch, builds them from the same wave sums). The pattern is

``P(q, t) = exp(-kappa |S(q, t)|) / E_kappa``,  ``S = sum_k cos(k_k . q - omega_k t + phi_k)``,

evaluated at ``q``, where the ray from a seabed point toward the sun leaves the surface (the pattern is
fixed to the world, not to the camera). The drawn frequencies are rationally independent, so at every
point the phases fill their torus over time (Kronecker-Weyl) and the time average of ``exp(-kappa |S|)``
is its average over independent uniform phases, ``E_kappa = (2/pi) int_0^inf kappa / (kappa^2 + u^2)
J0(u)^N du`` (``S``'s characteristic function is ``J0(u)^N``): ``P`` averages to exactly 1 over time.

Only the unscattered sun beam carries the pattern, and its image widens with depth (the sun's disc, the
spread of wave curvatures), so the factor on the sun's share of the daylight is

``C = 1 + m(D) (P - 1)``,  ``m(D) = M0 exp(-beta_B,green D / cos theta_w) D0 / (D0 + D)``,

``D`` the water depth of the seabed point, ``theta_w`` the sun's angle below the surface in water: also
time-average 1, never negative (``m <= 1``). docs/simulator.md (Caustics) has the numbers.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from marvo.io.units import STANDARD_GRAVITY_M_S2

N_WAVES = 6
#: sharpness of the lines: exp(-kappa |S|) is bright where |S| < 1 / kappa
KAPPA = 2.5
#: contrast just under the surface and the depth (m) at which the widening of the focus halves it
M0 = 1.0
D0_M = 5.0
#: surface wavelengths (m): cells on the bottom are about half as wide
WAVELENGTH_RANGE_M = (0.6, 2.2)


@functools.lru_cache(maxsize=16)
def pattern_mean(kappa: float = KAPPA, n_waves: int = N_WAVES) -> float:
    """``E[exp(-kappa |S|)]`` for ``S`` a sum of ``n_waves`` cosines of independent uniform phases."""
    from scipy.special import j0

    # J0(u)^N kappa / (kappa^2 + u^2) falls as u^-(2 + N/2): the tail past 1000 is below 1e-9, and
    # 0.01 steps resolve J0's 2 pi period (the sum agrees with 20x finer steps to 1e-13)
    u = np.linspace(0.0, 1000.0, 100_001)
    f = kappa / (kappa * kappa + u * u) * j0(u) ** n_waves
    return float(2.0 / np.pi * np.trapezoid(f, u))


@dataclass(frozen=True)
class Caustics:
    """One sea state over a dive: ``wavenumbers (N, 2)`` rad/m, ``omega (N,)`` rad/s, ``phase (N,)``;
    ``fall_off`` (1/m) the water's contrast loss with depth (``beta_B`` green over ``cos theta_w``);
    ``sun (3,)`` the unit direction toward the sun in water (world, z up)."""

    wavenumbers: np.ndarray
    omega: np.ndarray
    phase: np.ndarray
    fall_off: float
    sun: np.ndarray

    @classmethod
    def draw(cls, seed: int, water, sun: np.ndarray) -> Caustics:
        """The waves of the dive ``seed`` (their own stream) over ``water`` (a ``WaterParams``)."""
        rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 8]))
        wind = rng.uniform(0.0, 2.0 * np.pi)
        heading = wind + rng.uniform(-1.0, 1.0, N_WAVES)  # a wind sea: within +-57 deg of the wind
        lam = np.exp(rng.uniform(*np.log(WAVELENGTH_RANGE_M), N_WAVES))
        k = 2.0 * np.pi / lam
        sun = np.asarray(sun, float) / np.linalg.norm(sun)
        return cls(np.stack([k * np.cos(heading), k * np.sin(heading)], 1), np.sqrt(STANDARD_GRAVITY_M_S2 * k),
                   rng.uniform(0.0, 2.0 * np.pi, N_WAVES), float(np.asarray(water.beta_B)[1]) / float(sun[2]), sun)

    def contrast(self, depth_m: np.ndarray) -> np.ndarray:
        """``m(D)``: the pattern's modulation depth at water depth ``depth_m`` (any shape)."""
        d = np.maximum(np.asarray(depth_m, np.float64), 0.0)
        return M0 * np.exp(-self.fall_off * d) * D0_M / (D0_M + d)

    def pattern(self, qx: np.ndarray, qy: np.ndarray, t: float) -> np.ndarray:
        """``P`` at surface points ``(qx, qy)`` (world metres, any shape) and time ``t`` (s): mean 1 over time."""
        qx, qy = np.asarray(qx, np.float64), np.asarray(qy, np.float64)
        s = np.zeros(np.broadcast(qx, qy).shape)
        for (kx, ky), w, p in zip(self.wavenumbers, self.omega, self.phase):
            s += np.cos(kx * qx + ky * qy - w * t + p)
        return np.exp(-KAPPA * np.abs(s)) / pattern_mean()

    def factor(self, x: np.ndarray, y: np.ndarray, z: np.ndarray, t: float) -> np.ndarray:
        """``C`` on the sun's light at seabed points ``(x, y, z)`` (world, z up, metres) at time ``t``, float32."""
        z = np.asarray(z, np.float64)
        to_surface = -z / self.sun[2]
        p = self.pattern(np.asarray(x) + to_surface * self.sun[0], np.asarray(y) + to_surface * self.sun[1], t)
        return (1.0 + self.contrast(-z) * (p - 1.0)).astype(np.float32)
