"""`rpo eval single-step`: protocol set-up, ablation files, --set, outputs, CLI errors,
and (slow) a tiny real run and its independence of the number of workers."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rpo_framework.datagen.generate import object_for
from rpo_framework.errors import RpoError
from rpo_framework.evaluation import single_step as ss
from rpo_framework.evaluation.problems import SIZE_RANGE, novel_cuboid

ROOT = Path(__file__).resolve().parents[2]
ABLATIONS = sorted((ROOT / "tasks" / "ablations").glob("*.yaml"))


def rpo(*args, timeout=900):
    return subprocess.run([sys.executable, "-m", "rpo_framework.cli", *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=timeout)


def one_message(stderr: str) -> bool:
    return stderr.count("error:") == 1 and "Traceback" not in stderr


# ------------------------------------------------------------------------ set-up (fast)

def test_ablation_files_parse_and_name_real_samplers():
    names = {p.stem for p in ABLATIONS}
    assert {"heuristic", "gat_joint_mask", "gat_indep_mask", "gat_joint_trans", "pointnet_joint_mask"} <= names
    specs = ss.resolve_samplers([], [str(p) for p in ABLATIONS])  # creates each sampler: settings are valid
    by_key = {s.key: s for s in specs}
    assert by_key["heuristic"].sampler == "heuristic"
    assert by_key["gat_indep_mask"].sampler == "gat_cvae" and by_key["gat_indep_mask"].settings["variant"] == "indep_mask"
    assert by_key["gat_joint_trans"].settings["variant"] == "joint_trans"
    assert by_key["pointnet_joint_mask"].sampler == "pointnet_cvae"
    assert len({s.label for s in specs}) == len(specs)


def test_set_overrides_all_or_one_sampler():
    files = [str(ROOT / "tasks/ablations/gat_joint_mask.yaml"), str(ROOT / "tasks/ablations/gat_indep_mask.yaml")]
    specs = ss.resolve_samplers(["gat_cvae"], files, ["mask_threshold=0.4", "gat_indep_mask.contact=mean",
                                                      "checkpoints.pull_right=/tmp/x"])
    assert all(s.settings["mask_threshold"] == 0.4 for s in specs)
    assert [s.settings.get("contact") for s in specs] == [None, None, "mean"]
    assert all(s.settings["checkpoints"] == {"pull_right": "/tmp/x"} for s in specs)
    specs = ss.resolve_samplers(["gat_cvae"], [], ["variant=indep_mask"])
    assert specs[0].label == "gat_cvae:indep_mask"
    with pytest.raises(RpoError, match="no_such_setting: unknown setting"):
        ss.resolve_samplers(["heuristic"], [], ["no_such_setting=1"])


@pytest.mark.parametrize("text,expected", [
    ("sampler: [unclosed", "not valid YAML"),
    ("- a\n- b\n", "expected a mapping"),
    ("settings: {variant: joint_mask}\n", "'sampler' must name"),
    ("sampler: gat_cvae\nvariant: joint_mask\n", "unknown keys"),
    ("sampler: gat_cvae\nsettings: [1, 2]\n", "'settings' must be a mapping"),
])
def test_bad_ablation_files(tmp_path, text, expected):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(RpoError, match=expected):
        ss.load_ablation(p)


def test_problems_are_seeded_novel_and_prefix_stable():
    a = ss.problems("pull_right", objects=19, poses=6, seed=0)
    assert len(a) == 19 * 6 and [(p.object, p.pose) for p in a[:7]] == [(0, 0), (0, 1), (0, 2), (0, 3), (0, 4),
                                                                          (0, 5), (1, 0)]
    b = ss.problems("pull_right", objects=3, poses=2, seed=0)
    assert [(p.size, p.start, p.backend_seed) for p in b] == \
        [(p.size, p.start, p.backend_seed) for p in a if p.object < 3 and p.pose < 2]
    sizes = np.array([novel_cuboid(0, i) for i in range(19)])
    assert np.all(sizes >= SIZE_RANGE[0]) and np.all(sizes <= SIZE_RANGE[1])
    assert len({tuple(s) for s in sizes}) == 19
    training = {tuple(object_for(i)) for i in range(2000)} | {tuple(object_for(100_000 * s + i))
                                                                for s in range(20) for i in range(200)}
    assert not training & {tuple(s) for s in sizes}
    assert ss.problems("pull_right", 2, 2, seed=1)[0].size != a[0].size
    (x0, x1), (y0, y1) = ss.start_region("grasp_reorient")
    for p in ss.problems("grasp_reorient", 4, 6, seed=0):
        assert x0 <= p.start["xy"][0] <= x1 and y0 <= p.start["xy"][1] <= y1
        assert tuple(p.start["rpy_deg"]) in ss.FACE_DOWN_RPY
        assert -180.0 <= p.start["yaw_deg"] <= 180.0


def _record(label, obj, success, feasible=True, cm=1.0, deg=5.0, contact=True, attempts=2):
    return {"sampler": label, "sampler_name": label, "settings": "{}", "skill": "pull_right", "object": obj,
            "pose": 0, "trial_seed": 1, "size_x": 0.06, "size_y": 0.07, "size_z": 0.08, "start_x": 0.3,
            "start_y": 0.0, "start_yaw_deg": 0.0, "face": 0, "proposals": 15, "attempts": attempts if feasible else 15,
            "feasible": feasible, "executed": feasible, "success": success,
            "error_cm": cm if feasible else float("nan"), "error_deg": deg if feasible else float("nan"),
            "contact_kept": contact and feasible, "reason": "", "failures": json.dumps({} if feasible else {"x": 15}),
            "sample_s": 0.0, "check_s": 0.0, "exec_s": 0.0, "wall_s": 0.0, "error": ""}


def test_summary_and_files(tmp_path):
    specs = [ss.SamplerSpec("a", "a", key="a"), ss.SamplerSpec("b", "b", key="b")]
    recs = [_record("a", 0, True, cm=1.0), _record("a", 1, False, cm=5.0, contact=False), _record("a", 2, False, False),
            _record("b", 0, True, cm=0.5, deg=2.0, attempts=1)]
    rows = ss.summarise(recs, specs)
    a, b = rows
    assert (a["trials"], a["successes"], a["feasible"], a["executed"]) == (3, 1, 2, 2)
    assert a["success_rate"] == pytest.approx(1 / 3) and a["feasible_rate"] == pytest.approx(2 / 3)
    assert a["contact_kept_rate"] == pytest.approx(0.5) and a["mean_error_cm"] == pytest.approx(3.0)
    lo, hi = a["success_ci95"]
    assert lo < 1 / 3 < hi and a["infeasible_modes"] == {"x": 15}
    assert b["success_rate"] == 1.0 and b["mean_attempts_to_feasible"] == 1.0
    summary = ss.summary_dict("pull_right", rows, objects=3, poses=1, attempts=15, seed=0, backend="pybullet")
    files = ss.write_outputs("pull_right", recs, rows, tmp_path, summary)
    with open(files["csv"]) as f:
        reader = csv.DictReader(f)
        assert reader.fieldnames == ss.CSV_FIELDS and len(list(reader)) == 4
    for k in ("success_png", "breakdown_png"):
        assert Path(files[k]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads(Path(files["summary_json"]).read_text())
    assert data["samplers"][0]["label"] == "a" and data["protocol"]["trials_per_sampler"] == 3
    json.loads(ss.to_json(summary))  # NaN-free


# -------------------------------------------------------------------------- CLI errors

@pytest.mark.parametrize("args,expected", [
    (["--skill", "juggle", "--sampler", "heuristic"], "unknown skill 'juggle'"),
    (["--skill", "pull_right", "--sampler", "clairvoyant"], "unknown sampler 'clairvoyant'"),
    (["--skill", "pull_right", "--ablation", "tasks/ablations/nope.yaml"], "ablation file not found"),
    (["--skill", "pull_right"], "name at least one sampler"),
    (["--skill", "pull_right", "--sampler", "heuristic", "--set", "bogus=1"], "bogus: unknown setting"),
    (["--skill", "pull_right", "--sampler", "heuristic", "--objects", "0"], "--objects must be at least 1"),
])
def test_cli_errors_exit_2_with_one_message(tmp_path, args, expected):
    r = rpo("eval", "single-step", *args, "--json", "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stderr
    assert expected in r.stderr and one_message(r.stderr), r.stderr
    assert r.stdout == ""


def test_cli_bad_ablation_file(tmp_path):
    bad = tmp_path / "row.yaml"
    bad.write_text("sampler: gat_cvae\nsetting: {variant: joint_mask}\n")
    r = rpo("eval", "single-step", "--skill", "pull_right", "--ablation", str(bad))
    assert r.returncode == 2 and "unknown keys" in r.stderr and one_message(r.stderr), r.stderr


@pytest.mark.parametrize("content", [b"\x89PNG\r\n\x1a\n\x00\xff\xfe binary", b"a: &a [*a]\n", None])
def test_cli_ablation_file_that_is_not_text_is_one_message(tmp_path, content):
    bad = tmp_path / "row.yaml"
    if content is None:
        bad.mkdir()  # a directory instead of a file
    else:
        bad.write_bytes(content)
    r = rpo("eval", "single-step", "--skill", "pull_right", "--ablation", str(bad))
    assert r.returncode == 2 and one_message(r.stderr) and "Traceback" not in r.stderr, r.stderr


def test_cli_missing_checkpoint_is_one_clear_message(tmp_path):
    r = rpo("eval", "single-step", "--skill", "pull_right", "--sampler", "gat_cvae", "--set",
            f"checkpoints={tmp_path / 'no_models'}", "--objects", "1", "--poses", "1", "--workers", "1",
            "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stderr
    assert "no trained joint_mask model for skill 'pull_right'" in r.stderr and "rpo train" in r.stderr
    assert one_message(r.stderr), r.stderr


# ------------------------------------------------------------------ real runs (slow)

def _outcomes(csv_path):
    with open(csv_path) as f:
        return [{k: v for k, v in row.items() if k not in ss.TIMING_FIELDS} for row in csv.DictReader(f)]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("single_step")
    r = rpo("eval", "single-step", "--skill", "pull_right", "--sampler", "heuristic,oracle", "--objects", "2",
            "--poses", "1", "--workers", "1", "--seed", "3", "--json", "--out", str(out))
    assert r.returncode == 0, r.stderr[-3000:]
    return out, json.loads(r.stdout)


@pytest.mark.slow
def test_tiny_run_writes_csv_png_json(tiny_run):
    out, data = tiny_run
    assert data["skill"] == "pull_right" and data["protocol"]["objects"] == 2 and data["protocol"]["poses"] == 1
    assert [s["label"] for s in data["samplers"]] == ["heuristic", "oracle"]
    for s in data["samplers"]:
        assert {"trials", "successes", "success_rate", "success_ci95", "mean_error_cm", "mean_error_deg",
                "contact_kept_rate", "feasible_rate", "mean_attempts_to_feasible", "infeasible_modes"} <= set(s)
        assert s["trials"] == 2 and 0.0 <= s["success_rate"] <= 1.0
        lo, hi = s["success_ci95"]
        assert 0.0 <= lo <= s["success_rate"] <= hi + 1e-9 <= 1.0 + 1e-9
    rows = _outcomes(out / "trials.csv")
    assert len(rows) == 4 and set(rows[0]) == set(ss.CSV_FIELDS) - set(ss.TIMING_FIELDS)
    for row in rows:
        assert row["error"] == ""
        if row["success"] == "True":
            assert row["feasible"] == "True" and float(row["error_cm"]) <= 3.0 and float(row["error_deg"]) <= 20.0
    assert (out / "success.png").stat().st_size > 1000 and (out / "breakdown.png").stat().st_size > 1000
    assert json.loads((out / "summary.json").read_text())["samplers"] == data["samplers"]
    # the privileged oracle on pull: every trial finds a feasible sample
    assert data["samplers"][1]["feasible_rate"] == 1.0


@pytest.mark.slow
def test_results_do_not_depend_on_workers(tmp_path):
    # The oracle only: the heuristic's plane segmentation (Open3D segment_plane, RANSAC run
    # in parallel threads) is not reproducible from run to run even within one process.
    outs = []
    for w in (1, 2):
        r = rpo("eval", "single-step", "--skill", "pull_right", "--sampler", "oracle", "--objects", "2", "--poses", "2",
                "--workers", str(w), "--seed", "5", "--json", "--out", str(tmp_path / f"w{w}"))
        assert r.returncode == 0, r.stderr[-3000:]
        outs.append(_outcomes(tmp_path / f"w{w}" / "trials.csv"))
    assert outs[0] == outs[1] and len(outs[0]) == 4
