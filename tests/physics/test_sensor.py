"""sRGB transfer curves and the Poisson-Gaussian noise model."""
import numpy as np
import pytest

from marvo.physics.sensor import FULL_WELL_E, READ_NOISE, add_sensor_noise, linear_to_srgb, srgb_to_linear


def test_srgb_known_values_and_round_trip():
    assert srgb_to_linear(0.5) == pytest.approx(0.21404, abs=1e-5)
    assert linear_to_srgb(0.0031308) == pytest.approx(0.04045, abs=1e-5)
    x = np.linspace(0, 1, 1001)
    np.testing.assert_allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-12)


def test_noise_is_unbiased_with_the_documented_variance():
    level = 0.3
    flat = np.full((200, 200, 3), level)
    noisy = add_sensor_noise(flat, np.random.default_rng(0))
    expected_std = np.sqrt(level / FULL_WELL_E + READ_NOISE**2)
    assert noisy.mean() == pytest.approx(level, abs=3e-4)
    assert noisy.std() == pytest.approx(expected_std, rel=0.03)
    assert noisy.min() >= 0 and noisy.max() <= 1
