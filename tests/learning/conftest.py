"""Fixtures of the learning tests: synthetic datasets and tiny trained models
(helpers in :mod:`learning_synthetic`)."""

from __future__ import annotations

from pathlib import Path

import pytest

from learning_synthetic import TINY_GAT, TINY_POINTNET, make_dataset


@pytest.fixture(scope="session", autouse=True)
def one_torch_thread():
    """Tiny models run as fast on one thread, and one thread does not stall when other
    processes share the two cores."""
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


@pytest.fixture(scope="session")
def pull_data(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("data") / "pull_right", "pull_right", seed=1)


@pytest.fixture(scope="session")
def grasp_data(tmp_path_factory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("data") / "grasp_reorient", "grasp_reorient", seed=2)


@pytest.fixture(scope="session")
def trained_models(tmp_path_factory, pull_data, grasp_data) -> Path:
    """A models folder with tiny joint_mask (pull, grasp), joint_trans (grasp) and
    pointnet (grasp) models trained for 30 epochs (a few seconds in all)."""
    from rpo_framework.learning.train import train

    root = tmp_path_factory.mktemp("models")
    for variant, skill, data, opts in [("joint_mask", "pull_right", pull_data, TINY_GAT),
                                       ("joint_mask", "grasp_reorient", grasp_data, TINY_GAT),
                                       ("joint_trans", "grasp_reorient", grasp_data, TINY_GAT),
                                       ("pointnet", "grasp_reorient", grasp_data, TINY_POINTNET)]:
        train(skill, variant, data, root / variant / skill, epochs=30, batch_size=16, lr=3e-3, val_fraction=0.2,
              patience=None, seed=0, progress=False, model_options=opts, num_threads=1)
    return root
