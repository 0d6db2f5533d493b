import numpy as np

from marvo.sim.noise import catmull_rom_upsample, fbm, hash2, value_noise
from marvo.sim.texture import DETAIL_LAYERS, detail_multiplier, detail_pyramid, sample_periodic


def test_value_noise_is_deterministic_bounded_and_continuous():
    x = np.linspace(-50.0, 50.0, 5001)
    y = np.full_like(x, 3.7)
    a, b = value_noise(x, y, 1), value_noise(x, y, 1)
    assert np.array_equal(a, b)
    assert np.abs(a).max() <= 1.0
    assert not np.allclose(a, value_noise(x, y, 2))
    # continuity: a 0.02-cell step never jumps (slope of quintic-faded value noise is bounded by ~3.75)
    assert np.abs(np.diff(a)).max() < 0.02 * 4.0


def test_hash_spreads_neighbouring_cells():
    ix, iy = np.meshgrid(np.arange(64), np.arange(64))
    h = hash2(ix, iy, 0).astype(np.float64) / 2**32
    assert 0.45 < h.mean() < 0.55
    assert abs(np.corrcoef(h[:, :-1].ravel(), h[:, 1:].ravel())[0, 1]) < 0.05


def test_fbm_normalised():
    x, y = np.meshgrid(np.linspace(0, 100, 200), np.linspace(0, 100, 200))
    f = fbm(x, y, 4, wavelength=10.0, octaves=4)
    assert np.abs(f).max() <= 1.0 and f.std() > 0.1


def test_catmull_rom_upsampling_reproduces_linear_fields():
    factor, n = 4, 32
    coarse_pos = factor * np.arange(-1, n // factor + 2)
    X, Y = np.meshgrid(coarse_pos, coarse_pos)
    fine = catmull_rom_upsample(2.0 * X - 0.5 * Y + 1.0, factor, n)
    fx, fy = np.meshgrid(np.arange(n), np.arange(n))
    np.testing.assert_allclose(fine, 2.0 * fx - 0.5 * fy + 1.0, atol=1e-9)


def test_detail_photographs_are_seamless_with_mean_one():
    for name, _, _ in DETAIL_LAYERS:
        level0 = detail_pyramid(name)[0]
        assert level0.shape == (1024, 1024)
        assert abs(level0.mean() - 1.0) < 1e-3
        u = np.array([3.3, 500.25]); v = np.array([7.5, 1000.5])
        np.testing.assert_allclose(sample_periodic(level0, u, v), sample_periodic(level0, u + 1024, v - 2048), rtol=1e-6)


def test_grain_texture_is_seamless_with_mean_one():
    level0 = detail_pyramid("grain")[0]
    assert level0.shape == (1024, 1024) and abs(level0.mean() - 1.0) < 1e-3 and level0.min() > 0
    # periodic by construction (Fourier-filtered): the wrap-around step is no larger than an inner step
    assert np.abs(level0[0] - level0[-1]).mean() < 1.5 * np.abs(level0[1] - level0[0]).mean()
    assert np.abs(level0[:, 0] - level0[:, -1]).mean() < 1.5 * np.abs(level0[:, 1] - level0[:, 0]).mean()


def test_bare_sand_has_grain_but_less_contrast_than_rocks():
    rng = np.random.default_rng(0)
    x, y = (rng.uniform(0, 3, 4000).astype(np.float32) for _ in range(2))
    weights = np.zeros((x.size, len(DETAIL_LAYERS)), np.float32)
    sand = np.log(detail_multiplier(weights, x, y, 0.0125))
    weights[:, 0] = 0.9  # gravel on rocks, as the scene paints them
    rock = np.log(detail_multiplier(weights, x, y, 0.0125))
    assert 0.08 < sand.std() < rock.std()
    again = np.log(detail_multiplier(np.zeros_like(weights), x, y, 0.0125))
    np.testing.assert_array_equal(sand, again)  # a pure function of the ground point
