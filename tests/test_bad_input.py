"""Every file a user hands the CLI: bad input of any kind is one message and exit 2.

Task files (binary, not UTF-8, a directory, unreadable, huge, not a mapping, deeply nested,
alias bombs), numbers that are not finite or not physically sensible, mesh files that are
not meshes, ``--set`` values, dataset folders (truncated shards and manifests) and
checkpoints. Everything runs in-process through ``rpo_framework.cli.main``.
"""

from __future__ import annotations

import builtins
import json
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from rpo_framework import scene as scene_mod
from rpo_framework import task as task_mod
from rpo_framework import yaml_input as yaml_input_mod
from rpo_framework.cli import main
from rpo_framework.datagen.format import Sample, read_manifest, read_shard, sha256_of, write_manifest, write_shard
from rpo_framework.errors import RpoError

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((ROOT / "tasks" / "grasp_pull.yaml").read_text())


def cli(capsys, *args) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def assert_one_error(code, out, err, expected=None):
    assert code == 2, (out, err)
    assert "Traceback" not in out + err
    assert err.startswith("error: ") and err.count("error: ") == 1, err
    if expected is not None:
        assert expected in err, err


def task_dict(**changes):
    """The shipped grasp_pull task with ``a.b.0.c=value`` style changes (keys joined by '.')."""
    data = json.loads(json.dumps(BASE))
    for path, value in changes.items():
        keys = path.split(".")
        node = data
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        last = int(keys[-1]) if isinstance(node, list) else keys[-1]
        node[last] = value
    return data


def write_task(tmp_path, data, name="task.yaml") -> Path:
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return p


def test_the_base_task_is_valid(tmp_path, capsys):
    code, out, err = cli(capsys, "validate", write_task(tmp_path, task_dict()))
    assert code == 0 and "valid task" in out, err


# ------------------------------------------------------------------------- the task file


def test_binary_file_is_one_line_exit_2(tmp_path, capsys):
    p = tmp_path / "task.yaml"
    p.write_bytes(np.random.default_rng(0).bytes(4096))
    code, out, err = cli(capsys, "validate", p)
    assert_one_error(code, out, err, "not a task file")
    assert len((out + err).strip().splitlines()) == 1, out + err


def test_binary_file_with_nul_bytes_that_is_valid_utf8(tmp_path, capsys):
    p = tmp_path / "task.yaml"
    p.write_bytes(b"name: t\x00\x00\x00\nobject: 1\n")
    code, out, err = cli(capsys, "validate", p)
    assert_one_error(code, out, err, "binary data")
    assert len((out + err).strip().splitlines()) == 1


def test_latin1_text_is_not_utf8(tmp_path, capsys):
    p = tmp_path / "task.yaml"
    p.write_bytes(yaml.safe_dump(task_dict(description="café"), allow_unicode=True).encode("latin-1"))
    code, out, err = cli(capsys, "validate", p)
    assert_one_error(code, out, err, "not UTF-8")
    assert "0xe9" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("command", ["validate", "plan", "run"])
def test_directory_instead_of_a_task_file(tmp_path, capsys, command):
    code, out, err = cli(capsys, command, tmp_path)
    assert_one_error(code, out, err, "is a directory, not a file")


def test_missing_task_file(tmp_path, capsys):
    assert_one_error(*cli(capsys, "validate", tmp_path / "nope.yaml"), "task file not found")


def _deny_reading(monkeypatch, target: Path) -> None:
    """Reading ``target`` raises PermissionError (chmod 000 does not stop root, whom the
    tests may run as; the module's ``open`` is what a non-root user would meet)."""
    def guarded_open(file, *args, **kwargs):
        if Path(file).resolve() == target.resolve():
            raise PermissionError(13, "Permission denied", str(file))
        return builtins.open(file, *args, **kwargs)

    for module in (yaml_input_mod, scene_mod):  # task files are read by yaml_input, mesh files by the scene
        monkeypatch.setattr(module, "open", guarded_open, raising=False)


def test_unreadable_task_file(tmp_path, capsys, monkeypatch):
    p = write_task(tmp_path, task_dict())
    p.chmod(0)
    _deny_reading(monkeypatch, p)
    try:
        code, out, err = cli(capsys, "validate", p)
    finally:
        p.chmod(0o644)
    assert_one_error(code, out, err, "permission denied")
    assert len(err.strip().splitlines()) == 1


