"""FeasibleMotion's layered search through IK solutions (``feasibility._track_layers``).

The fixture ``data/carry_layers.npz`` is one grasp-reorient carry (both palms turning the
object 90 degrees, 11 waypoints) and the start configuration it is tracked from, taken
from the skills benchmark's stream: tracking from that configuration switches branch (a
joint jump of 0.76 rad at waypoint 7) although every waypoint is reachable. Only the robot's
kinematics matter here, so the pybullet robot in an empty scene is enough.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rpo_framework import feasibility as F
from rpo_framework.motion import FeasibilitySettings, MotionSegment
from rpo_framework.geometry import pose_error
from rpo_framework.registry import get_registry
from rpo_framework.task import parse_task

DATA = Path(__file__).parent / "data" / "carry_layers.npz"


@pytest.fixture(scope="module")
def robot():
    backend = get_registry().create("backend", "pybullet")
    backend.build_scene(parse_task({
        "name": "layers", "skeleton": ["grasp_reorient"], "goal": {"relative": {"xyz": [0, 0, 0]}},
        "object": {"shape": {"type": "cuboid", "size": [0.06, 0.06, 0.06]}, "start": {"surface": "table", "xy": [0.35, 0.0]}},
    }))
    yield backend.robot
    backend.close()


def _case():
    d = np.load(DATA)
    arms = [str(a) for a in d["arms"]]
    seg = MotionSegment(label="carry", palm={a: d[f"palm_{a}"] for a in arms})
    return arms, seg, d["prev"], int(d["direction"])


def test_layers_continue_a_carry_where_tracking_switches_branch(robot):
    arms, seg, prev, direction = _case()
    st = FeasibilitySettings()
    lo, hi = F._limits(robot, st.joint_limit_margin)
    plain = F._track(robot, arms, seg, prev, direction, st, lo, hi)
    assert isinstance(plain, str) and "joint jump" in plain

    Q = F._track_layers(robot, arms, seg, prev, direction, st, lo, hi)
    assert not isinstance(Q, str), Q
    assert Q.shape == (seg.n_waypoints, 14)
    assert np.allclose(Q[0], prev)  # it starts where the previous segment ended
    assert np.all(Q >= lo - 1e-9) and np.all(Q <= hi + 1e-9)
    assert np.max(np.abs(np.diff(Q, axis=0))) <= st.max_joint_jump
    for k in range(seg.n_waypoints):  # every waypoint puts both palms where the motion asks
        for arm in arms:
            q = Q[k, robot.arm_slice(arm)]
            cm, deg = pose_error(robot.fk(arm, q), seg.palm[arm][k])
            assert cm < 0.2 and deg < 2.0, (k, arm, cm, deg)

