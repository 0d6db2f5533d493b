"""The water-type library and the sampling of water parameters for the revised model (Eq. 1).

Each Jerlov type (I IA IB II III 1C 3C 5C 7C 9C; coefficients from ``reference/water.md``) is read as the
direct-signal attenuation ``beta_D`` at the reference range ``REFERENCE_RANGE_M`` = 5 m, the middle of
typical AUV camera ranges. Its range dependence is Sea-thru's ``beta_D(z) = a exp(b z) + c exp(d z)``
with the shape of the median Sea-thru fit over 107 real photo sets (0.61/0.155/0.09 1/m in red at
2/7/12 m), scaled so that ``beta_D(5 m)`` equals the type's coefficient. ``sample_water`` perturbs a
type's figures (attenuation level, range decay, backscatter, veiling-light colour and brightness,
illumination) so that the draws over all types span the real-photo fits' 10th-90th percentiles.

One draw describes one water body *and the camera's locked exposure in it*: draw once per sequence or
per image pair and reuse it, so both views of a pair see the same water at the same 3D point. The
exposure is metered once, from the scene brightness expected at a nominal range (a camera that
auto-exposes at the start of the dive and then locks), and folded into ``W`` and ``B_inf``: the stored
fields are those of the image actually recorded, so Eq. 1 and Eq. 6 hold for them as they are.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marvo.errors import MarvoError
from marvo.physics.formation import revised_formation
from marvo.physics.sensor import add_sensor_noise, exposure_gain, linear_to_srgb, srgb_to_linear

#: Jerlov attenuation (1/m, RGB) = -ln(per-metre transmittance), UWCNN's table.
JERLOV_TYPES: dict[str, np.ndarray] = {
    "I": np.array([0.217, 0.040, 0.018]),
    "IA": np.array([0.218, 0.046, 0.025]),
    "IB": np.array([0.186, 0.051, 0.033]),
    "II": np.array([0.223, 0.078, 0.062]),
    "III": np.array([0.288, 0.122, 0.117]),
    "1C": np.array([0.288, 0.122, 0.134]),
    "3C": np.array([0.342, 0.198, 0.223]),
    "5C": np.array([0.400, 0.315, 0.400]),
    "7C": np.array([0.478, 0.494, 0.693]),
    "9C": np.array([0.598, 0.777, 1.238]),
}

for _beta in JERLOV_TYPES.values():
    _beta.setflags(write=False)  # a shared table: a caller's in-place edit would change every later draw

_GROUPS = {"I": "clear", "IA": "clear", "IB": "clear", "II": "clear", "III": "clear",
           "1C": "coastal", "3C": "coastal", "5C": "coastal", "7C": "turbid", "9C": "turbid"}

#: Range (m) at which a Jerlov coefficient is taken to equal beta_D.
REFERENCE_RANGE_M = 5.0

#: Median beta_D (1/m, RGB) of the Sea-thru fits on 107 real photo sets at 2, 7 and 12 m (water.md).
SEA_THRU_MEDIAN_BETA_D = {2.0: (0.61, 0.34, 0.36), 7.0: (0.155, 0.097, 0.102), 12.0: (0.09, 0.06, 0.06)}


def fit_through_medians(medians: dict[float, tuple] = SEA_THRU_MEDIAN_BETA_D) -> np.ndarray:
    """``(3, 3)`` per channel ``(a, b, c)`` of ``a exp(b z) + c`` through three equally spaced ranges.

    With ``c`` the asymptote, equal spacing makes ``beta - c`` geometric: ``(m1 - c)^2 = (m0 - c)(m2 - c)``.
    """
    (z0, m0), (z1, m1), (z2, m2) = ((z, np.asarray(m, dtype=np.float64)) for z, m in sorted(medians.items()))
    if not np.isclose(z1 - z0, z2 - z1):
        raise MarvoError(f"fit_through_medians: ranges {z0}, {z1}, {z2} must be equally spaced")
    c = (m0 * m2 - m1**2) / (m0 + m2 - 2.0 * m1)
    b = np.log((m1 - c) / (m0 - c)) / (z1 - z0)
    a = (m0 - c) * np.exp(-b * z0)
    return np.stack([a, b, c], axis=1)


# The median fit's shape, normalised to 1 at the reference range, carries each Jerlov coefficient.
_MEDIAN_FIT = fit_through_medians()
# Jerlov red coefficients span only 0.19-0.60 1/m, the real fits 0.32-1.26 at 2 m: red varies more.
_LEVEL_CHANNEL_SIGMA = np.array([0.55, 0.12, 0.12])

# Backscatter coefficient (1/m) in green for each type: scattering grows with turbidity. Blue follows
# green closely (scattering is nearly flat in wavelength). Red is spread over three decades in the real
# fits (p10 0.0008, p90 0.6), largely a fitting degeneracy where B_inf red is small; it is drawn just as
# wide but capped at RED_BACKSCATTER_CAP x green, since a red rate far above green turns mid-range haze
# orange, which no water does.
_BETA_B_GREEN = {"I": 0.015, "IA": 0.018, "IB": 0.022, "II": 0.03, "III": 0.045,
                 "1C": 0.05, "3C": 0.09, "5C": 0.17, "7C": 0.3, "9C": 0.56}
RED_BACKSCATTER_CAP = 3.5
#: log-normal spread of the backscatter level around a type's figure, truncated at 2 sigma: a wider
#: tail (sigma 0.9 gave 7C draws of 1.5-2.3 1/m) lies beyond the real fits' p90 of 0.4-0.6 1/m
BETA_B_SIGMA = 0.5

#: Veiling light relative to a white diffuser under the same light, drawn log-uniformly in this range.
#: A down-looking camera sees upwelling light, whose ratio to a white surface is the irradiance
#: reflectance of deep water, R ~ 0.33 b_b / a (Gordon et al. 1975): 0.01-0.05 in clear ocean, up to
#: ~0.15 in turbid water; horizontal views see more. The range covers both, not near-white.
VEILING_RATIO_RANGE = (0.03, 0.2)
#: Mean linear albedo of the scene the exposure is metered on (sand and rubble of the simulator, and a
#: typical RGB-D photograph, average 0.3-0.4).
SCENE_ALBEDO = 0.35
#: Range (m) the exposure is metered at unless the caller knows better: a down-looking AUV camera at
#: 3 m altitude, whose rays are ~1.1 times the altitude on average.
NOMINAL_RANGE_M = 3.3

# Veiling-light hue per type (linear RGB, brightest channel 1): blue-green open ocean, green coastal,
# green-brown turbid; scaled by a drawn brightness.
_B_INF_HUE = {
    "I": (0.30, 0.82, 1.00), "IA": (0.32, 0.85, 1.00), "IB": (0.35, 0.88, 1.00), "II": (0.38, 0.92, 1.00),
    "III": (0.42, 0.96, 1.00), "1C": (0.46, 1.00, 0.95), "3C": (0.52, 1.00, 0.85), "5C": (0.58, 1.00, 0.72),
    "7C": (0.72, 1.00, 0.55), "9C": (0.88, 0.95, 0.42),
}


def water_group(name: str) -> str:
    """``"clear"`` (I..III oceanic), ``"coastal"`` (1C, 3C, 5C) or ``"turbid"`` (7C, 9C)."""
    return _GROUPS[canonical_type(name)]


@dataclass(frozen=True)
class WaterParams:
    """One water body for Eq. 1.

    Attributes:
        type_name: the Jerlov type it was drawn from.
        beta_D_coeffs: ``(3, 4)`` per channel ``(a, b, c, d)`` of ``beta_D(z) = a exp(b z) + c exp(d z)``.
        beta_B: ``(3,)`` backscatter coefficient (1/m).
        B_inf: ``(3,)`` veiling light, linear RGB in [0, 1].
        W: ``(3,)`` illumination gain on the scene radiance.
        exposure: the camera's gain, already folded into ``W`` and ``B_inf`` (1: not exposed).
    """

    type_name: str
    beta_D_coeffs: np.ndarray
    beta_B: np.ndarray
    B_inf: np.ndarray
    W: np.ndarray
    exposure: float = 1.0

    def beta_D(self, rng: np.ndarray | float) -> np.ndarray:
        """Direct-signal attenuation (1/m) at range ``rng`` (metres, any shape ``S``) -> ``S + (3,)``."""
        z = np.asarray(rng)
        z = z if z.dtype == np.float32 else z.astype(np.float64)  # float32 in, float32 out
        a, b, c, d = self.beta_D_coeffs.astype(z.dtype).T
        out = np.empty(z.shape + (3,), z.dtype)
        # channel by channel on the range's own shape: a broadcast over a trailing axis of 3 is ~5x slower
        for k in range(3):
            second = c[k] if d[k] == 0 else c[k] * np.exp(d[k] * z)  # d = 0 as drawn: skip a needless exp
            out[..., k] = a[k] * np.exp(b[k] * z) + second
        return out

    def effective_beta(self, rng: np.ndarray | float) -> np.ndarray:
        """The per-pixel ``beta`` of the simplified model (Eq. 6), the L_phys target: ``S + (3,)``.

        It is the beta whose transmission ``exp(-beta z)`` equals Eq. 1's direct transmission
        ``exp(-beta_D(z) z)`` at that range, i.e. ``beta_D(z)`` evaluated per pixel. Eq. 6 then differs from
        Eq. 1 only in the backscatter term (it uses this beta instead of ``beta_B``) and in ``W``, which
        Eq. 6 folds into ``J``.
        """
        return self.beta_D(rng)


def _truncated_normal(rng: np.random.Generator, sigma: float, bound: float = 2.0) -> float:
    """One normal draw of std ``sigma`` redrawn until within ``bound`` sigma (P(redraw) = 4.6%)."""
    while True:
        x = rng.normal(0.0, 1.0)
        if abs(x) <= bound:
            return sigma * x


def sample_water(rng: np.random.Generator, water_type: str | None = None,
                 nominal_range_m: float | None = NOMINAL_RANGE_M) -> WaterParams:
    """Draw one water body around a Jerlov type's figures (``None``: draw the type uniformly first),
    with the camera exposure metered at ``nominal_range_m`` (``expose``; None: unexposed, gain 1)."""
    if water_type is None:
        water_type = list(JERLOV_TYPES)[int(rng.integers(len(JERLOV_TYPES)))]
    water_type = canonical_type(water_type)
    level = JERLOV_TYPES[water_type] * np.exp(rng.normal(0.0, 0.3) + rng.normal(0.0, _LEVEL_CHANNEL_SIGMA))
    decay = _MEDIAN_FIT[:, 1] * np.exp(rng.normal(0.0, 0.2))
    a, c = _MEDIAN_FIT[:, 0], _MEDIAN_FIT[:, 2] * np.exp(rng.normal(0.0, 0.25))
    shape_at_ref = a * np.exp(decay * REFERENCE_RANGE_M) + c
    coeffs = np.stack([a * level / shape_at_ref, decay, c * level / shape_at_ref, np.zeros(3)], axis=1)

    scattering = _BETA_B_GREEN[water_type] * np.exp(_truncated_normal(rng, BETA_B_SIGMA))
    red_ratio = min(RED_BACKSCATTER_CAP, float(np.exp(rng.normal(0.0, 3.5))))
    beta_B = scattering * np.array([red_ratio, 1.0, 1.1 * np.exp(rng.normal(0.0, 0.15))])
    hue = np.asarray(_B_INF_HUE[water_type]) * np.exp(rng.normal(0.0, 0.08, 3))
    W = rng.uniform(0.75, 1.1) * np.exp(rng.normal(0.0, 0.05, 3))
    # the veiling light scales with the same downwelling light as W does
    ratio = np.exp(rng.uniform(*np.log(VEILING_RATIO_RANGE)))
    B_inf = np.clip(ratio * hue * W.mean(), 0.0, 1.0)
    water = WaterParams(water_type, coeffs, np.clip(beta_B, 1e-5, 5.0), B_inf, W)  # Sea-thru's bound 5
    return water if nominal_range_m is None else expose(water, nominal_range_m)


def expected_radiance(water: WaterParams, range_m: float, albedo: float = SCENE_ALBEDO) -> np.ndarray:
    """Mean linear RGB ``(3,)`` Eq. 1 gives for a grey scene of ``albedo`` at ``range_m`` metres."""
    z = float(range_m)
    direct = albedo * water.W * np.exp(-water.beta_D(z) * z)
    return direct + water.B_inf * (1.0 - np.exp(-water.beta_B * z))


def expose(water: WaterParams, nominal_range_m: float = NOMINAL_RANGE_M, albedo: float = SCENE_ALBEDO) -> WaterParams:
    """The water as recorded by a camera metered on a grey scene at ``nominal_range_m`` (then locked).

    The gain ``g`` (``sensor.exposure_gain``) brings the expected frame to middle grey, capped so the
    veiling light (open water) stays below 0.9; it scales ``W`` and ``B_inf``, so the returned fields
    are the ones of the recorded image (``B_inf`` is the veiling light as seen) and ``exposure`` is the
    total gain from the physical draw. Exposing an exposed water re-meters it.
    """
    if not np.isfinite(nominal_range_m) or nominal_range_m <= 0:
        raise MarvoError(f"expose: nominal range {nominal_range_m} m must be positive, e.g. the survey altitude")
    gain = exposure_gain(expected_radiance(water, nominal_range_m, albedo), brightest_linear=water.B_inf)
    return with_gain(water, gain)


def with_gain(water: WaterParams, gain: float) -> WaterParams:
    """The water as recorded with a camera gain ``gain`` on top of its own: ``W`` and ``B_inf`` scaled, the
    total kept in ``exposure`` (lit terms of vehicle lights take ``exposure`` as their gain)."""
    return WaterParams(water.type_name, water.beta_D_coeffs, water.beta_B, water.B_inf * gain, water.W * gain,
                       water.exposure * gain)


def canonical_type(name: str) -> str:
    """The library's spelling of a Jerlov type name given in any case (``"3c"`` -> ``"3C"``)."""
    canonical = str(name).upper()
    if canonical not in JERLOV_TYPES:
        raise MarvoError(f"unknown water type {name!r}; use one of {' '.join(JERLOV_TYPES)} (Jerlov types)")
    return canonical


