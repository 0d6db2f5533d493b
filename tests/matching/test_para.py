"""PARA: Gamma is the physics module's inversion on known fields, heads stay physical, gradients reach
every head, and F~ actually depends on Gamma."""
import numpy as np
import torch

from marvo.matching.para import PARA
from marvo.matching.presets import build_config
from marvo.matching.training import MatcherTraining, pair_to_batch
from marvo.physics.formation import simplified_formation


def _logit(p):
    return float(np.log(p / (1 - p)))


def test_gamma_matches_an_independent_inversion_on_known_fields():
    torch.manual_seed(0)
    para = PARA(8, {"hidden": 8, "gamma_min": 0.0, "gamma_max": 1e6}).eval()
    beta = np.array([0.4, 0.15, 0.1])
    b_inf = np.array([0.1, 0.45, 0.55])
    # heads with zero weights output their bias: the fields become the known constants
    with torch.no_grad():
        for head in (para.beta_head, para.b_inf_head):
            head.weight.zero_()
        para.beta_head.bias.copy_(torch.tensor([_logit(b / para.conf["beta_max"]) for b in beta]))
        para.b_inf_head.bias.copy_(torch.tensor([_logit(b) for b in b_inf]))
    h, w = 6, 8
    J = torch.rand(1, 3, h * 8, w * 8) * 0.8 + 0.1
    z = torch.full((1, 1, h * 8, w * 8), 3.0)
    I = simplified_formation(J, z, torch.tensor(beta).view(1, 3, 1, 1).float(), torch.tensor(b_inf).view(1, 3, 1, 1).float())
    with torch.no_grad():
        out = para(torch.randn(1, 8, h, w), I, z_gt=torch.full((1, 1, h, w), 3.0))
    # the image PARA sees is I resized to the grid; invert it by hand with the known fields
    Ic = out["image_c"][0].permute(1, 2, 0).double().numpy()
    t = np.exp(-beta * 3.0)
    J_hat = (Ic - b_inf * (1 - t)) / t
    gamma = (J_hat / (Ic + para.conf["gamma_eps"])).mean(-1)
    assert np.allclose(out["beta"][0, :, 0, 0].numpy(), beta, atol=1e-5)
    assert np.allclose(out["gamma"][0, 0].double().numpy(), gamma, rtol=1e-4, atol=1e-4)
    assert gamma.mean() > 1.2  # the correction is far from identity: the test is not trivially 1 == 1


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
                         ("shared", para.shared[0]), ("image_norm", para.image_norm)]:
        g = module.weight.grad
        assert g is not None and torch.isfinite(g).all() and g.abs().sum() > 0, name
    assert set(losses) >= {"coarse", "fine", "match", "photo", "phys", "beta", "b_inf", "z", "total"}


def test_para_is_under_five_percent_of_loftr_small():
    from marvo.matching.para_loftr import PARALoFTR

    marvo = PARALoFTR(build_config("small", "marvo"))
    loftr = PARALoFTR(build_config("small", "loftr"))
    assert loftr.num_parameters("para") == 0
    assert marvo.num_parameters() - loftr.num_parameters() == marvo.num_parameters("para")
    assert marvo.num_parameters("para") < 0.05 * loftr.num_parameters()
    assert 1.8e6 < marvo.num_parameters() < 3.0e6
