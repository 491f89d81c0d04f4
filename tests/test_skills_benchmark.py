"""benchmarks/skills.py: the per-skill table and its rejection reasons (``--reasons``)."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("skills_benchmark", ROOT / "benchmarks" / "skills.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_reason_key_counts_one_kind_of_failure_once():
    key = _module().reason_key
    assert key("carry: right waypoint 3/12 has no IK solution") == "carry: right waypoint #/# has no IK solution"
    assert key("carry: joint jump of 0.71 rad at waypoint 4") == key("carry: joint jump of -1.2 rad at waypoint 9")
    assert key("final configuration: collides: arm_left-arm_right") == \
        "final configuration: collides: arm_left-arm_right"  # names keep their hyphens
    assert key("") == ""


def test_reasons_add_up_to_the_rejections_of_the_table():
    r = subprocess.run([sys.executable, "benchmarks/skills.py", "--cuboids", "1", "--poses", "2", "--skills",
                        "grasp_reorient", "--executions", "0", "--reasons", "50"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    row = next(line for line in out.splitlines() if line.startswith("grasp_reorient "))
    rejected = sum(int(n) for n in re.findall(r"(?:colliding_goal|colliding_start|infeasible_path) (\d+)", row))
    m = re.search(r"grasp_reorient: the (\d+) most common of (\d+) rejections", out)
    assert m, out
    assert int(m.group(2)) == rejected > 0
    listed = re.findall(r"^\s+(\d+) \(\s*[\d.]+ %\)", out[m.end():], flags=re.M)
    assert len(listed) == int(m.group(1))
    assert sum(int(n) for n in listed) == rejected  # 50 is more than the kinds of reason: all are listed


def test_skill_settings_reach_the_skill_and_bad_ones_are_one_line():
    """``--skill-set SKILL.KEY=VALUE`` is given to the skill (the header says so); an
    unknown skill or setting stops the run with a message, not a traceback."""
    args = [sys.executable, "benchmarks/skills.py", "--cuboids", "1", "--poses", "1", "--skills", "pull_right",
            "--executions", "0"]
    r = subprocess.run(args + ["--skill-set", "pull_right.speed=0.04"], cwd=ROOT, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr
    assert "skill settings {'pull_right': {'speed': 0.04}}" in r.stdout
    for bad, said in (("push_left.speed=1", "SKILL one of pull_right"), ("pull_right.nope=1", "nope: unknown setting")):
        r = subprocess.run(args + ["--skill-set", bad], cwd=ROOT, capture_output=True, text=True, timeout=600)
        assert r.returncode != 0 and said in r.stderr and "Traceback" not in r.stderr, r.stderr
