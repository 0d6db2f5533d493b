"""sRGB transfer curves and the Poisson-Gaussian noise model."""
import numpy as np
import pytest

from marvo.physics.sensor import FULL_WELL_E, READ_NOISE, add_sensor_noise, linear_to_srgb, srgb_to_linear


def test_srgb_known_values_and_round_trip():
    assert srgb_to_linear(0.5) == pytest.approx(0.21404, abs=1e-5)
    assert linear_to_srgb(0.0031308) == pytest.approx(0.04045, abs=1e-5)
    x = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-12)


def test_float32_encoding_matches_the_standards_power_law():
    """The float32 path (exp of the log, for speed) against IEC 61966-2-1 evaluated in float64."""
    x = np.concatenate([np.linspace(0, 1, 100001), np.geomspace(1e-6, 1, 1001)]).astype(np.float32)
    x64 = x.astype(np.float64)
    reference = np.where(x64 <= 0.0031308, 12.92 * x64, 1.055 * x64 ** (1 / 2.4) - 0.055)
    out = linear_to_srgb(x)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, reference, rtol=5e-7, atol=1e-7)


def test_noise_drawn_ahead_gives_the_same_frame_and_a_wrong_shape_is_refused():
    from marvo.errors import MarvoError

    frame = np.random.default_rng(5).random((30, 40, 3), dtype=np.float32)
    inline = add_sensor_noise(frame, np.random.default_rng(9))
    ahead = np.random.default_rng(9).standard_normal(frame.shape, dtype=np.float32)
    np.testing.assert_array_equal(add_sensor_noise(frame, None, normals=ahead), inline)
    with pytest.raises(MarvoError, match="do not match"):
        add_sensor_noise(frame, None, normals=ahead[:, :20])


def test_noise_is_unbiased_with_the_documented_variance():
    level = 0.3
    flat = np.full((200, 200, 3), level)
    noisy = add_sensor_noise(flat, np.random.default_rng(0))
    expected_std = np.sqrt(level / FULL_WELL_E + READ_NOISE**2)
    assert noisy.mean() == pytest.approx(level, abs=3e-4)
    assert noisy.std() == pytest.approx(expected_std, rel=0.03)
    assert noisy.min() >= 0 and noisy.max() <= 1


def test_exposure_gain_meters_to_middle_grey_and_protects_highlights():
    from marvo.physics.sensor import LUMA_WEIGHTS, MIDDLE_GREY, exposure_gain

    scene = np.array([0.05, 0.08, 0.06])
    gain = exposure_gain(scene)
    np.testing.assert_allclose(gain * np.dot(LUMA_WEIGHTS, scene), MIDDLE_GREY)
    assert exposure_gain(scene, brightest_linear=np.array([0.1, 0.45, 0.3])) == pytest.approx(0.9 / 0.45)
    assert exposure_gain(np.zeros(3)) == 20.0  # a black scene: the longest exposure, not infinity
