"""A guarded press: the palms find the object's faces by touch, then press a set depth past them.

Open loop, a palm skill presses to ``compliance_travel + press_depth`` past the contact its
sampler proposed (refined onto the cloud). The press works in a window of about ±1 mm
(docs/evaluation.md): shallower and the pads hold the object by the compliance's 1 N
alone and drop it, deeper and the pads squeeze it out sideways or drag it. Under depth
noise the refined contact is itself about a millimetre off the true face, so the press
misses the window as often as not.

With ``guarded_press`` on, the skill closes the loop on touch (``Backend.contact_force``):

1. the approach ends ``guard_margin`` short of the proposed contact;
2. each palm then advances along its normal in ``guard_step`` steps until its normal force
   reaches ``touch_force`` (the pad has met the face), at most ``guard_margin`` past the
   proposed contact, and waits there for the other palm;
3. from where they touched, the palms press the planned depth together
   (``compliance_travel + press_depth``);
4. the manipulation and the release run as planned, each palm moved along its normal by
   the offset between the face it touched and the proposed contact (through the arm's
   Jacobian: millimetres).

What was found (each palm's offset, + when the face was deeper than proposed, and the
force it touched at) is returned for the execution's ``info``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .interfaces import Backend, JointTrajectory, Robot
from .kinematics.jacobian import numerical_jacobian
from .robot import palm_name

#: Damping of the least-squares step that moves a palm along its normal (``GuardedPress.shift``).
DAMPING = 1e-3


class GuardedPress:
    """The guarded press of one execution: per-arm offsets (m, + deeper into the object)
    along the palm normals from the planned motion."""

    def __init__(self, backend: Backend, robot: Robot, arms: tuple[str, ...], settings: dict[str, Any]):
        self.backend, self.robot, self.arms = backend, robot, arms
        self.s = settings
        self.margin = float(settings["guard_margin"])
        self.offset = {a: 0.0 for a in arms}
        self.touched: dict[str, float] = {}  # arm -> force (N) read at the touch

    # ------------------------------------------------------------------ offsets

    def shift(self, row: np.ndarray, offsets: dict[str, float]) -> np.ndarray:
        """``row`` (14,) with each arm's palm moved ``offsets[arm]`` into the object, its
        orientation kept: a damped least-squares step of the arm's Jacobian (for
        millimetres the first-order answer is exact to micrometres, and smooth from row to
        row, which an IK answer within its tolerance is not)."""
        out = np.array(row, float)
        for a in self.arms:
            if abs(offsets[a]) < 1e-7:
                continue
            sl = self.robot.arm_slice(a)
            q = np.asarray(row[sl], float)
            J = self.robot.jacobian(a, q)
            J = numerical_jacobian(self.robot, a, q) if J is None else np.asarray(J, float)
            v = np.zeros(6)
            v[:3] = -offsets[a] * self.robot.fk(a, q)[:3, 1]
            out[sl] = q + J.T @ np.linalg.solve(J @ J.T + DAMPING ** 2 * np.eye(6), v)
        return out

    def _run(self, rows: list[np.ndarray], label: str) -> None:
        self.backend.execute(JointTrajectory(q=np.asarray(rows), dt=self.s["dt"], label=label))

    def _force(self, arm: str) -> float:
        return float(self.backend.contact_force(palm_name(arm), "object"))

    # ------------------------------------------------------------------ phases

    def approach(self, q: np.ndarray, label: str) -> None:
        """The planned approach, ending ``guard_margin`` short of the proposed contacts."""
        back = {a: -self.margin for a in self.arms}
        self._run([self.shift(row, back) for row in q], label)

    def press(self, q: np.ndarray, label: str) -> None:
        """Search for each face by touch from ``guard_margin`` short of the proposed contact
        (row 0 of the planned press ``q``), then press the planned depth from there."""
        step = float(self.s["guard_step"])
        d = {a: -self.margin for a in self.arms}
        row = self.shift(q[0], d)
        for _ in range(int(np.ceil(2 * self.margin / step - 1e-9))):
            searching = [a for a in self.arms if a not in self.touched]
            if not searching:
                break
            for a in searching:
                d[a] = min(self.margin, d[a] + step)
            nxt = self.shift(q[0], d)
            self._run([row, nxt], label)
            row = nxt
            for a in searching:
                f = self._force(a)
                if f >= float(self.s["touch_force"]):
                    self.touched[a] = round(f, 3)
        self.offset = dict(d)  # an arm that never touched presses from guard_margin past the proposal
        self._run([row] + [self.shift(r, self.offset) for r in q], label)

    def info(self) -> dict[str, Any]:
        return {"offset_mm": {a: round(1000.0 * v, 2) for a, v in self.offset.items()},
                "touch_N": dict(self.touched)}


__all__ = ["DAMPING", "GuardedPress"]
