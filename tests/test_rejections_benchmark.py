"""benchmarks/rejections.py: FeasibleMotion's reasons per skill, counted over real plans."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_one_problem_reasons_are_counted_by_skill():
    r = subprocess.run([sys.executable, "benchmarks/rejections.py", "--skeleton", "GP", "--sampler", "heuristic",
                        "--seeds", "1000", "--top", "50"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "1000: plan found" in r.stdout
    rows = re.findall(r"^\s+(\d+)\s+(\S+)\s+(.+)$", r.stdout, flags=re.M)
    skills = {skill for _, skill, _ in rows}
    assert skills <= {"grasp_reorient", "pull_right"} and "grasp_reorient" in skills
    # a found plan passed FeasibleMotion once per step at least; reasons carry no numbers
    assert sum(int(n) for n, _, why in rows if why == "OK") >= 2
    assert not any(re.search(r"\d", why) for _, _, why in rows)
