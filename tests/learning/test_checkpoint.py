"""Checkpoints reload to identical outputs; mismatching or damaged cards and weights are
refused with one RpoError naming the file; legacy ``.pt`` weights load without pickle."""

import hashlib
import json
import re
from pathlib import Path

import pytest
import safetensors.torch
import torch

from rpo_framework.errors import RpoError
from rpo_framework.learning.checkpoint import (load_checkpoint, load_training_state, read_card, read_weights,
                                               save_checkpoint, save_training_state, weights_suffix)
from rpo_framework.learning.models import build_model

OPTS = {"latent": 8, "hidden": 16, "layers": 1}


def save(tmp_path, variant="joint_mask", n_arms=2, opts=OPTS):
    torch.manual_seed(0)
    model = build_model(variant, n_arms, **opts)
    arms = ["left", "right"][:n_arms] if n_arms == 2 else ["right"]
    save_checkpoint(model, tmp_path, "best", skill="grasp_reorient", arms=arms, n_points=100,
                    dataset={"manifest_sha256": "abc"}, epoch=3, metrics={"val_total": 1.5})
    return model


def sha256(path):
    return hashlib.sha256(path.read_bytes()).hexdigest()


def same_outputs(a, b):
    x = torch.randn(100, 6, generator=torch.Generator().manual_seed(2)) * 0.05
    ya = a.sample(x, 4, torch.Generator().manual_seed(1))
    yb = b.sample(x, 4, torch.Generator().manual_seed(1))
    return set(ya) == set(yb) and all(torch.equal(ya[k], yb[k]) for k in ya)


def refused(path_in_message, fn, *args, match=None, **kwargs):
    """``fn`` raises an RpoError (not any other type) whose message names the file."""
    with pytest.raises(RpoError) as info:
        fn(*args, **kwargs)
    message = str(info.value)
    assert str(path_in_message) in message, message
    if match is not None:
        assert re.search(match, message), message
    return message


@pytest.mark.parametrize("variant", ["joint_mask", "joint_trans", "indep_mask", "pointnet"])
def test_reload_gives_identical_outputs(tmp_path, variant):
    opts = {"latent": 8, "hidden": 16} if variant == "pointnet" else OPTS
    model = save(tmp_path, variant, opts=opts).eval()
    loaded, card = load_checkpoint(tmp_path)
    assert type(loaded) is type(model) and loaded.hparams == model.hparams and not loaded.training
    assert card["epoch"] == 3 and card["metrics"] == {"val_total": 1.5}
    assert same_outputs(model, loaded)
    state, again = model.state_dict(), loaded.state_dict()
    assert set(state) == set(again) and all(torch.equal(state[k], again[k]) for k in state)


def test_weights_are_written_as_safetensors_only(tmp_path):
    assert weights_suffix() == ".safetensors"
    model = save(tmp_path)
    card = json.loads((tmp_path / "best.json").read_text())
    weights = tmp_path / "best.safetensors"
    assert card["weights"] == "best.safetensors" and card["weights_sha256"] == sha256(weights)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best.json", "best.safetensors"]
    on_disk = safetensors.torch.load_file(weights)
    assert set(on_disk) == set(model.state_dict())
    assert all(torch.equal(on_disk[k], v) for k, v in model.state_dict().items())


def test_saving_replaces_a_legacy_pt_of_the_same_name(tmp_path):
    model = build_model("joint_mask", 2, **OPTS)
    torch.save(model.state_dict(), tmp_path / "last.pt")
    (tmp_path / "best.pt").write_bytes(b"another checkpoint's")
    save_checkpoint(model, tmp_path, "last", skill="grasp_reorient", arms=["left", "right"], n_points=100)
    assert not (tmp_path / "last.pt").exists() and (tmp_path / "last.safetensors").is_file()
    assert (tmp_path / "best.pt").is_file()  # only the checkpoint written is touched
    assert load_checkpoint(tmp_path, "last")[1]["weights"] == "last.safetensors"


def edit_card(tmp_path, fn):
    path = tmp_path / "best.json"
    card = json.loads(path.read_text())
    fn(card)
    path.write_text(json.dumps(card))


