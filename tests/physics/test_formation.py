"""Eq. 1, 6, 7, 8: round trips, limits, gradients and a hand computation of Gamma."""
import numpy as np
import pytest
import torch

from marvo.errors import MarvoError
from marvo.physics.formation import (
    MAX_OPTICAL_DEPTH, gamma_mask, invert_formation, revised_formation, simplified_formation,
)


def _close(a, b, atol=1e-12):
    # numpy's check: torch.testing.assert_close spends seconds importing on its first call
    np.testing.assert_allclose(a.detach().cpu().numpy(), b.detach().cpu().numpy(), rtol=0, atol=atol)


def _scene(b=2, h=5, w=7, seed=0, dtype=torch.float64, device="cpu"):
    g = torch.Generator().manual_seed(seed)
    J = torch.rand(b, 3, h, w, generator=g, dtype=dtype)
    z = 0.5 + 9.5 * torch.rand(b, 1, h, w, generator=g, dtype=dtype)
    beta = 0.02 + 0.8 * torch.rand(b, 3, h, w, generator=g, dtype=dtype)
    B_inf = torch.rand(b, 3, 1, 1, generator=g, dtype=dtype)
    return tuple(t.to(device) for t in (J, z, beta, B_inf))


def test_inversion_recovers_J_where_transmission_is_not_negligible(device):
    J, z, beta, B_inf = _scene(device=device)
    I = simplified_formation(J, z, beta, B_inf)
    J_hat = invert_formation(I, z, beta, B_inf)
    recoverable = (beta * z < MAX_OPTICAL_DEPTH).expand_as(J)
    assert recoverable.float().mean() > 0.5
    _close(J_hat[recoverable], J[recoverable], atol=1e-10)


def test_inversion_stays_finite_at_long_range(device):
    J, _, beta, B_inf = _scene(device=device)
    z = torch.full((2, 1, 5, 7), 1e4, dtype=torch.float64, device=device)
    I = simplified_formation(J, z, beta, B_inf)
    J_hat = invert_formation(I, z, beta, B_inf)
    assert torch.isfinite(J_hat).all()
    # the clamp bounds the gain on (I - backscatter) by exp(MAX_OPTICAL_DEPTH)
    assert J_hat.abs().max() <= np.exp(MAX_OPTICAL_DEPTH) * 2
    # an unphysical negative beta (an untrained head) gives J_hat = I, not inf * 0
    assert torch.equal(invert_formation(I, z, -beta, B_inf), I)


def test_revised_model_limits_and_reduction_to_the_simplified_model(device):
    J, z, beta, B_inf = _scene(device=device)
    W = torch.tensor([0.9, 1.0, 1.1], dtype=torch.float64, device=device).view(1, 3, 1, 1)
    zero = torch.zeros_like(z)
    _close(revised_formation(J, zero, beta, beta, B_inf, W), J * W)
    far = torch.full_like(z, 1e4)
    _close(revised_formation(J, far, beta, beta, B_inf, W), B_inf.expand_as(J))
    _close(revised_formation(J, z, beta, beta, B_inf), simplified_formation(J, z, beta, B_inf))


def test_gradients_reach_beta_B_inf_and_z_through_gamma(device):
    J, z, beta, B_inf = _scene(b=1, h=2, w=3, device=device)
    I = simplified_formation(J, z, beta, B_inf).detach()
    B_pix = B_inf.expand(1, 3, 2, 3).clone()

    def gamma_of(beta_, B_, z_):
        return gamma_mask(I, invert_formation(I, z_, beta_, B_))

    inputs = tuple(t.clone().requires_grad_(True) for t in (beta, B_pix, z))
    assert torch.autograd.gradcheck(gamma_of, inputs, eps=1e-6, atol=1e-5)
    gamma_of(*inputs).sum().backward()
    for t in inputs:
        assert t.grad is not None and t.grad.abs().sum() > 0


def test_revised_model_is_differentiable_in_every_input(device):
    J, z, beta_D, B_inf = _scene(b=1, h=2, w=2, device=device)
    beta_B = 0.5 * beta_D.detach().clone()
    W = torch.tensor([0.9, 1.0, 1.1], dtype=torch.float64, device=device).view(1, 3, 1, 1)
    inputs = tuple(t.clone().requires_grad_(True) for t in (J, z, beta_D, beta_B, B_inf, W))
    assert torch.autograd.gradcheck(revised_formation, inputs, eps=1e-6, atol=1e-5)


def test_gamma_equals_eq8_by_hand(device):
    I = torch.tensor([0.2, 0.4, 0.0], dtype=torch.float64, device=device).view(1, 3, 1, 1)
    J_hat = torch.tensor([0.3, 0.2, 0.5], dtype=torch.float64, device=device).view(1, 3, 1, 1)
    eps = 1e-3
    by_hand = (0.3 / 0.201 + 0.2 / 0.401 + 0.5 / 0.001) / 3.0
    gamma = gamma_mask(I, J_hat, eps=eps)
    assert gamma.shape == (1, 1, 1, 1)
    assert gamma.item() == pytest.approx(by_hand, rel=1e-12)


def test_numpy_path_matches_torch_path_in_image_layout():
    J, z, beta, B_inf = _scene(b=1)
    I_t = simplified_formation(J, z, beta, B_inf)
    I_n = simplified_formation(J[0].permute(1, 2, 0).numpy(), z[0, 0].numpy(),
                               beta[0].permute(1, 2, 0).numpy(), B_inf.view(3).numpy())
    assert I_n.shape == (5, 7, 3)
    np.testing.assert_allclose(I_n, I_t[0].permute(1, 2, 0).numpy(), atol=1e-12)
    g = gamma_mask(I_n, I_n)
    assert g.shape == (5, 7)


def test_float32_numpy_inputs_compute_in_float32():
    J = np.random.default_rng(0).random((4, 4, 3), dtype=np.float32)
    z = np.full((4, 4), 2.0, np.float32)
    out = simplified_formation(J, z, np.full(3, 0.1, np.float32), np.full(3, 0.5, np.float32))
    assert out.dtype == np.float32


def test_bad_shapes_and_eps_raise_marvo_error():
    J, z, beta, B_inf = _scene()
    with pytest.raises(MarvoError, match=r"\(B, 3, H, W\)"):
        simplified_formation(J[:, :2], z, beta[:, :2], B_inf[:, :2])
    with pytest.raises(MarvoError, match="range map"):
        simplified_formation(np.zeros((4, 4, 3)), np.zeros((4, 4, 2)), np.zeros(3), np.zeros(3))
    with pytest.raises(MarvoError, match="eps"):
        gamma_mask(J, J, eps=0.0)