def test_huge_task_file(tmp_path, capsys):
    text = yaml.safe_dump(task_dict()) + ("# padding padding padding padding padding padding\n" * 25_000)
    assert len(text) > task_mod.MAX_TASK_BYTES
    code, out, err = cli(capsys, "validate", write_task(tmp_path, text))
    assert_one_error(code, out, err, "too large")
    assert "1 MiB" in err


def test_a_task_just_under_the_cap_is_read(tmp_path, capsys):
    text = yaml.safe_dump(task_dict())
    text += "#" * (task_mod.MAX_TASK_BYTES - len(text) - 10) + "\n"
    code, out, err = cli(capsys, "validate", write_task(tmp_path, text))
    assert code == 0, err


@pytest.mark.parametrize("text", ["- 1\n- 2\n", "42\n", "just a string\n", "", "# only a comment\n", "null\n"],
                         ids=["list", "int", "string", "empty", "comment", "null"])
def test_yaml_that_is_not_a_mapping(tmp_path, capsys, text):
    assert_one_error(*cli(capsys, "validate", write_task(tmp_path, text)), "expected a mapping")


@pytest.mark.parametrize("value", ["{x: " + "[" * 5000 + "]" * 5000 + "}", "{x: " + "{a: " * 5000 + "1" + "}" * 5001,
                                   "\n" + "\n".join("  " * (i + 1) + "a:" for i in range(300)) + " 1"],
                         ids=["flow_lists", "flow_maps", "block_maps"])
def test_deeply_nested_yaml(tmp_path, capsys, value):
    text = yaml.safe_dump(task_dict()) + "backend_settings: " + value + "\n"
    assert_one_error(*cli(capsys, "validate", write_task(tmp_path, text)), "nested deeper than")


