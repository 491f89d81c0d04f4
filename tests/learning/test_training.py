"""Losses, the dataset, one optimisation step, train() and train_command()."""

import csv
import json

import numpy as np
import pytest
import torch

from learning_synthetic import TINY_GAT, make_dataset
from rpo_framework.errors import RpoError
from rpo_framework.learning.checkpoint import read_weights
from rpo_framework.geometry import centered_features, pose_error, transform_points
from rpo_framework.datagen.format import iter_samples, shard_paths
from rpo_framework.learning.cli import train_command
from rpo_framework.learning.data import (SkillDataset, contact_from_centred, reflect_contact, reflect_sample,
                                         split_by_object, stack, subgoal_from_centred)
from rpo_framework.learning.losses import LossWeights, cvae_loss, kl_divergence, orientation_loss
from rpo_framework.learning.models import build_model
from rpo_framework.learning.train import train


# ------------------------------------------------------------------------------- losses


def test_loss_terms():
    q = torch.nn.functional.normalize(torch.randn(5, 4), dim=-1)
    assert torch.allclose(orientation_loss(q, q), torch.zeros(5), atol=1e-6)
    assert torch.allclose(orientation_loss(q, -q), torch.zeros(5), atol=1e-6)  # q and -q: same rotation
    assert kl_divergence(torch.zeros(3, 4), torch.zeros(3, 4)).item() == pytest.approx(0.0)
    # every per-point contact prediction is compared with the one ground truth
    T_true = torch.cat([torch.zeros(2, 1, 3), q[:2, None]], dim=-1)
    pred = T_true[:, None].expand(2, 10, 1, 7).clone()
    pred[:, 3, 0, 0] = 1.0  # one of ten predictions is 1 m off in x
    out = {"T_o": T_true[:, 0], "T_pc": pred, "mu": torch.zeros(2, 4), "logvar": torch.zeros(2, 4)}
    terms = cvae_loss(out, {"T_o": T_true[:, 0], "T_pc": T_true}, LossWeights())
    assert terms["T_pc_pos"].item() == pytest.approx(1.0 / (10 * 3))
    assert "mask" not in terms
    assert terms["total"].item() == pytest.approx(100.0 * terms["T_pc_pos"].item(), rel=1e-5)
    with pytest.raises(ValueError):
        LossWeights.from_dict({"positon": 1.0})


# -------------------------------------------------------------------------------- data


def test_dataset_targets_map_back_to_the_recorded_poses(grasp_data):
    data = SkillDataset(grasp_data)
    assert data.skill == "grasp_reorient" and data.arms == ["left", "right"] and len(data) == 60
    samples = [s for p in shard_paths(grasp_data) for s in iter_samples(p)]
    item = data[7]
    s = samples[7]
    c = item["centroid"].double().numpy()
    np.testing.assert_allclose(item["x_bar"].numpy(), centered_features(s.points_ds), atol=1e-6)
    cm, deg = pose_error(subgoal_from_centred(item["T_o"].double().numpy(), c), s.T_o)
    assert cm < 1e-4 and deg < 1e-3
    T_pc = contact_from_centred(item["T_pc"].double().numpy(), c)
    for j, arm in enumerate(data.arms):
        cm, deg = pose_error(T_pc[j], s.T_pc[arm])
        assert cm < 1e-4 and deg < 1e-3
    assert torch.equal(item["mask"].bool(), torch.as_tensor(s.mask))


def test_several_folders_make_one_dataset(pull_data, grasp_data, tmp_path):
    from learning_synthetic import make_dataset

    other = make_dataset(tmp_path / "pull_right", "pull_right", seed=5)
    one, two = SkillDataset(pull_data), SkillDataset([pull_data, other])
    assert len(two) == len(one) + len(SkillDataset(other))
    ids = two.object_ids
    assert len(np.unique(ids)) == len(np.unique(one.object_ids)) + len(np.unique(SkillDataset(other).object_ids))
    info = two.describe()
    assert [d["samples"] for d in info["datasets"]] == [len(one), len(SkillDataset(other))]
    assert info["manifest_sha256"] not in (one.manifest_sha256, SkillDataset(other).manifest_sha256)
    assert SkillDataset([pull_data]).describe() == one.describe()  # a list of one is the folder
    with pytest.raises(RpoError, match="differs from"):
        SkillDataset([pull_data, grasp_data])
    res = train_command("pull_right", data=[pull_data, other], out=tmp_path / "run", epochs=1, progress=False,
                        threads=1)
    card = json.loads((res.out_dir / "best.json").read_text())
    assert card["dataset"]["samples"] == len(two) and len(card["dataset"]["datasets"]) == 2


