"""Self-supervised data generation: real executions, valid shards, resumable."""

import numpy as np
import pytest

from rpo_framework.datagen.format import MASK_THRESHOLD, iter_samples, read_manifest, shard_paths
from rpo_framework.datagen.generate import generate
from rpo_framework.datagen.inspect import summarize
from rpo_framework.errors import RpoError
from rpo_framework.geometry import transform_points

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("pull")
    generate("pull_right", 2, out, workers=1, seed=3, shard_size=1)
    return out


def test_shards_are_valid_and_labels_true(dataset):
    man = read_manifest(dataset)
    assert man["samples"] == 2 and len(man["shards"]) == 2
    for path in shard_paths(dataset):
        for s in iter_samples(path):
            assert s.mask.any()
            moved = transform_points(s.T_o, s.points_ds)
            np.testing.assert_allclose(moved[s.mask, 2], 0.1, atol=MASK_THRESHOLD + 1e-6)
            assert s.points_ds.shape == (100, 3) and len(s.points) > 100
            assert set(s.T_pc) == {"right"}
    info = summarize(dataset)
    assert info["samples"] == 2 and not info["corrupt_or_missing_shards"]
    assert 0 < info["feasible_rate"] <= 1


def test_resume_after_interruption_gives_the_same_samples(dataset, tmp_path):
    # an "interrupted" run: only the first shard was made
    generate("pull_right", 1, tmp_path, workers=1, seed=3, shard_size=1)
    generate("pull_right", 2, tmp_path, workers=1, seed=3, shard_size=1, resume=True)
    assert len(read_manifest(tmp_path)["shards"]) == 2
    a = [x for p in shard_paths(dataset) for x in iter_samples(p)]
    b = [x for p in shard_paths(tmp_path) for x in iter_samples(p)]
    assert [x.seed for x in a] == [x.seed for x in b]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.T_o, y.T_o)
        np.testing.assert_array_equal(x.points_ds, y.points_ds)
    with pytest.raises(RpoError, match="already holds a dataset"):
        generate("pull_right", 2, tmp_path, workers=1, seed=3, shard_size=1)


def test_ray_executor_writes_the_same_kind_of_output(tmp_path):
    pytest.importorskip("ray")
    generate("pull_right", 1, tmp_path, executor="ray", seed=5, shard_size=1)
    man = read_manifest(tmp_path)
    assert man["samples"] == 1
    (s,) = list(iter_samples(shard_paths(tmp_path)[0]))
    assert s.mask.any()
