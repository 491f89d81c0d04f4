"""Composition of one run: a task's plugins, observation, planning and execution.

:func:`open_session` turns a validated :class:`~rpo_framework.task.Task` into live plugin
instances (backend with its scene built, one :class:`~rpo_framework.planner.StepSpec` per
skeleton step); :meth:`Session.plan` observes and runs Algorithm 1; :meth:`Session.execute`
runs the plan in physics (showing each step in the backend's viewer, if any, first).
:func:`plan_run` and :func:`execute_run` fill a :class:`RunReport` from those two halves in
one open session (the Python API's ``rpo.plan`` and ``rpo.execute``), and measure the result
against the goal; :func:`run_task` does both and closes the session.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from .geometry import geodesic_angle, icp, invert, make_transform, pose_error, to_pose7
from .interfaces import Backend, CloudState, ExecutionResult, Observation
from .planner import Plan, StepSpec, plan as run_planner
from .recording import ExecutionRecorder
from .registry import Registry, get_registry
from .task import Task


@dataclass
class StepOutcome:
    step: int
    skill: str
    result: ExecutionResult
    image: np.ndarray | None = None


@dataclass
class RunReport:
    task: str
    seed: int
    plan: Plan | None
    observation: Observation | None
    start_pose: np.ndarray | None = None
    goal_pose: np.ndarray | None = None
    executed: list[StepOutcome] = field(default_factory=list)
    final_pose: np.ndarray | None = None
    # to the nearest of the goal poses equivalent under the object's symmetries (Task.goal_poses)
    pose_error_cm: float | None = None
    pose_error_deg: float | None = None
    success: bool = False
    images: dict[str, np.ndarray] = field(default_factory=dict)
    replans: list[dict] = field(default_factory=list)
    # what the plan was made from when it was a user's cloud (rpo_framework.cloud), else None
    cloud: dict[str, Any] | None = None
    #: the validated task that ran (written to the run's folder as task.yaml, for replay)
    task_spec: Task | None = None
    #: what the execution did to the simulator, and the video (rpo_framework.recording)
    recording: Any = None
    #: seconds from building the scene to the end of the execution
    wall_s: float | None = None

    def as_dict(self) -> dict[str, Any]:
        stats = self.plan.stats.as_dict() if self.plan else {}
        return {
            "task": self.task,
            "seed": self.seed,
            "plan_found": bool(self.plan and self.plan.found),
            "success": bool(self.success),
            "planning_time_s": stats.get("planning_time_s"),
            "samples": stats.get("samples", 0),
            "failures": stats.get("failures", {}),
            "pose_error_cm": _round(self.pose_error_cm),
            "pose_error_deg": _round(self.pose_error_deg),
            "steps": [step_dict(s) for s in (self.plan.steps if self.plan else [])],
            "executed": [{"step": o.step, "skill": o.skill, "ok": o.result.ok, "error_cm": _round(o.result.error_cm),
                          "error_deg": _round(o.result.error_deg), "contact_kept": o.result.contact_kept,
                          "reason": o.result.reason} for o in self.executed],
            "replans": self.replans,
            "stats": stats,
            "cloud": self.cloud,
            "wall_s": _round(self.wall_s, 2),
            "video": self._video_dict(),
        }

    def _video_dict(self) -> dict[str, Any] | None:
        info = getattr(self.recording, "video", None)
        if info is None:
            return None
        d = info.as_dict()
        if self.wall_s:
            d["share_of_run"] = round(info.total_s / self.wall_s, 4)
        return d


def _round(v: float | None, n: int = 3) -> float | None:
    return None if v is None or not np.isfinite(v) else round(float(v), n)


def step_dict(step: Any) -> dict[str, Any]:
    return {
        "skill": step.skill,
        "subgoal": [round(float(x), 5) for x in to_pose7(step.params.T_o)],
        "contacts": {arm: [round(float(x), 5) for x in to_pose7(T)] for arm, T in step.params.T_pc.items()},
        "target_surface": step.params.target_surface,
    }


class Session:
    """Live plugins for one task on one backend."""

    def __init__(self, task: Task, registry: Registry, backend: Backend, steps: list[StepSpec], seed: int):
        self.task, self.registry, self.backend, self.steps, self.seed = task, registry, backend, steps, seed

    def observe_root(self, surface: str | None = None, root_id: int = 0) -> tuple[Observation, CloudState]:
        obs = self.backend.observe()
        surface = surface or getattr(self.task.object.start, "surface", None)
        root = CloudState.from_observation(obs, root_id=root_id, surface=surface)
        return obs, root

    def plan(self, progress: Callable[[dict], None] | None = None) -> tuple[Plan, Observation, np.ndarray]:
        obs, root = self.observe_root()
        start = self.backend.object_pose()
        goals = [G @ invert(start) for G in self.goal_poses()]
        T_des = goals[0]
        self.T_des, self.T_des_equivalent = T_des, goals[1:]
        p = self.task.planner
        result = run_planner(root, T_des, self.steps, self.backend, k_max=p.k_max, timeout_s=p.timeout_s,
                             dead_end_oversample=p.dead_end_oversample,
                             rng=np.random.default_rng(self.seed), surfaces={s.name: s for s in self.task.surfaces},
                             surface_points=obs.surface_points, progress=progress, goal_alternatives=goals[1:])
        return result, obs, T_des

    def goal_poses(self) -> list[np.ndarray]:
        """The goal pose the planner aims at, then its symmetric equivalents (world frame)."""
        return self.task.goal_poses(self.task.start_pose())

    def execute(self, plan: Plan, on_step: Callable[[StepOutcome], None] | None = None,
                progress: Callable[[dict], None] | None = None, recorder: Any = None) -> list[StepOutcome]:
        """Run the plan's steps in physics, closing the loop through the cameras.

        With ``execution.replan`` (the default) the object is observed after every step
        and located with ICP (:func:`locate`) against where the step should have left it
        and, with ``retry_missed``, where the step started. When it is further than
        ``replan_cm`` / ``replan_deg`` from the step's result (or where it started):

        * before a later step, the rest of the skeleton is planned anew from what is seen;
          when none is found and the step is seen to have missed (further than
          ``success_cm`` / ``success_deg``, or where it started) the step is tried again,
          planned anew with the rest (``replans`` entries with ``"retry": True``); when
          neither is found the execution ends if the step missed, else the old plan goes on;
        * after the last step, it is tried again when it is seen to have missed (the
          execution ends when no plan is found).

        A step that missed by a few centimetres is left to the steps after it (a pull after
        a grasp-reorient can take up the difference); only what they cannot mend is tried
        again. At most ``max_replans`` replans and retries in all. Whether a step missed is
        judged from what the cameras see, never from the simulator's object pose. A step
        whose :class:`ExecutionResult` says it missed its subgoal (the simulator's check)
        ends the execution when no replan is allowed, or when no new plan is found from
        there (stopping early never makes a run succeed). When a re-observation sees
        fewer than :data:`MIN_SEEN_POINTS` points of the object (it fell off, or out of
        view) the execution stops, recorded in ``replans`` as ``{"lost": True, ...}``.
        With a ``recorder`` (:class:`~rpo_framework.recording.ExecutionRecorder`) every
        step's skill runs on the recorder's backend, which logs its trajectories (and
        films them)."""
        outcomes: list[StepOutcome] = []
        ex = self.task.execution
        steps, offset, replans = list(plan.steps), 0, 0
        self.replans: list[dict] = []
        i = 0
        while i < len(steps):
            step = steps[i]
            k = offset + i
            spec = self.steps[k]
            backend = self.backend if recorder is None else recorder.begin_step(k, spec.skill, len(self.steps))
            res = spec.skill.execute(step.params, step.cloud_before, backend, step.feasibility)
            if recorder is not None:
                recorder.end_step(res)
            out = StepOutcome(step=k, skill=step.skill, result=res, image=self.backend.render())
            outcomes.append(out)
            if on_step:
                on_step(out)
            last = k == len(self.steps) - 1
            if not (ex.replan and replans < ex.max_replans) or (last and not ex.retry_missed):
                if not res.ok:
                    break
                i += 1
                continue
            expected = [step.cloud_after, step.cloud_before] if ex.retry_missed else [step.cloud_after]
            obs, now = self.observe_root(surface=step.cloud_after.surface, root_id=replans + 1)
            if len(now.points) < MIN_SEEN_POINTS:  # off the table or out of view: nothing to plan from
                self.replans.append({"before_step": k + 1, "lost": True, "seen_points": int(len(now.points)),
                                     "found": False})
                break
            seen, T_corr, cm, deg = locate(expected, now.points)
            off = seen is not step.cloud_after or cm > ex.replan_cm or deg > ex.replan_deg
            missed_seen = seen is not step.cloud_after or cm > ex.success_cm or deg > ex.success_deg
            if not off or (last and not missed_seen):
                i += 1  # where the plan expects it (or the run is over)
                continue
            # what has happened so far, relative to the first observation
            T_now = T_corr @ seen.T_from_root
            # off the plan: the rest planned anew from what is seen; a step seen to have
            # missed (the last one, or one after which no rest is found) is tried again
            starts = ([k] if last else [k + 1, k] if ex.retry_missed and missed_seen else [k + 1])
            new = None
            for start in starts:
                if replans >= ex.max_replans:
                    break
                replans += 1
                new = self._replan(now, obs, T_now, start, replans, progress)
                self.replans.append({"before_step": start, "offset_cm": round(cm, 3), "offset_deg": round(deg, 2),
                                     "seen_at": "result" if seen is step.cloud_after else "start",
                                     "found": new.found, "planning_time_s": new.stats.planning_time_s,
                                     "samples": new.stats.samples, "retry": start == k})
                if new.found:
                    break
            if new is not None and new.found:
                steps, offset, i = list(new.steps), start, 0
            elif (new is not None and starts[-1] == k) or not res.ok:  # nothing reaches the goal from here
                break
            else:  # go on with the plan as it was
                i += 1
        return outcomes

    def _replan(self, now: CloudState, obs: Observation, T_now: np.ndarray, start: int, replans: int,
                progress: Callable[[dict], None] | None) -> Plan:
        """The skeleton from step ``start`` planned anew from the cloud ``now``; ``T_now``
        is what has happened to the object since the first observation."""
        ex, p = self.task.execution, self.task.planner
        return run_planner(now, self.T_des @ invert(T_now), self.steps[start:], self.backend, k_max=p.k_max,
                           dead_end_oversample=p.dead_end_oversample,
                           goal_alternatives=[T @ invert(T_now) for T in self.T_des_equivalent],
                           timeout_s=min(ex.replan_timeout_s, p.timeout_s),
                           rng=np.random.default_rng(self.seed + 1000 * replans),
                           surfaces={s.name: s for s in self.task.surfaces},
                           surface_points=obs.surface_points, progress=progress)

    def close(self) -> None:
        self.backend.close()


#: Colours of a step's planned clouds in a viewer, as in the plan pictures (report.save_plan_picture).
CLOUD_BEFORE_RGB = (0.84, 0.15, 0.16)
CLOUD_AFTER_RGB = (0.12, 0.47, 0.71)
#: At most this many points of each cloud are drawn.
SHOW_POINTS = 2000


def show_step(backend: Backend, step: Any) -> None:
    """Draw a planned step in the backend's viewer (if it has one, see ``Backend.draw``):
    the cloud before it (red), its subgoal cloud (blue), each at most ``SHOW_POINTS``
    points, and its palm contact poses."""
    draw = getattr(backend, "draw", None)  # a backend that is not a Backend subclass may lack it
    if draw is None:
        return

    def thin(points: np.ndarray) -> np.ndarray:
        return points[:: max(1, -(-len(points) // SHOW_POINTS))]  # every k-th, k = ceil(n / SHOW_POINTS)

    draw(points=[(thin(step.cloud_before.points), CLOUD_BEFORE_RGB), (thin(step.cloud_after.points), CLOUD_AFTER_RGB)],
         frames=list(step.params.T_pc.values()))


#: Fewer object points than this in a re-observation during execution: the object is out of
#: the cameras' view (fallen off its surface, say), and the execution stops there.
MIN_SEEN_POINTS = 20


def replan_count(replans: list[dict] | None) -> int:
    """How many replans a run's ``replans`` record (:meth:`Session.execute`) holds: its
    entries but a stop for an object out of view (``lost``)."""
    return sum(not r.get("lost") for r in replans or [])


def cloud_offset(planned: np.ndarray, observed: np.ndarray, fit: bool = False) -> tuple:
    """How far the observed cloud is from the planned one: the rigid correction ``T`` (ICP
    of the planned cloud onto the observed one), the move of the planned centroid under it
    (cm) and its rotation (deg); with ``fit`` also the ICP's fitness (share of planned
    points with an observed one within 3 cm) and inlier RMSE (m)."""
    c = planned.mean(axis=0)
    init = make_transform(p=observed.mean(axis=0) - c)
    res = icp(planned, observed, init=init, max_correspondence_distance=0.03, max_iterations=80)
    T = res.transform
    cm = 100.0 * float(np.linalg.norm(T[:3, :3] @ c + T[:3, 3] - c))
    out = (T, cm, float(np.degrees(geodesic_angle(np.eye(3), T[:3, :3]))))
    return out + (res.fitness, res.inlier_rmse) if fit else out


#: :func:`locate` tells its guesses apart by the height of the object's top when their
#: tops differ by more than TOP_DISTINCT (m); else it keeps the first guess unless another's
#: ICP fitness is higher by FIT_MARGIN. A guess whose top face holds under TOP_TRUSTED of the
#: seen cloud's share of points (a face the first look did not see) counts as
#: 2 * TOP_DISTINCT off.
TOP_DISTINCT, FIT_MARGIN, TOP_TRUSTED = 0.002, 0.05, 0.3


def top_face(points: np.ndarray, band: float = 0.015, bin_m: float = 0.001) -> tuple[float, float]:
    """The height (world z, m) of a cloud's top where it is flat, and the share of the
    cloud's points on it: the median of the points within 4 mm of the most common height
    in the top ``band`` (the top face's points share one height; the side faces' spread
    over the band). Robust to depth noise, unlike the highest point."""
    z = np.asarray(points, float)[:, 2]
    hi = float(np.percentile(z, 98))
    zz = z[z >= hi - band]
    hist, edges = np.histogram(zz, bins=max(1, int(np.ceil((zz.max() - zz.min()) / bin_m))))
    j = int(np.argmax(np.convolve(hist, np.ones(5), mode="same")))  # the densest 5 mm
    mode = 0.5 * (edges[j] + edges[j + 1])
    on = np.abs(zz - mode) <= 0.004
    return float(np.median(zz[on])), float(on.sum()) / len(z)


def locate(expected: Sequence[CloudState], observed: np.ndarray) -> tuple[CloudState, np.ndarray, float, float]:
    """Which of the ``expected`` clouds (most likely first) the observed one is, and how far
    off: ``(cloud, T, cm, deg)`` of :func:`cloud_offset` for the one chosen.

    ICP starts from the centroids' offset, so it cannot find a large turn: a box that is
    nearly a cube fits a quarter turn off about as well (and partial views fit a guess
    that shows the same faces better, whichever is right). So the guesses are told apart
    by the height of their top (:func:`top_face`), which differs by the sides' difference
    when they rest on different faces; guesses with tops within :data:`TOP_DISTINCT` of
    each other by ICP fitness, the first kept unless another's is higher by
    :data:`FIT_MARGIN`. ``benchmarks/locate.py`` measures how often it is right."""
    several = len(expected) > 1
    top, share = top_face(observed) if several else (0.0, 0.0)
    fits = []
    for cloud in expected:
        T, cm, deg, fitness, _ = cloud_offset(cloud.points, observed, fit=True)
        off = 0.0
        if several:
            h, s = top_face(cloud.points)
            off = abs(h - top) if s >= TOP_TRUSTED * share else 2 * TOP_DISTINCT
        fits.append((cloud, T, cm, deg, fitness, off))
    best = fits[0]
    for f in fits[1:]:
        if f[5] + TOP_DISTINCT < best[5] or (abs(f[5] - best[5]) <= TOP_DISTINCT and f[4] > best[4] + FIT_MARGIN):
            best = f
    return best[:4]


def open_session(task: Task, registry: Registry | None = None, seed: int | None = None) -> Session:
    """Instantiate the task's plugins and build its scene."""
    registry = registry or get_registry()
    from .task_checks import check_plugins

    check_plugins(task, registry, source=task.name)
    seed = task.planner.seed if seed is None else seed
    backend = registry.create("backend", task.backend, **task.backend_settings)
    try:
        backend.build_scene(task)
        backend.reset(seed)
        steps = []
        for st in task.skeleton:
            skill = registry.create("skill", st.skill, **task.skill_settings.get(st.skill, {}))
            sname = task.samplers.for_skill(st.skill)
            sampler = registry.create("sampler", sname, **task.samplers.settings.get(sname, {}))
            choices = task.preconditions.get(st.skill)
            if choices is None:
                pres = [registry.create("precondition", n) for n in getattr(skill, "default_preconditions", ())]
            else:
                pres = [registry.create("precondition", c.name, **c.settings) for c in choices]
            steps.append(StepSpec(skill=skill, sampler=sampler, preconditions=pres, target_surface=st.target))
    except Exception:
        backend.close()
        raise
    return Session(task, registry, backend, steps, seed)