def test_split_by_object_has_no_shared_objects(pull_data):
    data = SkillDataset(pull_data)
    tr, va = split_by_object(data, 0.34, seed=3)
    ids_tr, ids_va = set(data.object_ids[tr.indices]), set(data.object_ids[va.indices])
    assert ids_tr and ids_va and not ids_tr & ids_va
    assert len(tr) + len(va) == len(data) and len(ids_va) == 2
    assert split_by_object(data, 0.34, seed=3)[1].indices == va.indices
    assert len(split_by_object(data, 0.0)[1]) == 0
    with pytest.raises(RpoError):
        split_by_object(data, 1.0)


def test_reflection_is_an_involution_that_keeps_the_pad_on_the_object(grasp_data):
    s = next(iter_samples(shard_paths(grasp_data)[0]))
    r = reflect_sample(s)
    assert set(r.T_pc) == {"left", "right"}
    np.testing.assert_allclose(r.points_ds[:, 1], -s.points_ds[:, 1])
    # the reflected subgoal moves the reflected cloud to the reflection of the moved cloud
    moved = transform_points(s.T_o, s.points_ds)
    np.testing.assert_allclose(transform_points(r.T_o, r.points_ds), moved * [1, -1, 1], atol=1e-9)
    for arm, T in r.T_pc.items():
        assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
        into = -T[:3, 1]  # the pad normal still points into the (reflected) object
        assert into @ (r.points_ds.mean(0) - T[:3, 3]) > 0
    assert r.T_pc["left"][1, 3] > r.T_pc["right"][1, 3]  # the left palm is still on the +y side
    back = reflect_sample(r)
    for arm in s.T_pc:
        np.testing.assert_allclose(back.T_pc[arm], s.T_pc[arm], atol=1e-12)
    np.testing.assert_allclose(back.T_o, s.T_o, atol=1e-12)
    np.testing.assert_allclose(reflect_contact(reflect_contact(s.T_pc["left"])), s.T_pc["left"], atol=1e-12)


def test_reflected_dataset_trains_the_mirror_skill(pull_data):
    data = SkillDataset(pull_data, reflect=True)
    plain = SkillDataset(pull_data)
    assert data.skill == "pull_left" and data.arms == ["left"] and data.reflected
    np.testing.assert_allclose(data.tensors["x_bar"][..., 1], -plain.tensors["x_bar"][..., 1])


def test_dataset_refuses_a_corrupt_shard(tmp_path):
    folder = make_dataset(tmp_path / "d", "pull_right", n_objects=2, per_object=2)
    (folder / "shard-00001.npz").write_bytes(b"garbage")
    with pytest.raises(RpoError, match="sha256"):
        SkillDataset(folder)
    with pytest.raises(RpoError, match="manifest"):
        SkillDataset(tmp_path)


# ---------------------------------------------------------------------------- training


@pytest.mark.parametrize("variant", ["joint_mask", "joint_trans", "indep_mask", "pointnet"])
def test_one_training_step_lowers_the_loss_on_a_fixed_batch(grasp_data, variant):
    data = SkillDataset(grasp_data)
    b = stack(data, range(16))
    torch.manual_seed(0)
    opts = {"latent": 16, "hidden": 32} if variant == "pointnet" else dict(TINY_GAT)
    model = build_model(variant, 2, **opts)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)

    def loss():
        out = model(b["x_bar"], b["T_o"], b["T_pc"], b["mask"] if model.has_mask else None,
                    generator=torch.Generator().manual_seed(5))
        return cvae_loss(out, b)["total"]

    before = loss()
    opt.zero_grad()
    before.backward()
    opt.step()
    assert loss().item() < before.item()


def test_train_writes_checkpoints_curves_and_resumes(pull_data, tmp_path):
    out = tmp_path / "run"
    r = train("pull_right", "joint_mask", pull_data, out, epochs=2, batch_size=16, val_fraction=0.2,
              patience=None, seed=0, progress=True, model_options=TINY_GAT, num_threads=1)
    assert r.epochs_run == 2 and len(r.history) == 2 and 1 <= r.best_epoch <= 2
    for name in ("best.json", "last.json", "last.state.pt", "history.csv", "loss.png"):
        assert (out / name).is_file(), name
    card = json.loads((out / "last.json").read_text())
    assert card["skill"] == "pull_right" and card["arms"] == ["right"] and card["epoch"] == 2
    assert card["model"] == {"class": "GATCVAE", "variant": "joint_mask",
                             "hparams": {"variant": "joint_mask", "n_arms": 1, "heads": 1, "residual": True,
                                         "length_scale": 0.1, **TINY_GAT}}
    assert card["dataset"]["manifest_sha256"] and card["code_version"]
    assert not set(card["training"]["train_objects"]) & set(card["training"]["val_objects"])
    rows = list(csv.DictReader(open(out / "history.csv")))
    assert [int(float(x["epoch"])) for x in rows] == [1, 2] and "val_total" in rows[0]

    with pytest.raises(RpoError, match="--resume"):
        train("pull_right", "joint_mask", pull_data, out, epochs=3, progress=False, model_options=TINY_GAT, num_threads=1)
    r2 = train("pull_right", "joint_mask", pull_data, out, epochs=3, batch_size=16, val_fraction=0.2,
               patience=None, seed=0, resume=True, progress=False, num_threads=1)
    assert r2.epochs_run == 3 and [h["epoch"] for h in r2.history] == [1, 2, 3]
    with pytest.raises(RpoError, match="seed"):  # another object split
        train("pull_right", "joint_mask", pull_data, out, epochs=4, batch_size=16, val_fraction=0.2, seed=1,
              resume=True, progress=False, num_threads=1)
    with pytest.raises(RpoError, match="joint_trans"):
        train("pull_right", "joint_trans", pull_data, out, epochs=4, resume=True, progress=False, num_threads=1)

    # resuming gives the same weights as training straight through
    straight = tmp_path / "straight"
    train("pull_right", "joint_mask", pull_data, straight, epochs=3, batch_size=16, val_fraction=0.2,
          patience=None, seed=0, progress=False, model_options=TINY_GAT, num_threads=1)
    a = read_weights(out / "last.safetensors")
    b = read_weights(straight / "last.safetensors")
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)


