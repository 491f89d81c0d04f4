"""Checkpoints reload to identical outputs; mismatching cards and weights are refused."""

import json

import pytest
import torch

from rpo_framework.errors import RpoError
from rpo_framework.learning.checkpoint import load_checkpoint, read_card, save_checkpoint, weights_suffix
from rpo_framework.learning.models import build_model

OPTS = {"latent": 8, "hidden": 16, "layers": 1}


def save(tmp_path, variant="joint_mask", n_arms=2, opts=OPTS):
    torch.manual_seed(0)
    model = build_model(variant, n_arms, **opts)
    arms = ["left", "right"][:n_arms] if n_arms == 2 else ["right"]
    save_checkpoint(model, tmp_path, "best", skill="grasp_reorient", arms=arms, n_points=100,
                    dataset={"manifest_sha256": "abc"}, epoch=3, metrics={"val_total": 1.5})
    return model


@pytest.mark.parametrize("variant", ["joint_mask", "joint_trans", "indep_mask", "pointnet"])
def test_reload_gives_identical_outputs(tmp_path, variant):
    opts = {"latent": 8, "hidden": 16} if variant == "pointnet" else OPTS
    model = save(tmp_path, variant, opts=opts).eval()
    loaded, card = load_checkpoint(tmp_path)
    assert type(loaded) is type(model) and loaded.hparams == model.hparams and not loaded.training
    assert card["epoch"] == 3 and card["metrics"] == {"val_total": 1.5} and card["weights"] == "best" + weights_suffix()
    x = torch.randn(100, 6) * 0.05
    a = model.sample(x, 4, torch.Generator().manual_seed(1))
    b = loaded.sample(x, 4, torch.Generator().manual_seed(1))
    assert all(torch.equal(a[k], b[k]) for k in a)


def edit_card(tmp_path, fn):
    path = tmp_path / "best.json"
    card = json.loads(path.read_text())
    fn(card)
    path.write_text(json.dumps(card))


def test_mismatching_hyper_parameters_are_refused(tmp_path):
    save(tmp_path)
    edit_card(tmp_path, lambda c: c["model"]["hparams"].update(hidden=32))
    with pytest.raises(RpoError, match="shape mismatches"):
        load_checkpoint(tmp_path)


def test_mismatching_variant_is_refused(tmp_path):
    save(tmp_path)
    with pytest.raises(RpoError, match="expected 'joint_trans'"):
        load_checkpoint(tmp_path, expect_variant="joint_trans")
    edit_card(tmp_path, lambda c: (c["model"].update(variant="joint_trans"),
                                   c["model"]["hparams"].update(variant="joint_trans")))
    with pytest.raises(RpoError, match="unexpected keys: decoder.mask_head"):
        load_checkpoint(tmp_path)


def test_skill_arms_class_and_files_are_checked(tmp_path):
    save(tmp_path)
    with pytest.raises(RpoError, match="pull_right"):
        load_checkpoint(tmp_path, expect_skill="pull_right")
    with pytest.raises(RpoError, match="arms"):
        load_checkpoint(tmp_path, expect_arms=["right"])
    edit_card(tmp_path, lambda c: c["model"].update({"class": "Transformer"}))
    with pytest.raises(RpoError, match="unknown model class"):
        load_checkpoint(tmp_path)
    with pytest.raises(RpoError, match="does not exist"):
        load_checkpoint(tmp_path / "nowhere")
    with pytest.raises(RpoError, match="does not exist"):
        read_card(tmp_path, "last")


def test_replaced_or_missing_weights_are_refused(tmp_path):
    save(tmp_path)
    weights = tmp_path / f"best{weights_suffix()}"
    other = build_model("joint_mask", 2, **OPTS)
    torch.save(other.state_dict(), weights)
    with pytest.raises(RpoError, match="sha256"):
        load_checkpoint(tmp_path)
    weights.unlink()
    with pytest.raises(RpoError, match="do not exist"):
        load_checkpoint(tmp_path)


def test_extra_keys_in_the_weights_are_refused(tmp_path):
    model = save(tmp_path)
    state = dict(model.state_dict(), extra=torch.zeros(1))
    torch.save(state, tmp_path / "best.pt")
    edit_card(tmp_path, lambda c: (c.pop("weights_sha256"), c.update(weights="best.pt")))
    with pytest.raises(RpoError, match="unexpected keys: extra"):
        load_checkpoint(tmp_path)


def test_a_pickled_object_is_not_loaded(tmp_path):
    save(tmp_path)
    torch.save({"w": torch.zeros(1), "evil": object()}, tmp_path / "best.pt")
    edit_card(tmp_path, lambda c: (c.pop("weights_sha256"), c.update(weights="best.pt")))
    with pytest.raises(RpoError, match="cannot read weights"):
        load_checkpoint(tmp_path)
