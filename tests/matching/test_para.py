"""PARA: Gamma is the physics module's inversion on known fields, heads stay physical, gradients reach
every head, and F~ actually depends on Gamma."""
import numpy as np
import torch

from marvo.matching.para import PARA
from marvo.matching.presets import build_config
from marvo.matching.training import MatcherTraining, pair_to_batch


def _logit(p):
    return float(np.log(p / (1 - p)))


def _para_with_fields(beta, b_inf, conf):
    para = PARA(8, {"hidden": 8, **conf}).eval()
    # heads with zero weights output their bias: the fields become the known constants
    with torch.no_grad():
        for head in (para.beta_head, para.b_inf_head):
            head.weight.zero_()
        para.beta_head.bias.copy_(torch.tensor([_logit(b / para.conf["beta_max"]) for b in beta]))
        para.b_inf_head.bias.copy_(torch.tensor([_logit(b) for b in b_inf]))
    return para


def test_gamma_is_the_linear_light_inversion_of_an_srgb_image():
    """On an sRGB image made by Eq. 6 in linear light from a scene constant over each 8x8 cell, PARA with
    the true fields recovers the linear scene exactly: Gamma is mean_c J / I of the linear values, divided
    by its geometric mean over the image (computed here without the physics room's functions)."""
    from marvo.physics.sensor import linear_to_srgb

    torch.manual_seed(0)
    beta, b_inf = np.array([0.9, 0.35, 0.3]), np.array([0.05, 0.22, 0.3])
    para = _para_with_fields(beta, b_inf, {})
    h, w = 6, 8
    J_cells = torch.rand(1, 3, h, w) * 0.6 + 0.05
    z_cells = torch.rand(1, 1, h, w) * 3 + 1
    J, z = (F_up(x) for x in (J_cells, z_cells))
    t = torch.exp(-torch.tensor(beta).view(1, 3, 1, 1).float() * z)
    I_lin = J * t + torch.tensor(b_inf).view(1, 3, 1, 1).float() * (1 - t)
    with torch.no_grad():
        out = para(torch.randn(1, 8, h, w), linear_to_srgb(I_lin), z_gt=z_cells)
    Ic = I_lin[:, :, ::8, ::8]
    assert torch.allclose(out["image_c"], Ic, atol=2e-5)  # decoded, then averaged: exact on constant cells
    raw = (J_cells / (Ic + para.conf["gamma_eps"])).mean(1, keepdim=True).double().numpy()[0, 0]
    expected = np.clip(raw / np.exp(np.log(raw).mean()), para.conf["gamma_min"], para.conf["gamma_max"])
    assert np.allclose(out["gamma"][0, 0].double().numpy(), expected, rtol=1e-3)
    assert raw.mean() > 1.5 and np.ptp(expected) > 0.5  # far from identity and far from uniform
    # the same image read as sRGB values (the first shipped weights' physics) gives another Gamma
    old = _para_with_fields(beta, b_inf, {"physics": "srgb-absolute", "gamma_max": 1e6})
    with torch.no_grad():
        g_old = old(torch.randn(1, 8, h, w), linear_to_srgb(I_lin), z_gt=z_cells)["gamma"][0, 0].double().numpy()
    assert np.abs(g_old / raw - 1).max() > 0.1


def F_up(x):
    return torch.nn.functional.interpolate(x, scale_factor=8, mode="nearest")


def test_head_ranges_cover_the_targets():
    """The beta and B_inf heads can reach what L_phys asks of them: beta_D at every range the training
    pairs hold (1 m and beyond) for draws of every Jerlov type, and every draw's veiling light; the depth
    proxy covers the ranges of the training scenes."""
    from marvo.physics.water import JERLOV_TYPES, sample_water

    c = PARA(8, {"hidden": 8}).conf
    rng = np.random.default_rng(1)
    ranges = np.array([1.0, 1.5, 2.0, 4.0, 8.0, 15.0])
    betas, b_infs = [], []
    for t in JERLOV_TYPES:
        for _ in range(100):
            w = sample_water(rng, t)
            betas.append(w.beta_D(ranges).max())
            b_infs.append(w.B_inf.max())
    assert max(betas) < c["beta_max"], f"beta_D reaches {max(betas):.1f} 1/m at >= 1 m; beta_max {c['beta_max']}"
    assert max(b_infs) < 1.0
    assert c["z_min"] <= 1.0 and c["z_max"] >= 8.0 * 1.3  # planar pairs fly at 1-8 m, tilted up to 25 deg


def test_fields_are_physical_and_shapes_follow_the_grid():
    para = PARA(16, {"hidden": 8})
    out = para(torch.randn(2, 16, 5, 7) * 10, torch.rand(2, 3, 40, 56))
    assert out["beta"].shape == (2, 3, 5, 7) and out["B_inf"].shape == (2, 3, 5, 7)
    assert out["z"].shape == (2, 1, 5, 7) and out["gamma"].shape == (2, 1, 5, 7)
    assert out["feat"].shape == (2, 16, 5, 7) and out["feat"].dtype == torch.float32
    c = para.conf
    assert (out["beta"] > 0).all() and (out["beta"] < c["beta_max"]).all()
    assert (out["B_inf"] > 0).all() and (out["B_inf"] < 1).all()
    assert (out["z"] >= c["z_min"]).all() and (out["z"] <= c["z_max"]).all()
    assert (out["gamma"] >= c["gamma_min"]).all() and (out["gamma"] <= c["gamma_max"]).all()


