"""`rpo eval report` on synthetic result files (no simulation): reading and merging
multi-step results split by seed ranges, de-duplication, the claim verdicts, the
Markdown report with its plots and the commands under its tables, and bad input."""

import json
from pathlib import Path

import pytest

from rpo_framework.cli import main
from rpo_framework.errors import RpoError
from rpo_framework.evaluation.multistep_records import trial_key, write_trials
from rpo_framework.evaluation.multistep_summary import summarise
from rpo_framework.evaluation.problems import skeleton_skills
from rpo_framework.evaluation.report_claims import claims
from rpo_framework.evaluation.report_results import load_results
from rpo_framework.evaluation.stats import wilson_interval

PNG = b"\x89PNG\r\n\x1a\n"


def rec(seed, sampler="heuristic", skeleton="PG", found=True, success=True, shape="cuboid", noise=False, **kw):
    skills = skeleton_skills(skeleton, shape)
    r = {"shape": shape, "skeleton": skeleton, "skills": skills, "sampler": sampler, "sampler_name": sampler,
         "settings": {}, "seed": seed, "noise": noise, "flip": False, "object": {}, "budget_s": 60.0,
         "backend": "pybullet", "plan_found": found, "success": success,
         "outcome": "success" if success else ("no_plan" if not found else "off_goal"), "failed_step": None,
         "failed_skill": "", "exec_reason": "", "planning_time_s": 5.0 if found else 60.0, "samples": 50,
         "samples_per_step": [25] * len(skills), "failures": {"infeasible_path": 3},
         "failures_by_step": [{"infeasible_path": 3}] + [{}] * (len(skills) - 1), "pose_error_cm": 0.4 if success else None,
         "pose_error_deg": 1.0 if success else None, "steps_executed": len(skills), "replans": 0, "wall_s": 9.0,
         "error": ""}
    r.update(kw)
    return r


def run_folder(path: Path, records, command="rpo eval multistep --trials 2", wall_s=120.0):
    """A result folder as ``rpo eval multistep`` writes it."""
    files = write_trials(records, path)
    summary = {"kind": "multistep", "command": command, "wall_s": wall_s, "protocol": {}, "rows": summarise(records),
               "files": files}
    (path / "summary.json").write_text(json.dumps(summary))
    return path


def rates(n, k):
    return {"success_rate": k / n, "success_ci95": list(wilson_interval(k, n)), "trials": n}


def single_folder(path: Path, skill, rows, command="rpo eval single-step --skill X"):
    path.mkdir(parents=True)
    samplers = []
    for label, sampler, variant, n, k, feas in rows:
        samplers.append({"label": label, "sampler": sampler, "settings": {"variant": variant} if variant else {},
                         **rates(n, k), "feasible_rate": feas, "contact_kept_rate": 0.9, "mean_error_cm": 1.0,
                         "mean_error_deg": 5.0})
    (path / "summary.json").write_text(json.dumps({"kind": "single-step", "skill": skill, "command": command,
                                                   "protocol": {"objects": 19, "poses": 6}, "samplers": samplers,
                                                   "wall_s": 60.0}))
    return path


# ---------------------------------------------------------------------- merge, dedup

def test_runs_split_by_seed_ranges_merge_and_duplicates_are_dropped(tmp_path):
    a = run_folder(tmp_path / "a", [rec(s) for s in (1000, 1001, 1002)], command="rpo eval multistep --seed 1000 --trials 3")
    b = run_folder(tmp_path / "b", [rec(s, success=False) for s in (1002, 1003)] + [rec(1002, sampler="gat_cvae")],
                   command="rpo eval multistep --seed 1002 --trials 2")
    res = load_results([a, b / "trials.csv"])
    keys = sorted(trial_key(r) for r in res.records)
    assert len(keys) == len(set(keys)) == 5
    assert res.duplicates == 1 and res.conflicts == 1  # seed 1002 of heuristic: success in a, failure in b
    kept = next(r for r in res.records if r["seed"] == 1002 and r["sampler"] == "heuristic")
    assert kept["success"] and kept["_source"] == 0  # the first given wins
    assert any("disagreed" in w for w in res.warnings)
    # noise and shape are part of a trial's key: the same seed with noise is another trial
    c = run_folder(tmp_path / "c", [rec(1000, noise=True), rec(1000, shape="bottle")])
    assert len(load_results([a, c]).records) == 5 and load_results([a, c]).duplicates == 0
    # the same file twice: every trial a duplicate that agrees
    res = load_results([a, a / "trials.json"])
    assert len(res.records) == 3 and res.duplicates == 3 and res.conflicts == 0


