"""A force-regulated grip: the palms hold the object with a set normal force, not a set depth.

Open loop, a palm skill presses ``press_depth`` past the wrist compliance's travel and
keeps that depth through the manipulation. The force that holds the object then comes from
the arm's stiffness alone: about 20-30 N per millimetre, so a contact estimated a
millimetre off (depth noise, a tilted palm) either drops the object (2 N measured) or
crushes and drags it (170 N). With ``grip_force`` > 0 the skill closes the loop on the
palm's measured normal force (``Backend.contact_force``):

* **guarded press**: each palm moves along its normal no further than until its force
  reaches ``grip_force`` (or the planned depth);
* **settle**: the arms hold still while each palm's depth is corrected until its force is
  within ``grip_tolerance`` of the target (at most ``grip_settle_s``);
* **regulated manipulation**: every ``grip_dt`` of the touching phases each palm's offset
  along its normal is corrected by ``grip_gain`` times the force error (at most
  ``grip_max_offset`` deeper than planned), blended in over the next chunk, and applied
  through the arm's Jacobian.

The release keeps the last offset, so it starts where the palms are. What is measured
(each palm's force after every chunk and its final offset) is returned for the
execution's ``info``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .interfaces import Backend, JointTrajectory, Robot
from .kinematics.jacobian import numerical_jacobian
from .robot import palm_name

#: Damping of the least-squares step that moves a palm along its normal (``Grip._shift``).
DAMPING = 1e-3


class Grip:
    """The grip of one execution: per-arm offsets (m, + deeper into the object) along the
    palm normal from the planned motion, and the forces read after each chunk."""

    def __init__(self, backend: Backend, robot: Robot, arms: tuple[str, ...], settings: dict[str, Any],
                 press_length: dict[str, float]):
        self.backend, self.robot, self.arms = backend, robot, arms
        self.s = settings
        self.target = float(settings["grip_force"])
        self.length = {a: float(press_length[a]) for a in arms}
        self.lo = {a: -self.length[a] - float(settings["grip_max_offset"]) for a in arms}
        self.hi = float(settings["grip_max_offset"])
        self.offset = {a: 0.0 for a in arms}
        self.forces: dict[str, list[float]] = {a: [] for a in arms}

    # ------------------------------------------------------------------ measuring

    def force(self, arm: str) -> float:
        return float(self.backend.contact_force(palm_name(arm), "object"))

    def _read(self) -> dict[str, float]:
        f = {a: self.force(a) for a in self.arms}
        for a in self.arms:
            self.forces[a].append(round(f[a], 2))
        return f

    def _correct(self, f: dict[str, float]) -> None:
        for a in self.arms:
            d = self.offset[a] + float(self.s["grip_gain"]) * (self.target - f[a])
            self.offset[a] = float(np.clip(d, self.lo[a], self.hi))

    # ------------------------------------------------------------------ offsets

    def _shift(self, row: np.ndarray, offsets: dict[str, float]) -> np.ndarray:
        """``row`` (14,) with each arm's palm moved ``offsets[arm]`` into the object, its
        orientation kept: a damped least-squares step of the arm's Jacobian (millimetres:
        the first-order answer is exact to micrometres, and smooth from row to row, which
        an IK answer within its tolerance is not)."""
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

    # ------------------------------------------------------------------ phases

    def press(self, q: np.ndarray, label: str) -> None:
        """The guarded press: ``q`` is the planned press (straight along the normals); each
        arm stops where its palm's force first reaches the target."""
        n = len(q) - 1
        stopped: dict[str, int] = {}  # arm -> the row it stopped at
        for k in range(n):  # one row (``dt``) at a time: a chunk of the press is 0.2 mm
            self._run([self._frozen(q, k, stopped), self._frozen(q, k + 1, stopped)], label)
            f = self._read()
            for a in self.arms:
                if a not in stopped and f[a] >= self.target:
                    stopped[a] = k + 1
            if len(stopped) == len(self.arms):
                break
        for a, js in stopped.items():  # a stopped palm is short of the planned press
            self.offset[a] = -(1.0 - js / max(n, 1)) * self.length[a]

    def _frozen(self, q: np.ndarray, k: int, stopped: dict[str, int]) -> np.ndarray:
        """Row ``k`` of ``q`` with each stopped arm held at the row it stopped at."""
        row = np.array(q[k], float)
        for a, js in stopped.items():
            sl = self.robot.arm_slice(a)
            row[sl] = q[js][sl]
        return row

    def settle(self, q_end: np.ndarray, label: str) -> None:
        """Hold at the pressed configuration ``q_end`` while the offsets are corrected, until
        every palm's force is within ``grip_tolerance`` of the target or ``grip_settle_s``."""
        steps = int(round(float(self.s["grip_settle_s"]) / float(self.s["grip_dt"])))
        tol = float(self.s["grip_tolerance"]) * self.target
        before = dict(self.offset)
        for _ in range(steps):
            f = self._read()
            if all(abs(f[a] - self.target) <= tol for a in self.arms):
                break
            self._correct(f)
            self._run([self._shift(q_end, before), self._shift(q_end, self.offset)], label)
            before = dict(self.offset)

    def manipulate(self, q: np.ndarray, label: str, counts: dict[str, list[int]]) -> bool:
        """A touching phase ``q`` (rows ``dt`` apart) in chunks of ``grip_dt``, the offsets
        corrected after each chunk and blended in over the next; the contact counts read
        after every chunk are appended to ``counts``; returns whether every palm touched
        at every read."""
        n = len(q) - 1
        n_chunk = self._chunk()
        ok = True
        for k in range(0, n, n_chunk):
            f = self._read()
            before = dict(self.offset)
            self._correct(f)
            m = min(n, k + n_chunk) - k
            rows = []
            for j in range(0, m + 1):
                w = j / m
                rows.append(self._shift(q[k + j], {a: (1 - w) * before[a] + w * self.offset[a] for a in self.arms}))
            self._run(rows, label)
            ok &= self._count(counts)
        return ok

    def release(self, q: np.ndarray, label: str) -> None:
        """The release ``q`` with the last offsets kept (it starts where the palms are)."""
        self._run([self._shift(row, self.offset) for row in q], label)

    def _count(self, counts: dict[str, list[int]]) -> bool:
        ok = True
        for a in self.arms:
            c = int(self.backend.contacts(palm_name(a), "object"))
            counts[a].append(c)
            ok &= c > 0
        return ok

    def _chunk(self) -> int:
        return max(1, int(round(float(self.s["grip_dt"]) / float(self.s["dt"]))))

    def info(self) -> dict[str, Any]:
        return {"target_N": self.target, "offset_mm": {a: round(1000.0 * v, 2) for a, v in self.offset.items()},
                "forces_N": self.forces}


__all__ = ["DAMPING", "Grip"]