def test_corrected_features_depend_on_gamma():
    # a per-cell LayerNorm over channels would divide a scalar Gamma(x) out; ours must not
    para = PARA(16, {"hidden": 8}).eval()
    feat = torch.randn(1, 16, 6, 8)
    g1 = torch.ones(1, 1, 6, 8)
    g2 = torch.rand(1, 1, 6, 8) * 3
    assert not torch.allclose(para.feature_norm(g1 * feat), para.feature_norm(g2 * feat), atol=1e-3)


def test_gradient_reaches_every_para_head(planar_pairs, tiny_conf):
    torch.manual_seed(0)
    trainer = MatcherTraining(tiny_conf)
    losses, _ = trainer.compute_losses(pair_to_batch(planar_pairs))
    losses["total"].backward()
    para = trainer.model.para
    for name, module in [("beta", para.beta_head), ("B_inf", para.b_inf_head), ("z", para.z_head),
                         ("shared", para.shared[0]), ("image_norm", para.image_norm),
                         ("cell_fields", para.cell_fields), ("image_fields", para.image_fields[2])]:
        g = module.weight.grad
        assert g is not None and torch.isfinite(g).all() and g.abs().sum() > 0, name
    assert set(losses) >= {"coarse", "fine", "match", "photo", "phys", "beta", "b_inf", "z", "total"}


def test_physical_fields_keep_the_matching_loss_off_the_heads(planar_pairs, tiny_conf):
    """With ``physical_fields`` the matching loss trains the matcher but not PARA's field heads (Gamma is
    formed from the detached fields), while L_phys still reaches them; without it both do."""
    def head_grads(physical: bool, term: str) -> tuple[float, float]:
        torch.manual_seed(0)
        trainer = MatcherTraining(tiny_conf, {"physical_fields": physical})
        losses, _ = trainer.compute_losses(pair_to_batch(planar_pairs))
        losses[term].backward()
        para = trainer.model.para
        heads = sum(float(m.weight.grad.abs().sum()) for m in (para.beta_head, para.b_inf_head) if m.weight.grad is not None)
        transformer = next(p for n, p in trainer.model.named_parameters() if n.startswith("loftr_coarse."))
        return heads, float(transformer.grad.abs().sum()) if transformer.grad is not None else 0.0

    heads, matcher = head_grads(True, "match")
    assert heads == 0.0 and matcher > 0
    assert head_grads(True, "phys")[0] > 0
    assert head_grads(False, "match")[0] > 0


def _fit_veiling_light(field_inputs: str, steps: int = 400) -> tuple[float, float]:
    """PARA trained alone (Adam, train mode, batch norms on each pair's own statistics, as in training) to
    predict B_inf = a water colour that differs from pair to pair and is constant within it. Each pair is
    one texture seen through one water: I = J t + B_inf (1 - t). Returns the held-out L1 of B_inf and the
    L1 of the best constant guess (the mean colour)."""
    from marvo.physics.sensor import linear_to_srgb

    torch.manual_seed(0)
    para = PARA(8, {"hidden": 16, "field_inputs": field_inputs})
    opt = torch.optim.Adam(para.parameters(), lr=1e-2)

    def pair(gen):
        water = torch.rand(1, 3, 1, 1, generator=gen) * 0.4 + 0.05
        J = torch.rand(2, 3, 48, 64, generator=gen) * 0.5
        t = torch.exp(-torch.rand(2, 1, 48, 64, generator=gen) * 2 - 0.2)
        feat = torch.randn(2, 8, 6, 8, generator=gen)
        return feat, linear_to_srgb(J * t + water * (1 - t)), water

    gen = torch.Generator().manual_seed(1)
    for _ in range(steps):
        feat, image, water = pair(gen)
        loss = (para.predict_fields(feat, image)["B_inf"] - water).abs().mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    test = torch.Generator().manual_seed(2)
    errors, waters = [], []
    with torch.no_grad():
        for _ in range(20):
            feat, image, water = pair(test)
            errors.append(float((para.predict_fields(feat, image)["B_inf"] - water).abs().mean()))
            waters.append(water.flatten())
    waters = torch.stack(waters)
    return float(np.mean(errors)), float((waters - waters.mean(0)).abs().mean())


def test_absolute_field_inputs_let_the_heads_read_the_waters_colour():
    """With phi_sh alone (``field_inputs: normalised``), the batch norms remove each pair's overall colour,
    so the veiling light can be learnt no better than the constant guess; the absolute paths learn it."""
    absolute, constant = _fit_veiling_light("absolute")
    normalised, _ = _fit_veiling_light("normalised")
    assert normalised > 0.7 * constant, (normalised, constant)
    assert absolute < 0.4 * constant, (absolute, constant)


def test_para_is_under_five_percent_of_loftr_small():
    from marvo.matching.para_loftr import PARALoFTR

    marvo = PARALoFTR(build_config("small", "marvo"))
    loftr = PARALoFTR(build_config("small", "loftr"))
    assert loftr.num_parameters("para") == 0
    assert marvo.num_parameters() - loftr.num_parameters() == marvo.num_parameters("para")
    assert marvo.num_parameters("para") < 0.05 * loftr.num_parameters()
    assert 1.8e6 < marvo.num_parameters() < 3.0e6