def test_an_interrupted_run_is_read_from_its_jsonl(tmp_path):
    lines = [json.dumps(rec(s)) for s in (1, 2, 3)]
    (tmp_path / "trials.jsonl").write_text("\n".join(lines) + "\n" + lines[0][:25])  # the last line cut off
    res = load_results([tmp_path])
    assert [r["seed"] for r in res.records] == [1, 2, 3] and "not recorded" in res.sources[0].note


def test_mixed_budgets_are_warned_about(tmp_path):
    a = run_folder(tmp_path / "a", [rec(1)])
    b = run_folder(tmp_path / "b", [rec(2, budget_s=30.0)])
    assert any("different budgets" in w for w in load_results([a, b]).warnings)


# -------------------------------------------------------------------------- claims

def _ms_rows(learned_plan, heuristic_plan, noisy_plan=None, n=100):
    recs = []
    for sk, (lp, hp) in zip(("PG", "GP", "PGP"), zip(learned_plan, heuristic_plan)):
        for i in range(n):
            recs.append(rec(i, sampler="gat_cvae", skeleton=sk, found=i < lp, success=i < lp))
            recs.append(rec(i, sampler="heuristic", skeleton=sk, found=i < hp, success=i < hp))
            if noisy_plan is not None:
                recs.append(rec(i, sampler="gat_cvae", skeleton=sk, noise=True, found=i < noisy_plan[sk],
                                success=i < noisy_plan[sk]))
    return summarise(recs)


def _verdicts(rows, single=()):
    return {c["claim"]: c["verdict"] for c in claims(rows, list(single))}


def test_multistep_claims_hold_do_not_hold_or_are_not_measured():
    v = _verdicts(_ms_rows((97, 96, 87), (32, 70, 54), {"PG": 95, "GP": 96, "PGP": 83}))
    assert v["learned > heuristic (multi-step)"] == "holds" and v["robust to depth noise"] == "holds"  # drop 4 <= 5
    v = _verdicts(_ms_rows((97, 60, 87), (32, 70, 54), {"PG": 90, "GP": 60, "PGP": 87}))
    assert v["learned > heuristic (multi-step)"] == "does not hold"  # G->P: 60 < 70
    assert v["robust to depth noise"] == "does not hold"  # P->G: 7 points down
    v = _verdicts(_ms_rows((97, 96, 87), (32, 70, 54)))
    assert v["robust to depth noise"] == "not measured" and v["GAT > PointNet++"] == "not measured"
    cl = {c["claim"]: c for c in claims(_ms_rows((97, 96, 87), (32, 70, 54)), [])}
    assert "PG: plan found 97.0 %" in cl["learned > heuristic (multi-step)"]["numbers"]
    assert "(intervals apart)" in cl["learned > heuristic (multi-step)"]["numbers"]


def test_single_step_claims(tmp_path):
    grasp = single_folder(tmp_path / "g", "grasp_reorient", [
        ("GAT Joint Mask", "gat_cvae", "joint_mask", 114, 60, 0.6), ("PointNet++", "pointnet_cvae", "pointnet", 114, 30, 0.4),
        ("GAT Joint Trans", "gat_cvae", "joint_trans", 114, 70, 0.6), ("Heuristic", "heuristic", None, 114, 16, 0.2)])
    push = single_folder(tmp_path / "p", "push_right", [
        ("GAT Joint Mask", "gat_cvae", "joint_mask", 114, 100, 1.0), ("PointNet++", "pointnet_cvae", "pointnet", 114, 90, 1.0)])
    res = load_results([grasp, push])
    cl = {c["claim"]: c for c in claims([], res.single)}
    assert cl["GAT > PointNet++"]["verdict"] == "holds"  # above on both skills
    assert "grasp_reorient: GAT Joint Mask 52.6 %" in cl["GAT > PointNet++"]["numbers"]
    assert cl["mask > trans"]["verdict"] == "does not hold"  # 60 < 70 on grasp_reorient
    assert cl["joint > indep"]["verdict"] == "not measured"  # no Indep Mask row
    assert cl["learned > heuristic (single-step)"]["verdict"] == "holds"
    assert cl["learned > heuristic (multi-step)"]["verdict"] == "not measured"


# -------------------------------------------------------------------------- the report