def test_mismatching_hyper_parameters_are_refused(tmp_path):
    save(tmp_path)
    edit_card(tmp_path, lambda c: c["model"]["hparams"].update(hidden=32))
    refused(tmp_path / "best.safetensors", load_checkpoint, tmp_path, match="shape mismatches")
    edit_card(tmp_path, lambda c: c["model"]["hparams"].update(hidden=-3))
    refused(tmp_path / "best.json", load_checkpoint, tmp_path, match="hyper-parameters do not build")
    edit_card(tmp_path, lambda c: c["model"]["hparams"].update(colour="red"))
    refused(tmp_path / "best.json", load_checkpoint, tmp_path, match="hyper-parameters do not build")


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
    edit_card(tmp_path, lambda c: c["model"].update({"class": ["GATCVAE"]}))
    with pytest.raises(RpoError, match="unknown model class"):
        load_checkpoint(tmp_path)
    refused(tmp_path / "nowhere", load_checkpoint, tmp_path / "nowhere", match="does not exist")
    refused(tmp_path / "last.json", read_card, tmp_path, "last", match="does not exist")


# ------------------------------------------------------------------ damaged model cards

CARD_DAMAGE = {
    "truncated": lambda text: text.encode()[: len(text) // 2],
    "empty": lambda text: b"",
    "not JSON": lambda text: b"weights: best.safetensors\n",
    "not UTF-8": lambda text: text.encode().replace(b'"skill"', b'"sk\xffill"'),
    "UTF-16": lambda text: text.encode("utf-16"),
    "a JSON list": lambda text: b"[1, 2, 3]",
    "another format": lambda text: text.replace("rpo-model-card", "onnx").encode(),
}


@pytest.mark.parametrize("damage", sorted(CARD_DAMAGE))
def test_a_damaged_card_is_one_clear_error(tmp_path, damage):
    save(tmp_path)
    card = tmp_path / "best.json"
    card.write_bytes(CARD_DAMAGE[damage](card.read_text()))
    for where in (tmp_path, card, tmp_path / "best.safetensors"):  # however the checkpoint is named
        refused(card, load_checkpoint, where)
    refused(card, read_card, tmp_path)


def test_a_card_that_is_a_folder_is_refused(tmp_path):
    save(tmp_path)
    card = tmp_path / "best.json"
    card.unlink()
    card.mkdir()
    refused(card, load_checkpoint, tmp_path, match="not a file")


@pytest.mark.parametrize("field,value", [
    ("model", "GATCVAE"), ("model", {"class": "GATCVAE", "hparams": [1, 2]}), ("arms", "right"),
    ("arms", [1, 2]), ("skill", None), ("weights", 7), ("weights", ""), ("weights", "../best.safetensors"),
    ("weights", "sub/best.safetensors"), ("weights", "best.onnx"), ("weights_sha256", "0" * 10),
    ("weights_sha256", 12), ("format_version", "1"), ("format_version", 99),
])
def test_card_fields_of_the_wrong_type_are_refused(tmp_path, field, value):
    save(tmp_path)
    edit_card(tmp_path, lambda c: c.update({field: value}))
    refused(tmp_path / "best.json", load_checkpoint, tmp_path)


def test_a_card_without_weights_is_refused(tmp_path):
    save(tmp_path)
    edit_card(tmp_path, lambda c: c.pop("weights"))
    refused(tmp_path / "best.json", load_checkpoint, tmp_path, match="no 'weights'")


# ------------------------------------------------------------------ damaged weights

def put_weights(tmp_path, data, name="best.safetensors", *, sha=True):
    """Write ``data`` as the weights the card names, the card's sha256 updated to it
    (a card consistent with damaged weights, so the reader itself must notice)."""
    (tmp_path / name).write_bytes(data)
    edit_card(tmp_path, lambda c: (c.update(weights=name, weights_sha256=hashlib.sha256(data).hexdigest())
                                   if sha else (c.update(weights=name), c.pop("weights_sha256"))))
    return tmp_path / name


def test_replaced_missing_or_folder_weights_are_refused(tmp_path):
    save(tmp_path)
    weights = tmp_path / "best.safetensors"
    other = build_model("joint_mask", 2, **OPTS)
    safetensors.torch.save_file(other.state_dict(), weights)
    refused(weights, load_checkpoint, tmp_path, match="sha256 does not match")
    weights.unlink()
    refused(weights, load_checkpoint, tmp_path, match="do not exist")
    weights.mkdir()
    refused(weights, load_checkpoint, tmp_path, match="not a file")


@pytest.mark.parametrize("keep", [0, 7, 8, 100, 0.5, -1])
def test_truncated_weights_are_refused(tmp_path, keep):
    save(tmp_path)
    weights = tmp_path / "best.safetensors"
    data = weights.read_bytes()
    cut = data[: int(len(data) * keep)] if isinstance(keep, float) else data[:keep]
    weights.write_bytes(cut)
    refused(weights, load_checkpoint, tmp_path, match="sha256 does not match")  # the card knows better
    put_weights(tmp_path, cut)
    refused(weights, load_checkpoint, tmp_path, match="cannot read weights")


@pytest.mark.parametrize("damage", ["header length", "header", "not safetensors", "a torch.save file"])
def test_corrupt_weights_are_refused(tmp_path, damage):
    model = save(tmp_path)
    data = bytearray((tmp_path / "best.safetensors").read_bytes())
    if damage == "header length":
        data[0:8] = (10 ** 12).to_bytes(8, "little")
    elif damage == "header":
        data[9:30] = b"\x00" * 21
    elif damage == "not safetensors":
        data = bytearray(b"PK\x03\x04" + bytes(range(256)) * 4)
    else:  # a torch.save file given the safetensors name
        path = tmp_path / "x.pt"
        torch.save(model.state_dict(), path)
        data = bytearray(path.read_bytes())
    weights = put_weights(tmp_path, bytes(data))
    refused(weights, load_checkpoint, tmp_path, match="cannot read weights")


def test_weights_of_another_dtype_load_or_are_refused(tmp_path):
    model = save(tmp_path)
    half = {k: v.half() for k, v in model.state_dict().items()}
    put_weights(tmp_path, safetensors.torch.save(half))
    loaded, _ = load_checkpoint(tmp_path)  # floats convert
    assert all(torch.equal(loaded.state_dict()[k], v.float()) for k, v in half.items())
    complex_ = {k: v.to(torch.complex64) for k, v in model.state_dict().items()}
    weights = put_weights(tmp_path, safetensors.torch.save(complex_))
    refused(weights, load_checkpoint, tmp_path, match="dtype mismatches")
    ints = {k: v.to(torch.int32) for k, v in model.state_dict().items()}
    weights = put_weights(tmp_path, safetensors.torch.save(ints))
    refused(weights, load_checkpoint, tmp_path, match="dtype mismatches")


# ------------------------------------------------------------------ legacy .pt weights

def test_legacy_pt_weights_load_with_weights_only(tmp_path, monkeypatch):
    model = save(tmp_path).eval()
    (tmp_path / "best.safetensors").unlink()
    legacy = tmp_path / "best.pt"
    torch.save(model.state_dict(), legacy)  # what older versions wrote
    edit_card(tmp_path, lambda c: c.update(weights="best.pt", weights_sha256=sha256(legacy)))
    calls = []
    real_load = torch.load

    def spy(*args, **kwargs):
        calls.append(kwargs)
        return real_load(*args, **kwargs)

    monkeypatch.setattr(torch, "load", spy)
    loaded, card = load_checkpoint(tmp_path)
    assert card["weights"] == "best.pt" and calls and all(kw.get("weights_only") is True for kw in calls)
    assert same_outputs(model, loaded)
    state, again = model.state_dict(), loaded.state_dict()
    assert all(torch.equal(state[k], again[k]) for k in state)
    # named by the weights file too; a legacy card without sha256 loads as well
    assert load_checkpoint(legacy)[1]["weights"] == "best.pt"
    edit_card(tmp_path, lambda c: c.pop("weights_sha256"))
    assert same_outputs(model, load_checkpoint(tmp_path)[0])


def test_extra_keys_in_the_weights_are_refused(tmp_path):
    model = save(tmp_path)
    state = dict(model.state_dict(), extra=torch.zeros(1))
    torch.save(state, tmp_path / "best.pt")
    edit_card(tmp_path, lambda c: (c.pop("weights_sha256"), c.update(weights="best.pt")))
    refused(tmp_path / "best.pt", load_checkpoint, tmp_path, match="unexpected keys: extra")


MARKER = []


def _side_effect(path):  # what unpickling the object below would run
    MARKER.append(path)
    open(path, "w").close()
    return object()


class Payload:
    def __reduce__(self):
        return (_side_effect, (self.path,))

    def __init__(self, path):
        self.path = path


class Plain:
    def __init__(self):
        self.w = torch.zeros(2)


@pytest.mark.parametrize("content", ["reduce", "custom class", "object", "not a mapping", "non-tensor value"])
def test_a_pickled_object_is_not_loaded(tmp_path, content):
    save(tmp_path)
    ran = tmp_path / "code_ran"
    legacy = tmp_path / "best.pt"
    obj = {"reduce": lambda: {"w": torch.zeros(1), "evil": Payload(str(ran))},
           "custom class": lambda: {"w": Plain()},
           "object": lambda: {"w": torch.zeros(1), "evil": object()},
           "not a mapping": lambda: [torch.zeros(1)],
           "non-tensor value": lambda: {"w": torch.zeros(1), "epoch": 3}}[content]()
    torch.save(obj, legacy)
    for sha in (True, False):
        put_weights(tmp_path, legacy.read_bytes(), "best.pt", sha=sha)
        refused(legacy, load_checkpoint, tmp_path, match="cannot read weights")
    assert not ran.exists() and not MARKER


def test_read_weights_names_the_file(tmp_path):
    model = build_model("joint_mask", 1, **OPTS)
    path = tmp_path / "w.safetensors"
    safetensors.torch.save_file(model.state_dict(), path)
    assert set(read_weights(path, sha256(path))) == set(model.state_dict())
    refused(path, read_weights, path, "0" * 64, match="sha256")
    other = tmp_path / "w.bin"
    other.write_bytes(path.read_bytes())
    refused(other, read_weights, other, match="unknown weights format")


# ------------------------------------------------------------------ training state

def test_training_state_round_trip_and_damage(tmp_path):
    model = build_model("joint_mask", 1, **OPTS)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for p in model.parameters():
        p.grad = torch.ones_like(p)
    opt.step()
    gen = torch.Generator().manual_seed(3)
    path = save_training_state(tmp_path, opt, {"epoch": 2, "history": [{"epoch": 1.0, "val_total": 0.5}],
                                               "best_loss": 0.5, "best_epoch": 1, "generator": gen.get_state()})
    state = load_training_state(tmp_path)
    assert state["epoch"] == 2 and torch.equal(state["generator"], gen.get_state())
    opt2 = torch.optim.Adam(model.parameters(), lr=1e-3)
    opt2.load_state_dict(state["optimizer"])
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    refused(path, load_training_state, tmp_path, match="not readable")
    torch.save({"epoch": 1, "optimizer": {}, "evil": Payload(str(tmp_path / "code_ran"))}, path)
    refused(path, load_training_state, tmp_path, match="not readable")
    assert not (tmp_path / "code_ran").exists()
    torch.save([1, 2], path)
    refused(path, load_training_state, tmp_path, match="not an rpo training state")
    path.unlink()
    refused(path, load_training_state, tmp_path, match="does not exist")


# ------------------------------------------------------------------ the shipped models

SHIPPED = Path(__file__).resolve().parents[2] / "models"


def test_the_shipped_models_are_safetensors_and_load():
    cards = sorted(SHIPPED.rglob("best.json"))
    assert len(cards) >= 14, cards
    assert not sorted(SHIPPED.rglob("*.pt")), "pickle-format weights shipped"
    for path in cards:
        model, card = load_checkpoint(path)
        weights = path.parent / card["weights"]
        assert card["weights"] == "best.safetensors" and card["weights_sha256"] == sha256(weights), path
        assert card["parameters"] == sum(p.numel() for p in model.parameters()), path
