"""Shapes, normalisation and reproducibility of every model variant."""

import pytest
import torch

from rpo_framework.learning.models import GATCVAE, MODEL_VARIANTS, IndepGATCVAE, PointNetCVAE, build_model

TINY = {"joint_mask": {"latent": 16, "hidden": 32, "layers": 2},
        "joint_trans": {"latent": 16, "hidden": 32, "layers": 2},
        "indep_mask": {"latent": 8, "hidden": 32, "layers": 2},
        "pointnet": {"latent": 16, "hidden": 32}}
B, N = 4, 100


def batch(n_arms, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(B, N, 6, generator=g) * 0.05
    return x, torch.randn(B, 7, generator=g), torch.randn(B, n_arms, 7, generator=g), (torch.rand(B, N, generator=g) > 0.8)


def unit_quats(t):
    return torch.allclose(t[..., 3:].norm(dim=-1), torch.ones(t.shape[:-1]), atol=1e-5)


@pytest.mark.parametrize("variant", sorted(MODEL_VARIANTS))
@pytest.mark.parametrize("n_arms", [1, 2])
def test_forward_and_sample_shapes(variant, n_arms):
    model = build_model(variant, n_arms, **TINY[variant])
    x, T_o, T_pc, mask = batch(n_arms)
    out = model(x, T_o, T_pc, mask)
    P = 1 if variant == "pointnet" else N
    L = model.latent_channels
    assert out["T_o"].shape == (B, 7) and out["T_pc"].shape == (B, P, n_arms, 7)
    assert out["mu"].shape == out["logvar"].shape == out["z"].shape == (B, L)
    assert ("mask_logits" in out) == (variant != "joint_trans") == model.has_mask
    if model.has_mask:
        assert out["mask_logits"].shape == (B, N)
    assert unit_quats(out["T_o"]) and unit_quats(out["T_pc"])

    s = model.sample(x[0], 5, torch.Generator().manual_seed(1))
    assert s["T_o"].shape == (5, 7) and s["T_pc"].shape == (5, P, n_arms, 7) and s["z"].shape == (5, L)
    assert unit_quats(s["T_o"]) and unit_quats(s["T_pc"])
    if model.has_mask:
        assert s["mask"].shape == (5, N) and 0 <= s["mask"].min() and s["mask"].max() <= 1
    else:
        assert "mask" not in s


def test_sampling_is_reproducible_and_accepts_latents():
    model = build_model("joint_mask", 2, **TINY["joint_mask"])
    x = batch(2)[0]
    a = model.sample(x[0], 3, torch.Generator().manual_seed(7))
    b = model.sample(x[0], 3, torch.Generator().manual_seed(7))
    assert torch.equal(a["T_pc"], b["T_pc"]) and torch.equal(a["z"], b["z"])
    c = model.sample(x[:3], a["z"])  # one cloud per latent, given latents
    assert torch.allclose(c["T_o"][0], model.sample(x[0], a["z"][:1])["T_o"][0], atol=1e-6)
    with pytest.raises(ValueError):
        model.sample(x[:2], 3)
    with pytest.raises(ValueError):
        model.sample(x[0], torch.zeros(2, 5))


def test_training_mode_samples_the_posterior_eval_uses_the_mean():
    model = build_model("joint_mask", 1, **TINY["joint_mask"])
    x, T_o, T_pc, mask = batch(1)
    model.eval()
    out = model(x, T_o, T_pc, mask)
    assert torch.equal(out["z"], out["mu"])
    model.train()
    out = model(x, T_o, T_pc, mask, generator=torch.Generator().manual_seed(0))
    assert not torch.equal(out["z"], out["mu"])


def test_indep_latent_is_the_concatenation_of_two_cvaes():
    model = IndepGATCVAE(n_arms=1, latent=8, hidden=16, layers=1)
    assert model.latent_channels == 16 and model.variant == "indep_mask"
    z = torch.zeros(2, 16)
    x = batch(1)[0][:2]
    base = model.sample(x, z)
    z2 = z.clone()
    z2[:, 8:] = 3.0  # changing the contact latent leaves the subgoal and mask unchanged
    other = model.sample(x, z2)
    assert torch.equal(base["T_o"], other["T_o"]) and torch.equal(base["mask"], other["mask"])
    assert not torch.equal(base["T_pc"], other["T_pc"])


def test_hparams_repr_reset_and_bad_arguments():
    model = GATCVAE(variant="joint_trans", n_arms=2, latent=8, hidden=16, layers=1, heads=2)
    assert model.hparams == dict(variant="joint_trans", n_arms=2, latent=8, hidden=16, layers=1, heads=2, residual=True,
                                 length_scale=0.1)
    r = repr(model)
    assert r.startswith("GATCVAE(variant=joint_trans, n_arms=2") and "parameters=" in r
    assert "radii=[0.04, 0.08]" in repr(PointNetCVAE(n_arms=1, latent=8, hidden=16))
    before = [p.detach().clone() for p in model.parameters()]
    torch.manual_seed(123)
    model.reset_parameters()
    changed = [not torch.equal(a, p) for a, p in zip(before, model.parameters()) if a.abs().sum() > 0]
    assert any(changed)
    with pytest.raises(ValueError):
        GATCVAE(variant="nope")
    with pytest.raises(ValueError):
        GATCVAE(n_arms=3)
    with pytest.raises(ValueError):
        build_model("unknown", 1)
    with pytest.raises(ValueError, match="mask"):
        build_model("joint_mask", 1, **TINY["joint_mask"])(*batch(1)[:3])