def test_early_stopping(pull_data, tmp_path):
    r = train("pull_right", "joint_mask", pull_data, tmp_path / "run", epochs=50, batch_size=16, val_fraction=0.2,
              patience=1, lr=0.5, progress=False, model_options={"latent": 4, "hidden": 8, "layers": 1}, num_threads=1)
    assert r.stopped_early and r.epochs_run < 50 and r.epochs_run - r.best_epoch == 1


def test_train_command_checks_its_input(pull_data, tmp_path):
    with pytest.raises(RpoError, match="unknown model"):
        train_command("pull_right", model="transformer", data=pull_data, out=tmp_path / "x")
    with pytest.raises(RpoError, match="does not exist"):
        train_command("pull_right", data=tmp_path / "missing", out=tmp_path / "x")
    with pytest.raises(RpoError, match="manifest"):
        train_command("pull_right", data=tmp_path, out=tmp_path / "x")
    with pytest.raises(RpoError, match="push_right"):
        train_command("push_right", data=pull_data, out=tmp_path / "x")
    with pytest.raises(RpoError, match="--data"):
        train_command("pull_right", data=None)
    with pytest.raises(RpoError, match="resume"):
        train_command("pull_right", data=pull_data, out=tmp_path / "x", resume=True)
    with pytest.raises(RpoError, match="epochs"):
        train_command("pull_right", data=pull_data, out=tmp_path / "x", epochs=0)
    # the mirror skill trains from reflected data
    r = train_command("pull_left", model="joint_trans", data=pull_data, out=tmp_path / "left", epochs=1,
                      batch_size=32, progress=False, threads=1)
    card = json.loads((r.out_dir / "best.json").read_text())
    assert card["skill"] == "pull_left" and card["arms"] == ["left"] and card["dataset"]["reflected"]


def test_init_from_starts_a_new_run_from_another_checkpoint(pull_data, grasp_data, tmp_path):
    src = tmp_path / "src"
    train("grasp_reorient", "joint_mask", grasp_data, src, epochs=1, batch_size=16, val_fraction=0.2,
          patience=None, progress=False, model_options=TINY_GAT, num_threads=1)
    # a one-epoch run at lr ~ 0 keeps the source's weights: the copy is exact
    out = tmp_path / "ft"
    train("grasp_reorient", "joint_mask", grasp_data, out, epochs=1, batch_size=16, lr=1e-12, val_fraction=0.2,
          patience=None, progress=False, model_options=TINY_GAT, num_threads=1, init_from=src)
    a = read_weights(src / "best.safetensors")
    b = read_weights(out / "last.safetensors")
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)
    card = json.loads((out / "last.json").read_text())
    assert card["training"]["init_from"]["skill"] == "grasp_reorient"
    assert card["training"]["init_from"]["weights_sha256"] == json.loads((src / "best.json").read_text())["weights_sha256"]
    # another architecture, another arm set, or with --resume: refused
    with pytest.raises(RpoError, match="init-from"):
        train("grasp_reorient", "joint_mask", grasp_data, tmp_path / "x", epochs=1, progress=False,
              model_options={**TINY_GAT, "hidden": 16}, num_threads=1, init_from=src)
    with pytest.raises(RpoError, match="init-from"):
        train("pull_right", "joint_mask", pull_data, tmp_path / "y", epochs=1, progress=False,
              model_options=TINY_GAT, num_threads=1, init_from=src)
    with pytest.raises(RpoError, match="resume"):
        train("grasp_reorient", "joint_mask", grasp_data, out, epochs=2, progress=False, resume=True,
              num_threads=1, init_from=src)
