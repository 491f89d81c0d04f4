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
    events = []
    generate("pull_right", 2, tmp_path, workers=1, seed=3, shard_size=1, resume=True, on_progress=events.append)
    assert len(read_manifest(tmp_path)["shards"]) == 2
    # progress: the dataset's total, but rates from this run's samples only
    assert events[-1]["kept"] == 2 and events[-1]["new_kept"] == 1 and events[-1]["attempts"] >= 1
    a = [x for p in shard_paths(dataset) for x in iter_samples(p)]
    b = [x for p in shard_paths(tmp_path) for x in iter_samples(p)]
    assert [x.seed for x in a] == [x.seed for x in b]
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.T_o, y.T_o)
        np.testing.assert_array_equal(x.points_ds, y.points_ds)
    with pytest.raises(RpoError, match="already holds a dataset"):
        generate("pull_right", 2, tmp_path, workers=1, seed=3, shard_size=1)


def test_size_range_is_recorded_and_kept_on_resume(dataset, tmp_path):
    assert read_manifest(dataset)["size_range"] == [0.05, 0.10]  # the default
    generate("pull_right", 1, tmp_path, workers=1, seed=4, shard_size=1, size_range=(0.06, 0.065))
    man = read_manifest(tmp_path)
    assert man["size_range"] == [0.06, 0.065]
    sizes = np.array([s.object_size for p in shard_paths(tmp_path) for s in iter_samples(p)])
    assert np.all((sizes >= 0.06) & (sizes <= 0.065))
    with pytest.raises(RpoError, match="same --size-range"):
        generate("pull_right", 2, tmp_path, workers=1, seed=4, shard_size=1, resume=True)
    with pytest.raises(RpoError, match="size range must satisfy"):
        generate("pull_right", 1, tmp_path / "bad", workers=1, size_range=(0.2, 0.1))


def test_oracle_settings_are_recorded_and_kept_on_resume(tmp_path):
    settings = {"max_translation": 0.05}
    generate("pull_right", 1, tmp_path, workers=1, seed=6, shard_size=1, oracle_settings=settings)
    assert read_manifest(tmp_path)["oracle_settings"] == settings
    for p in shard_paths(tmp_path):
        for s in iter_samples(p):  # moves of the box centre within 5 cm (the centroid: a little more)
            c = s.points_ds.mean(axis=0)
            assert np.linalg.norm((s.T_o_requested[:3, :3] @ c + s.T_o_requested[:3, 3] - c)[:2]) <= 0.07
    with pytest.raises(RpoError, match="same --oracle-set"):
        generate("pull_right", 2, tmp_path, workers=1, seed=6, shard_size=1, resume=True)
    with pytest.raises(RpoError, match="sampler 'oracle': invalid settings\n  - nope: unknown setting"):
        generate("pull_right", 1, tmp_path / "bad", workers=1, oracle_settings={"nope": 1})


def test_a_compact_dataset_holds_the_same_training_samples_in_a_fraction_of_the_bytes(dataset, tmp_path):
    from rpo_framework.learning.data import SkillDataset

    generate("pull_right", 2, tmp_path, workers=1, seed=3, shard_size=1, compact=True)
    man = read_manifest(tmp_path)
    assert man["compact"] is True and read_manifest(dataset)["compact"] is False
    full = [x for p in shard_paths(dataset) for x in iter_samples(p)]
    small = [x for p in shard_paths(tmp_path) for x in iter_samples(p)]
    assert [x.seed for x in full] == [x.seed for x in small]
    for x, y in zip(full, small):
        for k in ("points_ds", "T_o", "T_o_requested", "mask"):
            np.testing.assert_array_equal(getattr(x, k), getattr(y, k))
        np.testing.assert_array_equal(y.points, y.points_ds)
        assert 0 < len(y.surface_points) <= 256 < len(x.surface_points)
    size = lambda d: sum(p.stat().st_size for p in shard_paths(d))  # noqa: E731
    assert size(tmp_path) * 10 < size(dataset)
    a, b = SkillDataset(dataset), SkillDataset(tmp_path)
    assert len(a) == len(b) == 2
    with pytest.raises(RpoError, match="same --compact"):
        generate("pull_right", 3, tmp_path, workers=1, seed=3, shard_size=1, resume=True)


# The Ray executor (--executor ray) is tested on a real two-node Ray cluster in
# test_datagen_ray.py: the same output, written by the driver; killed workers; resume.


def _children(pid):
    import os

    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, ValueError, IndexError):
                pass
    return out


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="reads /proc")
def test_killed_run_leaves_no_workers_and_resumes(tmp_path):
    """A real interruption (SIGTERM to `rpo datagen --workers 2`): the workers go with the
    main process, every shard on disk matches the manifest, and --resume completes it."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from rpo_framework.learning.data import SkillDataset

    out = tmp_path / "d"
    cmd = [sys.executable, "-m", "rpo_framework.cli", "datagen", "--skill", "push_right", "--samples", "6",
           "--shard-size", "1", "--workers", "2", "--seed", "4", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 240
    while time.time() < deadline and not list(out.glob("shard-*.npz")):
        time.sleep(0.5)
    workers = _children(proc.pid)
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=60)
    time.sleep(1.0)
    alive = []
    for w in workers:
        try:
            os.kill(w, 0)
            with open(f"/proc/{w}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] != "Z":
                    alive.append(w)
        except OSError:
            pass
    assert not alive, f"workers {alive} outlived the main process"
    # the manifest may lag the first shard file by a moment (resume adopts such a shard)
    assert len(read_manifest(out)["shards"]) < 6 if (out / "manifest.json").exists() else True
    r = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    assert read_manifest(out)["samples"] == 6
    assert len(SkillDataset(out)) == 6  # every shard's sha256 matches the manifest
