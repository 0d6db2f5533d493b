"""The Jerlov library and the sampling of water parameters against the real-photo fits of water.md."""
import numpy as np
import pytest

from marvo.errors import MarvoError
from marvo.physics.formation import revised_formation, simplified_formation
from marvo.physics.water import (
    JERLOV_TYPES, REFERENCE_RANGE_M, fit_through_medians, render_underwater, sample_water, water_group,
)

# water.md: per-metre transmittance Nrer (UWCNN's Jerlov table)
NRER = {"I": (0.805, 0.961, 0.982), "IA": (0.804, 0.955, 0.975), "IB": (0.830, 0.950, 0.968),
        "II": (0.800, 0.925, 0.940), "III": (0.750, 0.885, 0.890), "1C": (0.750, 0.885, 0.875),
        "3C": (0.710, 0.820, 0.800), "5C": (0.670, 0.730, 0.670), "7C": (0.620, 0.610, 0.500),
        "9C": (0.550, 0.460, 0.290)}
# water.md: Sea-thru fits on 107 real photo sets, (p10, p90) per channel R, G, B
BETA_D_2M = [(0.32, 1.26), (0.15, 1.02), (0.17, 0.96)]
BETA_D_MEDIAN = {7.0: (0.155, 0.097, 0.102), 12.0: (0.09, 0.06, 0.06)}
BETA_B = [(0.0008, 0.60), (0.02, 0.40), (0.03, 0.34)]


@pytest.fixture(scope="module")
def draws():
    rng = np.random.default_rng(12345)
    return [sample_water(rng) for _ in range(3000)]


def test_all_ten_types_match_minus_log_transmittance():
    assert list(JERLOV_TYPES) == ["I", "IA", "IB", "II", "III", "1C", "3C", "5C", "7C", "9C"]
    for name, nrer in NRER.items():
        np.testing.assert_allclose(JERLOV_TYPES[name], -np.log(nrer), atol=1.5e-3)
        assert water_group(name) in {"clear", "coastal", "turbid"}
    with pytest.raises(ValueError):
        JERLOV_TYPES["I"][0] = 1.0  # read-only: the table is shared by every draw
    assert [water_group(t) for t in ("I", "III", "1C", "5C", "7C", "9C")] == \
        ["clear", "clear", "coastal", "coastal", "turbid", "turbid"]


def test_type_names_are_case_insensitive():
    assert sample_water(np.random.default_rng(0), "ia").type_name == "IA"
    assert water_group("9c") == "turbid"


def test_unknown_type_lists_the_valid_names():
    with pytest.raises(MarvoError, match="I IA IB II III 1C 3C 5C 7C 9C"):
        sample_water(np.random.default_rng(0), "muddy")
    with pytest.raises(MarvoError, match="unknown water type"):
        water_group("2C")


def test_draws_cover_the_real_photo_percentiles(draws):
    beta_2m = np.array([w.beta_D(2.0) for w in draws])
    beta_B = np.array([w.beta_B for w in draws])
    for c in range(3):
        p10, p90 = np.percentile(beta_2m[:, c], [10, 90])
        assert p10 <= BETA_D_2M[c][0] and p90 >= BETA_D_2M[c][1]
        p10, p90 = np.percentile(beta_B[:, c], [10, 90])
        assert p10 <= BETA_B[c][0] and p90 >= BETA_B[c][1]
    for z, medians in BETA_D_MEDIAN.items():
        p10, p90 = np.percentile([w.beta_D(z) for w in draws], [10, 90], axis=0)
        assert np.all(p10 <= medians) and np.all(p90 >= medians)
    # the veiling light as recorded (exposure folded in) stays below white: open water never saturates,
    # unlike the fits' green/blue median ~1.0, which sit on Sea-thru's bound (docs/physics.md)
    B_inf = np.array([w.B_inf for w in draws])
    assert B_inf.min() >= 0 and B_inf.max() <= 0.9 + 1e-9
    lo = np.percentile(B_inf, 10, axis=0)
    assert lo[0] < 0.2 and lo[1] <= 0.32 and lo[2] <= 0.29


def test_beta_B_tail_is_truncated_at_two_sigma():
    for name in ("7C", "9C"):
        rng = np.random.default_rng(4)
        green = np.array([sample_water(rng, name).beta_B[1] for _ in range(400)])
        spread = np.log(green / np.median(green))
        assert spread.max() <= 2 * 0.5 + 0.05 and spread.min() >= -2 * 0.5 - 0.05
        assert 0.3 < spread.std() < 0.55


def test_exposure_meters_the_nominal_scene_to_middle_grey():
    from marvo.physics.sensor import LUMA_WEIGHTS, MIDDLE_GREY
    from marvo.physics.water import expected_radiance, expose

    for name in ("I", "3C", "9C"):
        raw = sample_water(np.random.default_rng(11), name, nominal_range_m=None)
        assert raw.exposure == 1.0
        seen = expose(raw, 3.0)
        gain = seen.exposure
        np.testing.assert_allclose(seen.W, raw.W * gain)
        np.testing.assert_allclose(seen.B_inf, raw.B_inf * gain)
        luma = float(np.dot(LUMA_WEIGHTS, expected_radiance(seen, 3.0)))
        capped = np.isclose(seen.B_inf.max(), 0.9)
        assert np.isclose(luma, MIDDLE_GREY) or (capped and luma < MIDDLE_GREY)
        # an exposed draw is the physical one times the gain: same seed, same water
        again = sample_water(np.random.default_rng(11), name, nominal_range_m=3.0)
        np.testing.assert_allclose(again.B_inf, seen.B_inf)
    with pytest.raises(MarvoError, match="nominal range"):
        expose(raw, -1.0)


