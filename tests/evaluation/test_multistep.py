"""`rpo eval multistep`: problems on every shape, options, per-step failure attribution,
summaries, CLI errors, and (slow) a two-problem run whose per-trial results do not
depend on the number of workers, written as CSV, JSON and a report with plots."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rpo_framework.cli import main
from rpo_framework.errors import RpoError
from rpo_framework.evaluation import multistep as ms
from rpo_framework.evaluation.multistep_records import CSV_FIELDS, TIMING_FIELDS, write_trials
from rpo_framework.evaluation.multistep_summary import summarise
from rpo_framework.evaluation.multistep_trials import StepFailures, make_jobs
from rpo_framework.evaluation.problems import (FACE_DOWN_RPY, LYING, SHAPE_RANGES, SIZE_RANGE, SKELETONS, SKIPPED,
                                               STANDING, is_flip, random_problem, shape_ranges, skeleton_skills)
from rpo_framework.evaluation.single_step import SamplerSpec
from rpo_framework.task import parse_task

ROOT = Path(__file__).resolve().parents[2]


def cli(capsys, *args):
    code = main([str(a) for a in args])
    c = capsys.readouterr()
    return code, c.out, c.err


def one_error(code, err, expected):
    return code == 2 and err.count("error: ") == 1 and "Traceback" not in err and expected in err


# ------------------------------------------------------------------------- problems

def test_cuboid_problems_are_the_original_benchmark_draws():
    for sk in SKELETONS:
        for seed in (1000, 1001, 1234):
            p = random_problem(sk, seed)
            rng = np.random.default_rng(seed)  # the draws of the original benchmark, in order
            size = [round(float(s), 4) for s in rng.uniform(*SIZE_RANGE, 3)]
            face0 = int(rng.integers(6))
            face1 = int(rng.choice([f for f in range(6) if f != face0]))
            assert p.size == size and p.start["rpy_deg"] == list(FACE_DOWN_RPY[face0])
            assert p.goal["rpy_deg"] == list(FACE_DOWN_RPY[face1]) and p.shape is None
            task = p.task_dict("heuristic", 60.0)
            assert task["name"] == f"{sk}-{seed}" and task["object"]["shape"] == {"type": "cuboid", "size": size}
            assert task["skeleton"] == SKELETONS[sk] and "noise" not in task["perception"]
            assert p == random_problem(sk, seed)


def test_round_shapes_poses_skills_and_ranges():
    for seed in range(1000, 1010):
        cyl = random_problem("PG", seed, "cylinder")
        assert cyl.start["rpy_deg"] == STANDING and cyl.goal["rpy_deg"] == LYING  # pulled standing, laid down
        gp = random_problem("GP", seed, "cylinder")
        assert gp.start["rpy_deg"] == LYING and gp.goal["rpy_deg"] == STANDING
        (r0, r1), (h0, h1) = SHAPE_RANGES["cylinder"]["radius"], SHAPE_RANGES["cylinder"]["height"]
        assert r0 <= cyl.shape["radius"] <= r1 and h0 <= cyl.shape["height"] <= h1
        b = random_problem("PGP", seed, "bottle")
        assert b.skills == ["pull_right", "pick_place", "pull_right"] and b.start["rpy_deg"] == b.goal["rpy_deg"] == STANDING
        assert b.shape["neck_radius"] < b.shape["radius"] and b.shape["neck_height"] < b.shape["height"]
        assert not is_flip(cyl) and not is_flip(b)
        for p in (cyl, gp, b):
            t = parse_task(p.task_dict("heuristic", 30.0, noise=True))
            assert t.object.shape.type == p.shape_type and t.perception.noise.enabled
    assert [c.name for c in parse_task(random_problem("PG", 3, "bottle").task_dict("heuristic", 9)).preconditions["pick_place"]] \
        == ["reorient_region"]
    assert skeleton_skills("GP", "bottle") == ["pick_place", "pull_right"]
    with pytest.raises(ValueError, match="rolls"):
        random_problem("PGP", 1000, "cylinder")
    with pytest.raises(ValueError, match="unknown shape"):
        random_problem("PG", 1000, "sphere")
    narrow = random_problem("PG", 7, "cylinder", {"radius": (0.03, 0.03)})
    assert narrow.shape["radius"] == 0.03
    with pytest.raises(ValueError, match="no parameter"):
        shape_ranges("bottle", {"side": (0.1, 0.2)})
    with pytest.raises(ValueError, match="below 1"):
        shape_ranges("bottle", {"neck_radius_ratio": (0.5, 1.2)})


def test_option_parsing():
    assert ms.parse_skeletons(["P->G,gp", "PGP", "PG"]) == ["PG", "GP", "PGP"]
    assert ms.parse_skeletons(None) == list(SKELETONS)
    assert ms.parse_shapes(["cylinder,bottle"]) == ["cylinder", "bottle"]
    rg = ms.parse_ranges(["cylinder.radius=0.02:0.03", "cuboid.side=0.06,0.08"], ["cuboid", "cylinder"])
    assert rg["cylinder"]["radius"] == [0.02, 0.03] and rg["cuboid"]["side"] == [0.06, 0.08] and "bottle" not in rg
    for bad, msg in (("cylinder.radius=0.03", "LOW:HIGH"), ("cone.radius=1:2", "unknown shape"),
                     ("cylinder.side=0.1:0.2", "no parameter"), ("cylinder.radius=0.04:0.02", "LOW <= HIGH")):
        with pytest.raises(RpoError, match=msg):
            ms.parse_ranges([bad], ["cylinder"])
    assert ms.noise_settings(False) is None
    ns = ms.noise_settings(True)
    assert ns["enabled"] and set(ms.NOISE_KEYS) <= set(ns)
    assert ms.noise_settings(False, ["lateral_px=1.5"])["lateral_px"] == 1.5  # --noise-set implies --noise
    with pytest.raises(RpoError, match="unknown noise parameters"):
        ms.noise_settings(True, ["width=3"])
    with pytest.raises(RpoError, match="axial_base"):
        ms.noise_settings(True, ["axial_base=-1"])


def test_jobs_are_seed_major_and_skip_what_makes_no_sense():
    specs = [SamplerSpec("a", "heuristic", key="a"), SamplerSpec("b", "heuristic", key="b")]
    jobs, skipped = make_jobs(["cuboid", "cylinder"], ["PG", "PGP"], specs, trials=2, seed=5, budget_s=9,
                                 backend="pybullet", noise=None, ranges={})
    assert skipped == [{"shape": "cylinder", "skeleton": "PGP", "reason": SKIPPED["cylinder", "PGP"]}]
    assert [(j.seed, j.shape, j.skeleton, j.spec.label) for j in jobs[:6]] == [
        (5, "cuboid", "PG", "a"), (5, "cuboid", "PG", "b"), (5, "cuboid", "PGP", "a"), (5, "cuboid", "PGP", "b"),
        (5, "cylinder", "PG", "a"), (5, "cylinder", "PG", "b")]
    assert len(jobs) == 2 * 3 * 2 and [j.index for j in jobs] == list(range(12))


# ------------------------------------------------------ failures attributed to steps

def _report(step, passes, failures, buffers):
    return {"pass": passes, "step": step, "samples": 0, "buffers": buffers, "failures": failures}


def test_step_failures_found_timeout_and_replans():
    tr = StepFailures(3)
    tr(_report(0, 1, {"infeasible_path": 4}, [1, 3, 0]))
    tr(_report(1, 1, {"infeasible_path": 5, "precondition": 2}, [1, 3, 1]))
    tr(_report(2, 1, {"infeasible_path": 9, "precondition": 2}, [1, 3, 1]))
    tr(_report(0, 2, {"infeasible_path": 10, "precondition": 2}, [1, 5, 1]))
    # the search ends in step 1 or 2 after this: found -> the last step
    by_step = tr.finish({"infeasible_path": 12, "precondition": 3, "no_sample": 0}, found=True)
    assert by_step == [{"infeasible_path": 5}, {"precondition": 2, "infeasible_path": 1},
                       {"precondition": 1, "infeasible_path": 6}]
    # a timeout after step 0 with step 1's buffer empty: the rest belongs to step 2
    tr = StepFailures(3)
    tr(_report(0, 1, {"infeasible_path": 4}, [1, 0, 2]))
    tr(_report(0, 1, {"infeasible_path": 100}, [1, 0, 2]))  # a replan's search (pass 1, step 0 again): ignored
    assert tr.finish({"infeasible_path": 6, "colliding_goal": 1}, found=False) == [
        {"infeasible_path": 4}, {}, {"colliding_goal": 1, "infeasible_path": 2}]
    # nothing reported at all (a timeout in the first step)
    assert StepFailures(2).finish({"precondition": 3}, found=False) == [{"precondition": 3}, {}]


# -------------------------------------------------------------------------- summaries

def _rec(seed, sampler="heuristic", skeleton="PG", success=True, found=True, flip=False, shape="cuboid", noise=False,
         samples=40, t=2.0, failures=None, outcome=None, failed_step=None, failed_skill=""):
    skills = skeleton_skills(skeleton, shape)
    return {"shape": shape, "skeleton": skeleton, "skills": skills, "sampler": sampler, "sampler_name": sampler,
            "settings": {}, "seed": seed, "noise": noise, "flip": flip, "object": {}, "budget_s": 60.0,
            "backend": "pybullet", "plan_found": found, "success": success,
            "outcome": outcome or ("success" if success else "no_plan" if not found else "off_goal"),
            "failed_step": failed_step, "failed_skill": failed_skill, "exec_reason": "",
            "planning_time_s": t if found else 60.0, "samples": samples, "samples_per_step": [samples] * len(skills),
            "failures": failures or {}, "failures_by_step": [dict(failures or {})] + [{}] * (len(skills) - 1),
            "pose_error_cm": 0.5 if success else None, "pose_error_deg": 2.0 if success else None,
            "steps_executed": len(skills) if found else 0, "replans": 0, "retries": 0, "wall_s": 5.0, "error": ""}


def test_summarise_rates_intervals_flips_and_failures():
    recs = [_rec(1, t=1.0, failures={"precondition": 2}), _rec(2, t=3.0, flip=True, success=False, outcome="step_missed",
                                                                 failed_step=1, failed_skill="grasp_reorient"),
            _rec(3, found=False, success=False, samples=900, failures={"infeasible_path": 7}), _rec(4, t=8.0),
            _rec(1, sampler="gat_cvae")]
    rows = summarise(recs)
    assert [(r["sampler"], r["trials"]) for r in rows] == [("heuristic", 4), ("gat_cvae", 1)]
    h = rows[0]
    assert (h["successes"], h["plans_found"]) == (2, 3) and h["success_rate"] == 0.5 and h["plan_found_rate"] == 0.75
    lo, hi = h["plan_found_ci95"]
    assert lo < 0.75 < hi and h["success_ci95"][0] < 0.5 < h["success_ci95"][1]
    assert h["planning_time_s"]["median"] == 3.0 and h["planning_time_s"]["mean"] == pytest.approx(4.0)
    assert h["samples_per_found_plan"]["mean"] == 40 and h["samples_per_failed_search"]["mean"] == 900
    assert h["failures"] == {"precondition": 2, "infeasible_path": 7}
    assert h["failure_trials_rate"] == {"precondition": 0.25, "infeasible_path": 0.25}
    assert h["failures_by_step"][0]["skill"] == "pull_right" and h["failures_by_step"][0]["infeasible_path"] == 7
    assert h["failures_by_step"][1]["missed_in_execution"] == 1 and h["missed_by_skill"] == {"grasp_reorient": 1}
    assert h["flip"]["trials"] == 1 and h["flip"]["successes"] == 0 and h["no_flip"]["successes"] == 2
    assert h["outcomes"] == {"success": 2, "no_plan": 1, "step_missed": 1}
    assert h["pose_error_cm"]["mean"] == 0.5 and h["seeds"] == [1, 4]
    json.loads(ms.to_json({"rows": rows}))  # NaN-free JSON


def test_trials_files_round_trip(tmp_path):
    from rpo_framework.evaluation.report_results import load_results

    recs = [_rec(1), _rec(2, found=False, success=False)]
    files = write_trials(recs, tmp_path)
    with open(files["csv"]) as f:
        assert csv.DictReader(f).fieldnames == CSV_FIELDS
    from_csv = load_results([files["csv"]]).records
    from_json = load_results([files["trials_json"]]).records
    for a, b in zip(from_csv, from_json):
        a.pop("_source"), b.pop("_source")
        assert a == b
    assert [r["seed"] for r in from_json] == [1, 2] and from_json[1]["planning_time_s"] == 60.0


# -------------------------------------------------------------------------- CLI errors

@pytest.mark.parametrize("args,expected", [
    (["--skeletons", "PXG"], "unknown skeleton 'PXG'"),
    (["--sampler", "clairvoyant"], "unknown sampler 'clairvoyant'"),
    (["--shapes", "cuboid,sphere"], "unknown shape 'sphere'"),
    (["--range", "bottle.height=0.2"], "expected two numbers LOW:HIGH"),
    (["--noise-set", "axial_base=oops"], "axial_base"),
    (["--trials", "0"], "--trials must be at least 1"),
    (["--budget-s", "-5"], "--budget-s must be a positive"),
    (["--executor", "slurm"], "--executor must be local or ray"),
    (["--workers", "0"], "--workers must be at least 1"),
    (["--address", "10.0.0.1:6379"], "--address is for --executor ray"),
    (["--sampler", "heuristic", "--set", "bogus=1"], "bogus: unknown setting"),
    (["--backend", "mujoco"], "unknown backend 'mujoco'"),
    (["--shapes", "cylinder", "--skeletons", "PGP"], "nothing to run"),
])
def test_cli_errors_exit_2_with_one_message(capsys, tmp_path, args, expected):
    if "--sampler" not in args:
        args = [*args, "--sampler", "heuristic"]
    code, out, err = cli(capsys, "eval", "multistep", *args, "--out", tmp_path / "out")
    assert one_error(code, err, expected), err
    assert not (tmp_path / "out").exists()


def test_cli_out_that_holds_results_is_refused(capsys, tmp_path):
    (tmp_path / "summary.json").write_text("{}")
    code, _, err = cli(capsys, "eval", "multistep", "--sampler", "heuristic", "--out", tmp_path)
    assert one_error(code, err, "already holds multi-step results"), err


def test_resume_keeps_the_trials_of_the_same_command_and_refuses_others(tmp_path):
    from rpo_framework.evaluation.multistep_trials import _base_record

    specs = [SamplerSpec("heuristic", "heuristic", key="heuristic")]
    jobs, _ = make_jobs(["cuboid"], ["PG"], specs, trials=3, seed=1001, budget_s=60.0, backend="pybullet", noise=None,
                        ranges={})
    recs = [dict(_base_record(j), outcome="success", success=True) for j in jobs[:2]]
    path = tmp_path / "trials.jsonl"
    # a stopped run: the second record cut short
    path.write_text(json.dumps(recs[0]) + "\n" + json.dumps(recs[1])[:40])
    kept = ms.resumable_trials(tmp_path, jobs)
    assert [r["seed"] for r in kept] == [1001]
    assert ms.resumable_trials(tmp_path / "none", jobs) == []
    # trials of another command: another seed range, another budget
    path.write_text(json.dumps(recs[0]) + "\n")
    later, _ = make_jobs(["cuboid"], ["PG"], specs, trials=3, seed=1002, budget_s=60.0, backend="pybullet",
                         noise=None, ranges={})
    with pytest.raises(RpoError, match="does not ask for .*seed 1001"):
        ms.resumable_trials(tmp_path, later)
    slower, _ = make_jobs(["cuboid"], ["PG"], specs, trials=3, seed=1001, budget_s=30.0, backend="pybullet",
                          noise=None, ranges={})
    with pytest.raises(RpoError, match="another budget"):
        ms.resumable_trials(tmp_path, slower)
    path.write_text("not json\n" + json.dumps(recs[0]) + "\n")
    with pytest.raises(RpoError, match="line 1 is not a trial record"):
        ms.resumable_trials(tmp_path, jobs)


def test_help_of_both_commands(capsys):
    for cmd, words in (("multistep", ("--skeletons", "--sampler", "--noise", "--shapes", "--range", "--executor",
                                      "--budget-s", "--workers", "--trials", "--seed", "--out", "--resume")),
                       ("report", ("RESULTS", "--out", "--title"))):
        code, out, _ = cli(capsys, "eval", cmd, "--help")
        assert code == 0 and all(w in out for w in words), out


def test_missing_model_stops_the_run_with_one_message(tmp_path):
    r = subprocess.run([sys.executable, "-m", "rpo_framework.cli", "eval", "multistep", "--skeletons", "GP",
                        "--sampler", "gat_cvae", "--set", f"checkpoints={tmp_path / 'no_models'}", "--trials", "1",
                        "--workers", "1", "--budget-s", "5", "--out", str(tmp_path / "out")],
                       capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert r.returncode == 2 and "no trained joint_mask model" in r.stderr, r.stderr[-2000:]
    assert r.stderr.count("error:") == 1 and "Traceback" not in r.stderr
    assert not (tmp_path / "out").exists()  # nothing was measured: no result folder is left


# ---------------------------------------------------------------- a real run (slow)

def _outcomes(path):
    return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in json.loads(Path(path).read_text())]


@pytest.fixture(scope="module")
def two_problems(tmp_path_factory):
    """P->G, two problems (seeds 1001 and 1002, which the heuristic plans in a few seconds,
    far inside the budget), one worker."""
    w1 = tmp_path_factory.mktemp("multistep") / "w1"
    r = subprocess.run([sys.executable, "-m", "rpo_framework.cli", "eval", "multistep", "--skeletons", "PG", "--sampler",
                        "heuristic", "--trials", "2", "--seed", "1001", "--budget-s", "60", "--workers", "1", "--json",
                        "--out", str(w1)], capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    return w1, json.loads(r.stdout)


@pytest.mark.slow
def test_two_problem_run_files_report_and_worker_independence(two_problems, tmp_path):
    """The two problems with 1 worker (``rpo eval multistep``) and with 2 workers (the
    benchmark script, its old flags): the same per-trial results; then the report."""
    w1, summary = two_problems
    w2 = tmp_path / "w2"
    assert summary == json.loads((w1 / "summary.json").read_text())
    assert "eval multistep --skeletons PG" in summary["command"] and summary["protocol"]["seeds"] == [1001, 1002]
    row = summary["rows"][0]
    assert (row["skeleton"], row["sampler"], row["trials"]) == ("PG", "heuristic", 2)
    assert {"success_rate", "success_ci95", "plan_found_rate", "plan_found_ci95", "planning_time_s",
            "samples_per_found_plan", "failures", "failures_by_step", "flip", "no_flip"} <= set(row)
    with open(w1 / "trials.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and [r["seed"] for r in rows] == ["1001", "1002"] and all(not r["error"] for r in rows)
    for rec in json.loads((w1 / "trials.json").read_text()):
        assert rec["plan_found"] and rec["samples"] > 0  # found well inside the budget
        # the per-step failures add up to the plan's
        total = {}
        for step in rec["failures_by_step"]:
            for k, v in step.items():
                total[k] = total.get(k, 0) + v
        assert total == rec["failures"]
        if rec["success"]:
            assert rec["pose_error_cm"] <= 3.0 and rec["pose_error_deg"] <= 20.0

    csv_copy = tmp_path / "copy.csv"
    r = subprocess.run([sys.executable, "benchmarks/multistep.py", "--sampler", "heuristic", "--trials", "2",
                        "--budget-s", "60", "--workers", "2", "--seed", "1001", "--skeletons", "PG", "--csv",
                        str(csv_copy), "--out", str(w2)], capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert _outcomes(w1 / "trials.json") == _outcomes(w2 / "trials.json")
    assert csv_copy.read_text() == (w2 / "trials.csv").read_text()
    assert json.loads((w2 / "summary.json").read_text())["command"].startswith("python benchmarks/multistep.py")

    rep = tmp_path / "report"
    r = subprocess.run([sys.executable, "-m", "rpo_framework.cli", "eval", "report", str(w1), str(w2 / "trials.csv"),
                        "--out", str(rep)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    text = (rep / "REPORT.md").read_text()
    assert "## Table 1" in text and "P→G | heuristic | 2 |" in text and summary["command"] in text
    assert "2 multi-step trials given more than once were merged" in text and "disagreed" not in text
    pngs = sorted((rep / "report-plots").glob("*.png"))
    assert pngs and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    for p in pngs:
        assert f"report-plots/{p.name}" in text


@pytest.mark.slow
def test_a_stopped_run_resumed_gives_the_full_run(two_problems, tmp_path):
    """The first trial of the two and half a line of the second, as a stopped run leaves
    them; ``--resume`` runs only the second and writes what the whole run wrote."""
    w1, summary = two_problems
    part = tmp_path / "part"
    part.mkdir()
    lines = (w1 / "trials.jsonl").read_text().splitlines()
    (part / "trials.jsonl").write_text(lines[0] + "\n" + lines[1][:50])
    r = subprocess.run([sys.executable, "-m", "rpo_framework.cli", "eval", "multistep", "--skeletons", "PG", "--sampler",
                        "heuristic", "--trials", "2", "--seed", "1001", "--budget-s", "60", "--workers", "1", "--json",
                        "--out", str(part), "--resume"], capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    resumed = json.loads(r.stdout)
    assert resumed["resumed_trials"] == 1 and "1 of 2 trials are in" in r.stderr
    assert _outcomes(part / "trials.json") == _outcomes(w1 / "trials.json")
    strip = lambda rows: [{k: v for k, v in row.items() if k != "planning_time_s"} for row in rows]
    assert strip(resumed["rows"]) == strip(summary["rows"])


@pytest.mark.slow
def test_ray_executor_gives_the_local_result(two_problems, tmp_path):
    """``--executor ray`` (a local Ray instance, one CPU): the trial of seed 1001 as the
    local run made it; the workers get the code shipped by the driver."""
    w1, _ = two_problems
    r = subprocess.run([sys.executable, "-m", "rpo_framework.cli", "eval", "multistep", "--skeletons", "PG", "--sampler",
                        "heuristic", "--trials", "1", "--seed", "1001", "--budget-s", "60", "--workers", "1",
                        "--executor", "ray", "--out", str(tmp_path / "ray")], capture_output=True, text=True, cwd=ROOT,
                       timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    assert _outcomes(tmp_path / "ray" / "trials.json") == _outcomes(w1 / "trials.json")[:1]
    assert json.loads((tmp_path / "ray" / "summary.json").read_text())["protocol"]["executor"] == "ray"


def test_plane_segmentation_is_reproducible():
    """The heuristic's faces (Open3D RANSAC, parallel) are the same call after call, so a
    heuristic trial depends on its seed only (see segment_planes)."""
    import trimesh

    from rpo_framework.geometry.pointcloud import object_surface

    pts, _ = trimesh.sample.sample_surface(trimesh.creation.box(extents=[0.06, 0.08, 0.05]), 3000, seed=1)
    pts = pts + np.random.default_rng(0).normal(0, 0.002, pts.shape)
    seen = {tuple((len(p.indices), *np.round(p.normal, 9)) for p in object_surface(pts).planes) for _ in range(12)}
    assert len(seen) == 1