def plan_run(session: Session, progress: Callable[[dict], None] | None = None) -> RunReport:
    """Observe and plan in an open session: a report with the start and goal poses, the
    picture before, the observation and the plan (nothing executed). The session stays open
    for :func:`execute_run`."""
    task = session.task
    report = RunReport(task=task.name, seed=session.seed, plan=None, observation=None, task_spec=task)
    report.images["before"] = session.backend.render()
    report.start_pose = session.backend.object_pose()
    report.goal_pose = session.goal_poses()[0]  # the nominal goal
    plan_result, obs, _ = session.plan(progress)
    report.plan, report.observation = plan_result, obs
    return report


def execute_run(session: Session, report: RunReport, on_step: Callable[[StepOutcome], None] | None = None,
                progress: Callable[[dict], None] | None = None, video: bool | None = None) -> RunReport:
    """Execute the plan of ``report`` (from :func:`plan_run` in the same session) in physics
    and measure the result against the goal; nothing happens when no plan was found.

    The execution is recorded (``report.recording``: the joint trajectories and, with
    ``video`` — by default the task's ``execution.video.enabled`` — a video file that
    :func:`~rpo_framework.report.write_outputs` moves into the run's folder)."""
    task, plan_result = session.task, report.plan
    if plan_result is None or not plan_result.found:
        return report
    film = task.execution.video.enabled if video is None else bool(video)
    goals = task.goal_poses(task.start_pose())  # the nominal goal first, then its symmetric equivalents
    recorder = ExecutionRecorder(session.backend, task.execution.video if film else None)
    try:
        report.executed = session.execute(plan_result, on_step, progress, recorder=recorder)
    finally:
        report.recording = recorder.close()
    report.replans = session.replans
    report.final_pose = session.backend.object_pose()
    cm, deg = min((pose_error(report.final_pose, G) for G in goals), key=lambda e: (e[1], e[0]))
    report.pose_error_cm, report.pose_error_deg = cm, deg
    ex = task.execution
    # every step of the skeleton ran and the object ends at the goal (a step that missed
    # its subgoal and was recovered by replanning stays in the report)
    last = report.executed[-1] if report.executed else None
    report.success = (last is not None and last.step == len(plan_result.steps) - 1
                      and cm <= ex.success_cm and deg <= ex.success_deg)
    return report


def run_task(task: Task, registry: Registry | None = None, seed: int | None = None, execute: bool = True,
             progress: Callable[[dict], None] | None = None,
             on_step: Callable[[StepOutcome], None] | None = None, video: bool | None = None) -> RunReport:
    """Plan (and execute) a task; the report says whether the object reached the goal.

    An execution is recorded (``report.recording``: the joint trajectories and, with
    ``video`` — by default the task's ``execution.video.enabled`` — a video file that
    :func:`~rpo_framework.report.write_outputs` moves into the run's folder)."""
    t0 = time.perf_counter()
    film = execute and (task.execution.video.enabled if video is None else bool(video))
    if film:
        from .video import check_format

        check_format(task.execution.video.format)  # before anything is planned
    session = open_session(task, registry, seed)
    try:
        report = plan_run(session, progress)
        if execute:
            execute_run(session, report, on_step, progress, video=film)
        report.wall_s = time.perf_counter() - t0
        return report
    finally:
        session.close()
