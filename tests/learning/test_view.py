"""Training views (``rpo datagen --export-view``): the samples training reads, in one file."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from rpo_framework.cli import main
from rpo_framework.datagen.view import export_view, read_view
from rpo_framework.errors import RpoError
from rpo_framework.learning.data import SkillDataset
from rpo_framework.learning.train import train

from learning_synthetic import TINY_GAT


def test_a_view_is_the_same_dataset_as_its_folder(grasp_data, tmp_path):
    out = tmp_path / "grasp.view.npz"
    info = export_view(grasp_data, out)
    folder, view = SkillDataset(grasp_data), SkillDataset(out)
    assert info["samples"] == len(folder) == len(view)
    assert view.skill == folder.skill and view.arms == folder.arms
    for k in folder.tensors:
        assert torch.equal(folder.tensors[k], view.tensors[k]), k
    assert view.manifest_sha256 == folder.manifest_sha256  # a model card records the same data hash
    assert out.stat().st_size < (grasp_data / "manifest.json").stat().st_size + sum(
        p.stat().st_size for p in grasp_data.glob("*.npz"))
    # mirrored left-arm training works from a view as from the folder
    assert torch.equal(SkillDataset(out, reflect=True).tensors["T_pc"], SkillDataset(grasp_data, reflect=True).tensors["T_pc"])


def test_training_from_a_view_gives_the_weights_of_the_folder(pull_data, tmp_path):
    view = tmp_path / "pull.view.npz"
    export_view(pull_data, view)
    kw = dict(epochs=1, batch_size=16, val_fraction=0.2, patience=None, seed=0, progress=False,
              model_options=TINY_GAT, num_threads=1)
    a = train("pull_right", "joint_mask", pull_data, tmp_path / "a", **kw)
    b = train("pull_right", "joint_mask", view, tmp_path / "b", **kw)
    assert a.history[-1]["val_total"] == pytest.approx(b.history[-1]["val_total"], rel=1e-6)
    card = json.loads((tmp_path / "b" / "best.json").read_text())
    assert card["dataset"]["manifest_sha256"] == SkillDataset(pull_data).manifest_sha256


def test_bad_views_are_one_clear_error(pull_data, tmp_path):
    with pytest.raises(RpoError, match="must end in .view.npz"):
        export_view(pull_data, tmp_path / "pull.npz")
    with pytest.raises(RpoError, match="no such training view"):
        SkillDataset(tmp_path / "missing.view.npz")
    junk = tmp_path / "junk.view.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(RpoError, match="not a readable training view"):
        read_view(junk)
    good = tmp_path / "good.view.npz"
    export_view(pull_data, good)
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["T_o"] = arrays["T_o"][:-1]
    cut = tmp_path / "cut.view.npz"
    np.savez(cut, **arrays)
    with pytest.raises(RpoError, match="not a valid training view"):
        SkillDataset(cut)


def test_export_view_command(pull_data, tmp_path, capsys):
    out = tmp_path / "views" / "pull_right.view.npz"
    assert main(["datagen", "--export-view", str(pull_data), "--out", str(out)]) == 0
    assert "samples" in capsys.readouterr().out and out.is_file()
    assert main(["datagen", "--export-view", str(pull_data)]) == 2  # no --out


def test_train_command_takes_a_view(pull_data, tmp_path):
    from rpo_framework.learning.cli import train_command

    view = tmp_path / "pull_right.view.npz"
    export_view(pull_data, view)
    res = train_command("pull_left", data=view, out=tmp_path / "left", epochs=1, progress=False, threads=1)
    assert json.loads((res.out_dir / "best.json").read_text())["dataset"]["reflected"] is True
    with pytest.raises(RpoError, match="not 'grasp_reorient'"):
        train_command("grasp_reorient", data=view, out=tmp_path / "g", epochs=1, progress=False, threads=1)