def _billion_laughs(levels=9, width=9) -> str:
    lines = ['a0: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, levels + 1):
        lines.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return "\n".join("  " + line for line in lines)


def test_billion_laughs_is_refused_quickly(tmp_path, capsys):
    text = yaml.safe_dump(task_dict()) + "backend_settings:\n" + _billion_laughs() + "\n"
    t0 = time.monotonic()
    code, out, err = cli(capsys, "validate", write_task(tmp_path, text))
    assert time.monotonic() - t0 < 10
    assert_one_error(code, out, err, "anchors and aliases are expanded")


def test_small_aliases_are_fine(tmp_path, capsys):
    text = yaml.safe_dump(task_dict()).replace("name: grasp_pull", "name: &n grasp_pull\ndescription: *n")
    assert "*n" in text
    code, out, err = cli(capsys, "validate", write_task(tmp_path, text))
    assert code == 0, err


def test_recursive_alias(tmp_path, capsys):
    text = yaml.safe_dump(task_dict()) + "backend_settings: &r {x: *r}\n"
    assert_one_error(*cli(capsys, "validate", write_task(tmp_path, text)), "alias refers to a value that contains it")


def test_duplicate_key(tmp_path, capsys):
    text = yaml.safe_dump(task_dict()) + "name: again\n"
    assert_one_error(*cli(capsys, "validate", write_task(tmp_path, text)), "duplicate key 'name'")


# -------------------------------------------------------------------------------- numbers


NON_FINITE = [
    ("size_nan", {"object.shape.size": [float("nan"), 0.09, 0.07]}, "object.shape.size"),
    ("size_inf", {"object.shape.size": [0.08, float("inf"), 0.07]}, "object.shape.size"),
    ("xy_nan", {"object.start.xy": [float("nan"), 0.0]}, "object.start.xy"),
    ("yaw_inf", {"object.start.yaw_deg": float("-inf")}, "object.start.yaw_deg"),
    ("goal_rpy_nan", {"goal.stable.rpy_deg": [0, float("nan"), 0]}, "goal.stable.rpy_deg"),
    ("friction_nan", {"object.friction": float("nan")}, "object.friction"),
    ("mass_inf", {"object.mass": float("inf")}, "object.mass"),
    ("timeout_nan", {"planner.timeout_s": float("nan")}, "planner.timeout_s"),
    ("timeout_inf", {"planner.timeout_s": float("inf")}, "planner.timeout_s"),
    ("replan_timeout_inf", {"execution": {"replan_timeout_s": float("inf")}}, "execution.replan_timeout_s"),
    ("surface_friction_nan", {"surfaces": [{"name": "table", "kind": "table", "friction": float("nan")}]},
     "surfaces.0.friction"),
    ("sampler_setting_nan", {"samplers": {"default": "gat_cvae", "settings": {"gat_cvae": {"latent_scale": float("nan")}}}},
     "gat_cvae.latent_scale: not a finite number"),
    ("noise_inf", {"perception": {"noise": {"lateral_px": float("inf")}}}, "perception.noise.lateral_px"),
    ("color_nan", {"object.color": [float("nan"), 0, 0, 1]}, "object.color"),
]


@pytest.mark.parametrize("name,changes,expected", NON_FINITE, ids=[c[0] for c in NON_FINITE])
def test_nan_and_inf_are_refused(tmp_path, capsys, name, changes, expected):
    code, out, err = cli(capsys, "validate", write_task(tmp_path, task_dict(**changes)))
    assert_one_error(code, out, err, expected)


ABSURD = [
    ("box_100m", {"object.shape.size": [100, 0.09, 0.07]}, "object.shape.size: each side must be within [0.005, 0.6] m"),
    ("box_1mm", {"object.shape.size": [0.001, 0.09, 0.07]}, "object.shape.size: each side must be within"),
    ("cylinder_10m", {"object.shape": {"type": "cylinder", "radius": 10, "height": 0.1}}, "object.shape.radius"),
    ("bottle_neck_wider", {"object.shape": {"type": "bottle", "radius": 0.02, "neck_radius": 0.03}}, "neck_radius"),
    ("mass_tonne", {"object.mass": 1000}, "object.mass"),
    ("start_100m_away", {"object.start": {"position": [100, 0, 0.2]}}, "object.start.position: each coordinate"),
    ("yaw_huge", {"object.start.yaw_deg": 1e9}, "object.start.yaw_deg"),
    ("surface_100m", {"surfaces": [{"name": "table", "kind": "table"},
                                   {"name": "s", "top": [0.4, 0.2, 0.2], "size": [100, 1, 1]}]}, "surfaces.1.size"),
    ("timeout_century", {"planner.timeout_s": 3e9}, "planner.timeout_s"),
    ("k_max_million", {"planner.k_max": 10**6}, "planner.k_max"),
    ("seed_negative", {"planner.seed": -1}, "planner.seed"),
    ("huge_int_size", {"object.shape.size": [10**400, 0.09, 0.07]}, "object.shape.size"),
    ("huge_int_timeout", {"planner.timeout_s": 10**400}, "planner.timeout_s"),
    ("n_points_huge", {"perception": {"n_points": 10**9}}, "perception.n_points"),
    ("name_with_slash", {"name": "../../etc"}, "name: expected a short printable name"),
]


@pytest.mark.parametrize("name,changes,expected", ABSURD, ids=[c[0] for c in ABSURD])
def test_absurd_values_are_refused(tmp_path, capsys, name, changes, expected):
    code, out, err = cli(capsys, "validate", write_task(tmp_path, task_dict(**changes)))
    assert_one_error(code, out, err, expected)


def test_values_at_the_bounds_are_accepted(tmp_path, capsys):
    data = task_dict(**{"object.shape.size": [0.6, 0.3, 0.005], "object.mass": 5.0})
    assert cli(capsys, "validate", write_task(tmp_path, data))[0] == 0


# ----------------------------------------------------------------------------- --set values


SET_VALUES = [
    ("planner.timeout_s=.nan", "--set planner.timeout_s: not a finite number"),
    ("object.shape.size=[.inf, 0.1, 0.1]", "--set object.shape.size.0: not a finite number"),
    ("object.shape.size=[100, 0.1, 0.1]", "object.shape.size: each side must be within"),
    ("planner.timeout_s=[unclosed", "--set planner.timeout_s: value is not valid YAML"),
    ("planner.timeout_s=" + "[" * 200 + "]" * 200, "nested deeper than"),
    ("no_equals_sign", "expected dotted.key=value"),
    ("skeleton.9=pull_right", "--set skeleton.9: no such place"),
    ("planner.k_max=ten", "planner.k_max"),
    ("object.start.xy=&a [*a]", "alias refers to a value that contains it"),
]


@pytest.mark.parametrize("value,expected", SET_VALUES, ids=[v[0][:30] for v in SET_VALUES])
def test_bad_set_values(capsys, value, expected):
    code, out, err = cli(capsys, "validate", ROOT / "tasks" / "grasp_pull.yaml", "--set", value)
    assert_one_error(code, out, err, expected)


def test_negative_seed_option(capsys):
    assert_one_error(*cli(capsys, "plan", ROOT / "tasks" / "grasp_pull.yaml", "--seed", "-1"), "--seed")


# ---------------------------------------------------------------------------------- meshes


def _mesh_task(tmp_path, mesh_file, **shape) -> Path:
    # an absolute start pose and a relative goal: the mesh is not needed to place the
    # object, and validation must read it all the same
    data = task_dict(**{"object.shape": {"type": "mesh", "file": str(mesh_file), **shape},
                        "object.start": {"position": [0.37, 0.0, 0.2]}, "goal": {"relative": {"xyz": [0.02, 0, 0]}}})
    return write_task(tmp_path, data)


def _box_obj(path: Path, extents=(0.05, 0.06, 0.07)) -> Path:
    import trimesh

    trimesh.creation.box(extents=list(extents)).export(str(path))
    return path


def test_a_real_mesh_is_valid(tmp_path, capsys):
    code, out, err = cli(capsys, "validate", _mesh_task(tmp_path, _box_obj(tmp_path / "box.obj")))
    assert code == 0, err


def _random_bytes(path: Path) -> Path:
    path.write_bytes(np.random.default_rng(1).bytes(3000))
    return path


BAD_MESHES = [
    ("random_obj", lambda d: _random_bytes(d / "m.obj"), "is not a mesh: no faces"),
    ("random_stl", lambda d: _random_bytes(d / "m.stl"), "object.shape.file"),
    ("empty_obj", lambda d: (d / "m.obj").write_bytes(b"") and None or d / "m.obj", "is not a mesh: no faces"),
    ("no_faces", lambda d: (d / "m.obj").write_text("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\n") and d / "m.obj",
     "no faces"),
    ("flat", lambda d: (d / "m.obj").write_text("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nf 1 2 3\n") and d / "m.obj",
     "each side of an object must be within"),
    ("fifty_metres", lambda d: _box_obj(d / "m.stl", (50, 60, 70)), "each side of an object must be within"),
    ("unknown_format", lambda d: (d / "m.xyz").write_text("hello\n") and d / "m.xyz", "cannot read mesh"),
    ("directory", lambda d: (d / "m.obj").mkdir() or d / "m.obj", "is a directory, not a file"),
    ("missing", lambda d: d / "none.obj", "mesh file not found"),
]


@pytest.mark.parametrize("name,make,expected", BAD_MESHES, ids=[m[0] for m in BAD_MESHES])
def test_a_mesh_that_is_not_a_mesh(tmp_path, capsys, name, make, expected):
    mesh = make(tmp_path)
    code, out, err = cli(capsys, "validate", _mesh_task(tmp_path, mesh))
    assert_one_error(code, out, err, expected)
    assert "object.shape.file" in err


def test_a_mesh_scaled_out_of_bounds(tmp_path, capsys):
    path = _mesh_task(tmp_path, _box_obj(tmp_path / "box.obj"), scale=100)
    assert_one_error(*cli(capsys, "validate", path), "set object.shape.scale")
    path = _mesh_task(tmp_path, _box_obj(tmp_path / "box.obj"), scale=float("nan"))
    assert_one_error(*cli(capsys, "validate", path), "object.shape.scale")


def test_an_unreadable_mesh(tmp_path, capsys, monkeypatch):
    mesh = _box_obj(tmp_path / "box.obj")
    _deny_reading(monkeypatch, mesh)
    assert_one_error(*cli(capsys, "validate", _mesh_task(tmp_path, mesh)), "permission denied")


# -------------------------------------------------------------------------------- datasets


def _sample(rng, k: int) -> Sample:
    pts = rng.uniform(-0.05, 0.05, (100, 3)).astype(np.float32)
    T = np.eye(4)
    T[:3, 3] = rng.uniform(-0.1, 0.1, 3)
    return Sample(points=pts, points_ds=pts, T_o=T, T_o_requested=T, T_pc={"right": np.eye(4)},
                  mask=pts[:, 2] < 0, surface_points=rng.uniform(-0.3, 0.3, (50, 3)).astype(np.float32),
                  object_id=k % 3, object_size=np.array([0.05, 0.06, 0.07]), seed=k)


def make_dataset(folder: Path, n_shards: int = 2, per_shard: int = 6) -> Path:
    """A small pull_right dataset of random (but well-formed) samples."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    shards = []
    for i in range(n_shards):
        part = [_sample(rng, i * per_shard + j) for j in range(per_shard)]
        name = f"shard-{i:05d}.npz"
        sha = write_shard(folder / name, part, ["right"], {"skill": "pull_right", "shard": i, "stats": {}})
        shards.append({"file": name, "shard": i, "samples": len(part), "sha256": sha, "seeds": [s.seed for s in part]})
    write_manifest(folder, {"skill": "pull_right", "arms": ["right"], "format_version": 1, "seed": 0,
                            "shard_size": per_shard, "mask_threshold": 0.006, "shards": shards,
                            "samples": n_shards * per_shard, "attempts": n_shards * per_shard, "stats": {}})
    return folder


def _rehash(folder: Path) -> None:
    """Make the manifest's hashes match the shards as they are now (a shard broken before
    it was hashed, so the hash check does not catch it)."""
    man = json.loads((folder / "manifest.json").read_text())
    for e in man["shards"]:
        e["sha256"] = sha256_of(folder / e["file"])
    (folder / "manifest.json").write_text(json.dumps(man))


def test_a_good_dataset_reads(tmp_path, capsys):
    folder = make_dataset(tmp_path / "d")
    assert len(read_shard(folder / "shard-00000.npz")[0]["seed"]) == 6
    code, out, err = cli(capsys, "datagen", "--inspect", folder)
    assert code == 0 and "pull_right" in out, err


def test_truncated_shard(tmp_path, capsys):
    folder = make_dataset(tmp_path / "d")
    shard = folder / "shard-00001.npz"
    shard.write_bytes(shard.read_bytes()[: shard.stat().st_size // 2])
    with pytest.raises(RpoError, match="shard-00001.npz: corrupt or truncated dataset shard"):
        read_shard(shard)
    _rehash(folder)
    code, out, err = cli(capsys, "datagen", "--inspect", folder)
    assert_one_error(code, out, err, "shard-00001.npz")
    code, out, err = cli(capsys, "train", "--skill", "pull_right", "--data", folder, "--out", tmp_path / "run",
                         "--epochs", "1")
    assert_one_error(code, out, err, "shard-00001.npz")
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("damage", ["empty", "random", "not_npz", "nan_points", "wrong_shape", "no_meta"])
def test_corrupt_shard(tmp_path, damage):
    folder = make_dataset(tmp_path / "d", n_shards=1)
    shard = folder / "shard-00000.npz"
    if damage == "empty":
        shard.write_bytes(b"")
    elif damage == "random":
        shard.write_bytes(b"PK\x03\x04" + np.random.default_rng(2).bytes(2000))
    elif damage == "not_npz":
        np.save(shard.with_suffix(".npy"), np.zeros(3))
        shard.with_suffix(".npy").rename(shard)
    else:
        with np.load(shard) as z:
            arrays = {k: z[k] for k in z.files}
        if damage == "nan_points":
            arrays["points_ds"][0, 0, 0] = np.nan
        elif damage == "wrong_shape":
            arrays["T_o"] = arrays["T_o"][:, :3]
        else:
            del arrays["meta"]
        with open(shard, "wb") as f:
            np.savez(f, **arrays)
    with pytest.raises(RpoError, match="shard-00000.npz"):
        read_shard(shard)


def _edit_json(change):
    def damage(text: str) -> str:
        man = json.loads(text)
        change(man)
        return json.dumps(man)

    return damage


MANIFESTS = [
    ("truncated", lambda text: text[: len(text) // 2], "not valid JSON"),
    ("empty", lambda text: "", "empty file"),
    ("binary", lambda text: "\udcff\udcfe" + text, "not UTF-8"),
    ("a_list", lambda text: "[1, 2]", "expected a JSON object"),
    ("nan", lambda text: text.replace('"mask_threshold": 0.006', '"mask_threshold": NaN'), "NaN"),
    ("shards_not_list", _edit_json(lambda m: m.update(shards={"x": m["shards"]})), "shards: expected a list"),
    ("path_escape", _edit_json(lambda m: m["shards"][0].update(file="../../etc/passwd")), "shards.0.file"),
    ("samples_text", _edit_json(lambda m: m["shards"][0].update(samples="many")), "shards.0.samples"),
    ("no_skill", _edit_json(lambda m: m.pop("skill")), "skill: expected a skill name"),
    ("deep", lambda text: "[" * 100_000 + "]" * 100_000, "not valid JSON"),
]


@pytest.mark.parametrize("name,damage,expected", MANIFESTS, ids=[m[0] for m in MANIFESTS])
def test_broken_manifest(tmp_path, capsys, name, damage, expected):
    folder = make_dataset(tmp_path / "d", n_shards=1)
    path = folder / "manifest.json"
    text = json.dumps(json.loads(path.read_text()))
    path.write_bytes(damage(text).encode("utf-8", "surrogateescape"))
    with pytest.raises(RpoError, match=expected):
        read_manifest(folder)
    assert_one_error(*cli(capsys, "datagen", "--inspect", folder), "manifest.json")
    assert_one_error(*cli(capsys, "train", "--skill", "pull_right", "--data", folder, "--out", tmp_path / "run"),
                     "manifest.json")
    assert_one_error(*cli(capsys, "datagen", "--skill", "pull_right", "--out", folder, "--resume"), "manifest.json")


def test_dataset_folder_that_is_a_file(tmp_path, capsys):
    f = tmp_path / "data"
    f.write_text("x")
    assert_one_error(*cli(capsys, "datagen", "--inspect", f), "not a dataset folder")
    assert_one_error(*cli(capsys, "datagen", "--skill", "pull_right", "--out", f, "--resume"), "is a file")


def test_resume_a_manifest_not_from_datagen(tmp_path, capsys):
    folder = make_dataset(tmp_path / "d", n_shards=1)
    man = json.loads((folder / "manifest.json").read_text())
    del man["seed"]
    (folder / "manifest.json").write_text(json.dumps(man))
    assert_one_error(*cli(capsys, "datagen", "--skill", "pull_right", "--out", folder, "--resume"),
                     "was not written by rpo datagen")


# ----------------------------------------------------------------------------- checkpoints


def test_truncated_model_card_for_init_from(tmp_path, capsys):
    card = tmp_path / "best.json"
    card.write_text(json.dumps({"format": "rpo-model-card", "model": {}, "skill": "pull_right", "arms": ["right"],
                                "weights": "best.safetensors"})[:40])
    folder = make_dataset(tmp_path / "d")
    code, out, err = cli(capsys, "train", "--skill", "pull_right", "--data", folder, "--out", tmp_path / "run",
                         "--init-from", card)
    assert_one_error(code, out, err, "best.json")
    assert not (tmp_path / "run").exists()


def test_skill_dataset_checks_the_manifest_against_the_shards(tmp_path):
    from rpo_framework.learning.data import SkillDataset

    folder = make_dataset(tmp_path / "d")
    assert len(SkillDataset(folder)) == 12
    man = json.loads((folder / "manifest.json").read_text())
    man["shards"][1]["samples"] = 7
    (folder / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(RpoError, match="shard-00001.npz: holds 6 samples, manifest.json says 7"):
        SkillDataset(folder)
    man["shards"][1] = dict(man["shards"][0])
    (folder / "manifest.json").write_text(json.dumps(man))
    with pytest.raises(RpoError, match="shard-00000.npz more than once"):
        SkillDataset(folder)


def test_truncated_model_card_named_by_a_task(tmp_path, capsys):
    """``rpo plan`` of a task whose learned sampler is given a truncated card: the sampler
    loads it while planning, and the RpoError ends the command with exit 2 and clean stdout."""
    card = tmp_path / "best.json"
    card.write_text('{"format": "rpo-model-card", "model": {"variant": "joint_')
    code, out, err = cli(capsys, "plan", ROOT / "tasks" / "grasp_pull.yaml", "--json", "--out", tmp_path / "run",
                         "--set", f"samplers.settings.gat_cvae.checkpoints={{grasp_reorient: {card}, pull_right: {card}}}")
    assert code == 2 and "Traceback" not in err and out == "", (out, err[-2000:])
    assert err.startswith(f"error: {card}") and err.count("error: ") == 1, err