def transmission(beta: np.ndarray, rng: np.ndarray) -> np.ndarray:
    """``exp(-beta rng)`` per channel: ``beta (S + (3,))`` (``WaterParams.beta_D`` at ``rng``), ``rng (S)`` metres.
    Channel by channel: broadcasting the range over a trailing axis of 3 is several times slower."""
    out = np.empty_like(beta)
    for k in range(3):
        out[..., k] = np.exp(-beta[..., k] * rng)
    return out


def daylight_backscatter(water: WaterParams, rng: np.ndarray) -> np.ndarray:
    """Eq. 1's backscatter ``B_inf (1 - exp(-beta_B rng))`` float32 ``(S + (3,))`` at ranges ``rng (S)`` metres,
    channel by channel (as ``transmission``)."""
    r = np.asarray(rng, np.float32)
    B_inf, beta_B = np.asarray(water.B_inf, np.float32), np.asarray(water.beta_B, np.float32)
    out = np.empty(r.shape + (3,), np.float32)
    for k in range(3):
        out[..., k] = B_inf[k] * (1.0 - np.exp(-beta_B[k] * r))
    return out


def render_underwater(
    rgb_air: np.ndarray,
    rng_m: np.ndarray,
    water: WaterParams,
    noise_rng: np.random.Generator | None = None,
    *,
    srgb: bool = False,
    lit: dict[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """Render in-air RGB through Eq. 1 at metric range ``rng_m``; numpy convenience over the torch model.

    Args:
        rgb_air: ``(H, W, 3)`` float in [0, 1]; linear radiance, or sRGB-encoded when ``srgb`` is true
            (then linearised before the model and the result re-encoded after it).
        rng_m: ``(H, W)`` range along the ray in metres (``camera.depth_to_range``).
        water: one ``WaterParams`` draw, reused for every frame of a sequence or pair.
        noise_rng: draws Poisson-Gaussian sensor noise (``sensor.add_sensor_noise``) when given.
        lit: artificial light (``marvo.sim.lights``), linear and exposed like ``water``: ``direct (H, W, 3)``,
            the in-air radiance the lamps give the scene (attenuated here by the camera path
            ``exp(-beta_D(range) range)`` like the ambient term, but not multiplied by ``W``), and
            ``backscatter (H, W, 3)``, the lit water's radiance, added as it is.

    Returns:
        dict with ``rgb (H, W, 3)`` float in [0, 1] (same encoding as the input; the caller quantises),
        ``beta (H, W, 3)`` the simplified-model target ``water.effective_beta(range)``, ``B_inf (3,)``,
        ``range (H, W)`` metres.
    """
    rgb_air = np.asarray(rgb_air, dtype=np.float32)
    # float32 throughout: ample for an image that ends as 8 or 16 bits, and twice as fast as float64
    rng_m = np.asarray(rng_m, dtype=np.float32)
    if rgb_air.ndim != 3 or rgb_air.shape[2] != 3 or rng_m.shape != rgb_air.shape[:2]:
        raise MarvoError(f"render_underwater: rgb {rgb_air.shape} and range {rng_m.shape} must be (H, W, 3) and (H, W)")
    linear = srgb_to_linear(rgb_air) if srgb else np.clip(rgb_air, 0.0, 1.0)
    per_channel = [np.asarray(v, dtype=np.float32) for v in (water.beta_B, water.B_inf, water.W)]
    # effective_beta(range) is beta_D(range) by definition: one evaluation serves the model and the target
    beta = water.beta_D(rng_m)
    underwater = revised_formation(linear, rng_m, beta, *per_channel)
    if lit is not None:
        t = transmission(beta, rng_m)
        underwater = underwater + np.asarray(lit["direct"], np.float32) * t + np.asarray(lit["backscatter"], np.float32)
    underwater = np.clip(underwater, 0.0, 1.0)
    if noise_rng is not None:
        underwater = add_sensor_noise(underwater, noise_rng)
    if srgb:
        underwater = linear_to_srgb(underwater)
    return {"rgb": underwater, "beta": beta, "B_inf": water.B_inf.copy(), "range": rng_m}