def test_median_fit_passes_through_the_sea_thru_medians():
    fit = fit_through_medians()
    for z, medians in {2.0: (0.61, 0.34, 0.36), **BETA_D_MEDIAN}.items():
        np.testing.assert_allclose(fit[:, 0] * np.exp(fit[:, 1] * z) + fit[:, 2], medians, rtol=1e-9)
    assert np.all(fit[:, 1] < 0) and np.all(fit[:, 2] > 0)
    with pytest.raises(MarvoError, match="equally spaced"):
        fit_through_medians({1.0: (1, 1, 1), 2.0: (0.5, 0.5, 0.5), 7.0: (0.2, 0.2, 0.2)})


def test_beta_D_decreases_with_range_and_matches_jerlov_at_the_reference_range():
    for name, beta in JERLOV_TYPES.items():
        rng = np.random.default_rng(7)
        ws = [sample_water(rng, name) for _ in range(300)]
        assert all(w.type_name == name for w in ws)
        at_ref = np.median([w.beta_D(REFERENCE_RANGE_M) for w in ws], axis=0)
        np.testing.assert_allclose(at_ref, beta, rtol=0.12)
        profile = ws[0].beta_D(np.array([1.0, 2.0, 7.0, 12.0]))
        assert profile.shape == (4, 3) and np.all(np.diff(profile, axis=0) < 0)


def test_turbid_types_attenuate_and_scatter_more_than_clear(draws):
    mean_beta = {t: np.mean([w.beta_D(3.0).mean() for w in draws if w.type_name == t]) for t in JERLOV_TYPES}
    mean_scatter = {t: np.median([w.beta_B[1] for w in draws if w.type_name == t]) for t in JERLOV_TYPES}
    clear = [t for t in JERLOV_TYPES if water_group(t) == "clear"]
    turbid = [t for t in JERLOV_TYPES if water_group(t) == "turbid"]
    assert min(mean_beta[t] for t in turbid) > max(mean_beta[t] for t in clear)
    assert min(mean_scatter[t] for t in turbid) > max(mean_scatter[t] for t in clear)
    assert mean_beta["I"] < mean_beta["3C"] < mean_beta["9C"]


def test_veiling_light_colour_is_plausible_for_the_type(draws):
    for group in ("clear", "coastal", "turbid"):
        r, g, b = np.median([w.B_inf for w in draws if water_group(w.type_name) == group], axis=0)
        if group == "clear":
            assert b > r and g > r  # blue-green
        elif group == "coastal":
            assert g >= b and g > r  # green
        else:
            assert g > b and r > b  # green-brown


def test_one_seed_one_draw():
    a, b = sample_water(np.random.default_rng(3), "5C"), sample_water(np.random.default_rng(3), "5C")
    np.testing.assert_array_equal(a.beta_D_coeffs, b.beta_D_coeffs)
    np.testing.assert_array_equal(a.B_inf, b.B_inf)


def test_effective_beta_reproduces_the_direct_attenuation_of_eq1():
    water = sample_water(np.random.default_rng(0), "3C")
    J = np.random.default_rng(1).random((6, 8, 3))
    rng_m = np.random.default_rng(2).uniform(0.5, 12.0, (6, 8))
    beta = water.effective_beta(rng_m)
    assert beta.shape == (6, 8, 3)
    no_backscatter = np.zeros(3)
    direct_eq1 = revised_formation(J, rng_m, water.beta_D(rng_m), water.beta_B, no_backscatter)
    direct_eq6 = simplified_formation(J, rng_m, beta, no_backscatter)
    np.testing.assert_allclose(direct_eq6, direct_eq1, rtol=1e-12)


def test_render_underwater_outputs_and_noise():
    water = sample_water(np.random.default_rng(0), "1C")
    rgb = np.random.default_rng(1).random((12, 16, 3))
    rng_m = np.full((12, 16), 4.0)
    clean = render_underwater(rgb, rng_m, water)
    assert clean["rgb"].shape == (12, 16, 3) and clean["beta"].shape == (12, 16, 3)
    assert clean["B_inf"].shape == (3,) and clean["range"].shape == (12, 16)
    assert 0 <= clean["rgb"].min() and clean["rgb"].max() <= 1
    expected = revised_formation(rgb, rng_m, water.beta_D(rng_m), water.beta_B, water.B_inf, water.W)
    np.testing.assert_allclose(clean["rgb"], np.clip(expected, 0, 1), atol=1e-6)
    noisy = render_underwater(rgb, rng_m, water, noise_rng=np.random.default_rng(5))
    residual = noisy["rgb"] - clean["rgb"]
    assert 0.002 < residual.std() < 0.03 and abs(residual.mean()) < 0.003
    srgb = render_underwater(rgb, rng_m, water, srgb=True)["rgb"]
    assert 0 <= srgb.min() and srgb.max() <= 1 and srgb.mean() > clean["rgb"].mean()
    with pytest.raises(MarvoError, match="render_underwater"):
        render_underwater(rgb, rng_m[:5], water)