def test_report_with_every_section_plots_and_commands(tmp_path, capsys):
    recs = []
    for i in range(6):
        for sk in ("PG", "GP", "PGP"):
            recs += [rec(i, sampler="gat_cvae", skeleton=sk, success=i != 0), rec(i, skeleton=sk, found=i < 3, success=i < 2)]
            recs.append(rec(i, sampler="gat_cvae", skeleton=sk, noise=True))
        for sk in ("PG", "GP"):
            recs.append(rec(i, sampler="heuristic", skeleton=sk, shape="cylinder", found=i < 2, success=False,
                            outcome="step_missed" if i < 2 else "no_plan", failed_step=0 if i < 2 else None,
                            failed_skill="pull_right" if i < 2 else "", contact_lost=i < 2))
    first = run_folder(tmp_path / "seeds-a", [r for r in recs if r["seed"] < 3], command="rpo eval multistep --seed 0 --trials 3")
    second = run_folder(tmp_path / "seeds-b", [r for r in recs if r["seed"] >= 3], command="rpo eval multistep --seed 3 --trials 3")
    grasp = single_folder(tmp_path / "ss", "grasp_reorient", [
        ("GAT Joint Mask", "gat_cvae", "joint_mask", 114, 60, 0.6), ("GAT Indep Mask", "gat_cvae", "indep_mask", 114, 50, 0.5)],
        command="rpo eval single-step --skill grasp_reorient --ablation tasks/ablations/gat_joint_mask.yaml")
    out = tmp_path / "rep"
    code = main(["eval", "report", str(first), str(second), str(grasp / "summary.json"), "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    text = (out / "REPORT.md").read_text()
    for heading in ("## The paper's claims", "## Table 1", "## Depth noise", "## Shapes", "## Failure modes by skill",
                    "## Single-step ablations"):
        assert heading in text
    assert "rpo eval multistep --seed 0 --trials 3" in text and "rpo eval multistep --seed 3 --trials 3" in text
    assert "rpo eval single-step --skill grasp_reorient" in text
    assert "| P→G | gat_cvae | 6 | 100.0 [61–100] | 96.9 ± 2.3 |" in text  # beside the paper's Table 1
    assert "| P→G | heuristic | 6 | 50.0 [19–81] | 32.2 ± 6.5 |" in text
    assert "missed pull_right 2; (palm contact lost in 2 of them)" in text  # the cylinder's failures, by skill
    assert "| joint > indep | **holds** |" in text and "| robust to depth noise | **holds** |" in text
    plots = sorted(p.name for p in (out / "report-plots").glob("*.png"))
    assert {"table1.png", "noise.png", "shapes.png", "failures.png", "fig4.png", "planning_time.png"} <= set(plots)
    for name in plots:
        assert (out / "report-plots" / name).read_bytes()[:8] == PNG and f"report-plots/{name}" in text
    data = json.loads((out / "report.json").read_text())
    assert {c["claim"] for c in data["claims"]} >= {"GAT > PointNet++", "mask > trans", "joint > indep",
                                                   "learned > heuristic (single-step)", "learned > heuristic (multi-step)",
                                                   "robust to depth noise"}


# -------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("make,expected", [
    (lambda d: d / "missing", "no such file or folder"),
    (lambda d: (d / "x.json").write_text("{not json") and d / "x.json", "not valid JSON"),
    (lambda d: (d / "x.json").write_text('{"hello": 1}') and d / "x.json", "not a result of rpo eval"),
    (lambda d: (d / "x.json").write_text('[{"seed": 1}]') and d / "x.json", "not a multi-step trial record"),
    (lambda d: (d / "x.json").write_bytes(b"\xff\xfe\x00binary") and d / "x.json", "not a text file"),
    (lambda d: (d / "x.txt").write_text("a") and d / "x.txt", "not a result file"),
    (lambda d: (d / "empty").mkdir() or d / "empty", "holds no results"),
    (lambda d: (d / "x.json").write_text("[]") and d / "x.json", "no results in"),
    (lambda d: (d / "x.csv").write_text("shape,skeleton,sampler,seed,noise,plan_found,success\ncuboid,PG,h,one,False,True,True\n")
     and d / "x.csv", "malformed trial record"),
])
def test_bad_results_are_one_message(tmp_path, capsys, make, expected):
    path = make(tmp_path)
    code = main(["eval", "report", str(path), "--out", str(tmp_path / "rep")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("error: ") == 1 and expected in err and "Traceback" not in err, err
    with pytest.raises(RpoError):
        load_results([path])
