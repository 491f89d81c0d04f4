"""benchmarks/grip_slip.py: palm forces and the object's turn in the palms, read from real grasps."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_a_clean_grasp_presses_with_both_palms_and_holds_the_object_still():
    r = subprocess.run([sys.executable, "benchmarks/grip_slip.py", "--skill", "grasp_reorient", "--sampler", "heuristic",
                        "--objects", "1", "--no-noise"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = re.findall(r"^problem\s+\d+ noise off: (reached|MISSED ).*forces after the press \[([\d.]+), ([\d.]+)\] N; "
                      r"turned\s+([\d.]+) deg", r.stdout, flags=re.M)
    assert rows and any(o == "reached" for o, *_ in rows), r.stdout  # 2 problems; one may have no feasible proposal
    for outcome, f_left, f_right, turn in rows:
        # both palms press past the wrist compliance's 1 N; a held object barely turns in them
        if outcome == "reached":
            assert float(f_left) > 1.5 and float(f_right) > 1.5
            assert float(turn) < 10.0
    assert re.search(r"^noise off: reached \d/\d; weaker palm under 1.5 N", r.stdout, flags=re.M), r.stdout
