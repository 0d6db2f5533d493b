"""Lens distortion: the forward models against formulas written out here, and the undistortion as their inverse."""
import numpy as np
import pytest

from marvo.geometry.distortion import LensDistortion

K = np.array([[458.654, 0.0, 367.215], [0.0, 457.296, 248.375], [0.0, 0.0, 1.0]])  # EuRoC cam0
EUROC_RADTAN = [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
FISHEYE = [0.012, -0.004, 0.002, -0.0005]


def _grid():
    u, v = np.meshgrid(np.linspace(0, 752, 25), np.linspace(0, 480, 17))
    return np.c_[u.ravel(), v.ravel()]


def _radtan(xy, k1, k2, p1, p2):
    x, y = xy[:, 0], xy[:, 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2
    return np.c_[x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y]


def _equidistant(xy, k1, k2, k3, k4):
    r = np.linalg.norm(xy, axis=1)
    theta = np.arctan(r)
    theta_d = theta * (1 + k1 * theta ** 2 + k2 * theta ** 4 + k3 * theta ** 6 + k4 * theta ** 8)
    return xy * (theta_d / np.maximum(r, 1e-12))[:, None]


@pytest.mark.parametrize("model, coefficients, formula", [("radtan", EUROC_RADTAN, _radtan),
                                                          ("equidistant", FISHEYE, _equidistant)])
def test_forward_model_matches_the_written_out_formula_and_undistortion_inverts_it(model, coefficients, formula):
    lens = LensDistortion(K, coefficients, model)
    pinhole = _grid()
    xy = (pinhole - K[:2, 2]) / np.diag(K)[:2]
    expected = formula(xy, *coefficients) * np.diag(K)[:2] + K[:2, 2]
    raw = lens.distort(pinhole)
    assert np.abs(raw - expected).max() < 1e-6
    assert np.abs(raw - pinhole).max() > 20.0  # a real lens: tens of pixels at the corners
    assert np.abs(lens.undistort(raw) - pinhole).max() < 1e-6


def test_pinhole_and_zero_radtan_are_identity_but_a_zero_coefficient_fisheye_is_not():
    p = _grid()
    for lens in (LensDistortion(K, [], "none"), LensDistortion(K, [0, 0, 0, 0], "radtan")):
        assert lens.identity and np.array_equal(lens.undistort(p), p)
    fisheye = LensDistortion(K, [0, 0, 0, 0], "equidistant")
    assert not fisheye.identity and np.abs(fisheye.distort(p) - p).max() > 20.0


@pytest.mark.parametrize("model, coefficients", [("kb8", [0, 0, 0, 0]), ("radtan", [0.1, 0.2, 0.3]),
                                                 ("equidistant", [0.1, 0.2, 0.3, 0.4, 0.5]), ("none", [0.1])])
def test_unknown_models_and_wrong_counts_are_refused(model, coefficients):
    with pytest.raises(ValueError):
        LensDistortion(K, coefficients, model)
