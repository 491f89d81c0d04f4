"""``rpo datagen``: self-supervised skill data from real executions in physics.

For each attempt a random cuboid (sides uniform in ``size_range``, default
:data:`SIZE_RANGE`, recorded in the manifest; one object id per
:data:`ATTEMPTS_PER_OBJECT` attempts) rests in a random stable pose on the table; the
privileged ``oracle`` sampler proposes a subgoal and contacts on the true geometry;
FeasibleMotion filters them; a feasible proposal is executed in physics, and the sample is
kept only if the object really reached the subgoal (3 cm / 20 deg) with contact kept. The
label ``X_mask`` marks the downsampled points that end within
:data:`~rpo_framework.datagen.format.MASK_THRESHOLD` of the support surface after the
*achieved* transform.

Work is split into shards of ``shard_size`` kept samples. Shard ``i`` draws its attempt
seeds from ``(seed, i)`` alone, so shards can be made in any order, by any worker, and an
interrupted run resumed (``resume=True``) gives the same samples as an uninterrupted one.
"""

from __future__ import annotations

import hashlib
import os
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import __version__
from ..errors import RpoError
from ..geometry import FACE_DOWN_RPY, transform_points
from ..pools import stop_pool
from ..trial import SUCCESS_CM, SUCCESS_DEG, SkillScene, TrialResult
from .format import MASK_THRESHOLD, Sample, read_manifest, sha256_of, shard_bytes, write_bytes, write_manifest

#: Side lengths (m) of the random training cuboids (the default of ``--size-range``).
SIZE_RANGE = (0.05, 0.10)
ATTEMPTS_PER_OBJECT = 8
#: Where start poses are drawn (x range, y range) per skill.
START_REGIONS = {
    "pull_right": ((0.28, 0.50), (-0.30, 0.05)),
    "pull_left": ((0.28, 0.50), (-0.05, 0.30)),
    "push_right": ((0.28, 0.48), (-0.25, 0.05)),
    "push_left": ((0.28, 0.48), (-0.05, 0.25)),
    "grasp_reorient": ((0.32, 0.42), (-0.08, 0.08)),
    "pick_place": ((0.30, 0.45), (-0.12, 0.12)),
}
#: Oracle proposals tried per attempt (scene) before a new object is drawn.
PROPOSALS_PER_ATTEMPT = {"grasp_reorient": 20}
#: Skill settings of data generation: the arms do not go home after the release (the next
#: attempt builds a new scene; the object is measured after it settles, the palms backed
#: off) and transit moves run at 2 rad/s, which only shortens the free-space motion.
SKILL_SETTINGS = {"return_home": False, "transit_speed": 2.0}

#: Ray executor: how often a shard is retried when its worker process dies (or its node
#: is lost) or it raises one of :data:`RAY_RETRY_EXCEPTIONS`; other errors are not
#: retried (a shard is deterministic, it would fail the same way again).
RAY_RETRIES = 3
RAY_RETRY_EXCEPTIONS = (OSError, MemoryError)
#: Left out of the packages shipped to Ray workers (only packages are shipped, never the
#: checkout around them: models/, data/, runs/ stay on the driver).
RAY_EXCLUDES = ["__pycache__", "*.pyc", "*.pyo", ".git", "*.egg-info"]


@dataclass
class ShardStats:
    attempts: int = 0
    proposals: int = 0
    feasible: int = 0
    executed: int = 0
    succeeded: int = 0
    kept: int = 0
    failures: dict[str, int] = field(default_factory=dict)

    def add(self, other: "ShardStats") -> None:
        for k in ("attempts", "proposals", "feasible", "executed", "succeeded", "kept"):
            setattr(self, k, getattr(self, k) + getattr(other, k))
        for k, v in other.failures.items():
            self.failures[k] = self.failures.get(k, 0) + v

    def as_dict(self) -> dict[str, Any]:
        return {**{k: getattr(self, k) for k in ("attempts", "proposals", "feasible", "executed", "succeeded", "kept")},
                "failures": dict(self.failures)}


def object_for(object_id: int, size_range: tuple[float, float] = SIZE_RANGE) -> list[float]:
    """The size of cuboid ``object_id`` (deterministic), sides uniform in ``size_range``."""
    rng = np.random.default_rng([7, object_id])
    return [round(float(s), 4) for s in rng.uniform(*size_range, 3)]


def check_size_range(size_range: Any) -> tuple[float, float]:
    """``size_range`` as a (min, max) pair of side lengths in metres, or an error."""
    try:
        lo, hi = (float(v) for v in size_range)
    except (TypeError, ValueError):
        raise RpoError(f"a size range is two side lengths in metres (min max), got {size_range!r}") from None
    if not 0.01 <= lo <= hi <= 0.5:
        raise RpoError(f"size range must satisfy 0.01 <= min <= max <= 0.5 (metres), got {lo} {hi}")
    return lo, hi


def _task_dict(skill: str, object_id: int, rng: np.random.Generator,
               size_range: tuple[float, float] = SIZE_RANGE) -> dict[str, Any]:
    (x0, x1), (y0, y1) = START_REGIONS.get(skill, START_REGIONS["pull_right"])
    start = {"surface": "table", "xy": [float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))],
             "yaw_deg": float(rng.uniform(-180, 180)), "rpy_deg": list(FACE_DOWN_RPY[int(rng.integers(6))])}
    return {"name": f"datagen-{skill}-{object_id}", "backend": "pybullet",
            "surfaces": [{"name": "table", "kind": "table"}],
            "object": {"shape": {"type": "cuboid", "size": object_for(object_id, size_range)}, "start": start},
            "goal": {"relative": {}}, "skeleton": [skill], "samplers": {"default": "oracle"}}


def contact_mask(points: np.ndarray, T_o: np.ndarray, surface_top_z: float, threshold: float = MASK_THRESHOLD) -> np.ndarray:
    """Points that end within ``threshold`` of the surface plane after ``T_o``."""
    moved = transform_points(T_o, points)
    return np.abs(moved[:, 2] - surface_top_z) < threshold


def attempt(skill_name: str, seed: int, object_id: int, registry: Any = None, backend_name: str = "pybullet",
            max_proposals: int | None = None, size_range: tuple[float, float] = SIZE_RANGE,
            oracle_settings: dict[str, Any] | None = None) -> tuple[Sample | None, ShardStats]:
    """One attempt: random start pose, oracle proposals, FeasibleMotion, execution
    (:func:`rpo_framework.trial.attempt`), then the label of a sample that reached its
    subgoal with contact kept."""
    from ..registry import get_registry
    from ..task import parse_task
    from ..trial import attempt as skill_trial
    from ..trial import skill_scene

    reg = registry or get_registry()
    if max_proposals is None:
        max_proposals = PROPOSALS_PER_ATTEMPT.get(skill_name, 10)
    rng = np.random.default_rng(seed)
    task = parse_task({**_task_dict(skill_name, object_id, rng, size_range), "backend": backend_name})
    with skill_scene(task, seed, registry=reg, root_id=object_id) as scene:
        skill = reg.create("skill", skill_name, **SKILL_SETTINGS)
        oracle = reg.create("sampler", "oracle", **dict(oracle_settings or {}))
        trial = skill_trial(skill, oracle, scene.cloud, scene.backend, scene.context(rng), max_proposals)
    return _label(trial, scene, object_id, seed)


def _label(trial: TrialResult, scene: SkillScene, object_id: int, seed: int) -> tuple[Sample | None, ShardStats]:
    """The attempt's statistics, and its sample when the execution reached the subgoal
    with contact kept and some points end on the surface (the label ``mask``)."""
    stats = ShardStats(attempts=1, proposals=len(trial.checks), feasible=len(trial.feasible),
                       executed=len(trial.executions), failures=trial.failures)
    ex = trial.execution
    if ex is None:
        return None, stats
    cm, deg = ex.error
    if not (ex.result.contact_kept and cm <= SUCCESS_CM and deg <= SUCCESS_DEG):
        stats.failures["execution"] = stats.failures.get("execution", 0) + 1
        return None, stats
    stats.succeeded += 1
    task, obs, params, achieved = scene.task, scene.observation, ex.params, ex.achieved
    surf = task.surface(params.target_surface or "table")
    mask = contact_mask(obs.object_points_ds, achieved, surf.top_z)
    if not mask.any():
        stats.failures["empty_mask"] = stats.failures.get("empty_mask", 0) + 1
        return None, stats
    stats.kept += 1
    sample = Sample(points=obs.object_points, points_ds=obs.object_points_ds, T_o=achieved,
                    T_o_requested=params.T_o, T_pc=dict(params.T_pc), mask=mask,
                    surface_points=obs.surface_points[surf.name], object_id=object_id,
                    object_size=np.asarray(task.object.shape.size), seed=seed,
                    info={"error_cm": cm, "error_deg": deg})
    return sample, stats


def shard_seeds(seed: int, shard: int, n: int) -> list[int]:
    """Attempt seeds of shard ``shard`` (a deterministic stream)."""
    ss = np.random.SeedSequence([seed, shard])
    return [int(x) for x in ss.generate_state(n, dtype=np.uint32)]


def make_shard(skill: str, seed: int, shard: int, shard_size: int, out_dir: str | None, backend: str = "pybullet",
               size_range: tuple[float, float] = SIZE_RANGE, oracle_settings: dict[str, Any] | None = None,
               compact: bool = False, max_attempts_factor: int = 30, progress_queue: Any = None,
               code_version: str | None = None) -> dict[str, Any]:
    """Generate shard ``shard`` and write it atomically into ``out_dir``; returns its
    manifest entry. With ``out_dir=None`` nothing is written: the entry carries the
    shard file's bytes under ``"data"`` (and their sha256), for the caller to write
    (a Ray worker hands them back to the driver). ``code_version`` (default: this
    installation's) is recorded in the shard's meta. ``compact``: see
    :mod:`~rpo_framework.datagen.format` (the samples are the same, only what is stored
    of their clouds differs)."""
    from ..registry import get_registry

    reg = get_registry()
    t_start = time.perf_counter()
    kept: list[Sample] = []
    stats = ShardStats()
    seeds = shard_seeds(seed, shard, shard_size * max_attempts_factor)
    used = []
    arms = list(reg.get("skill", skill).arms)
    if progress_queue is None:
        progress_queue = _PARENT.get("queue")
    for k, s in enumerate(seeds):
        if _orphaned():
            raise SystemExit("rpo datagen worker: the main process is gone")
        object_id = shard * 100_000 + k // ATTEMPTS_PER_OBJECT
        sample, st = attempt(skill, s, object_id, reg, backend, size_range=size_range, oracle_settings=oracle_settings)
        stats.add(st)
        used.append(s)
        if progress_queue is not None:
            progress_queue.put((1, int(sample is not None)))
        if sample is not None:
            kept.append(sample)
            if len(kept) >= shard_size:
                break
    name = f"shard-{shard:05d}.npz"
    meta = {"skill": skill, "code_version": code_version or __version__, "mask_threshold": MASK_THRESHOLD,
            "shard": shard, "skill_settings": SKILL_SETTINGS, "size_range": list(size_range),
            "oracle_settings": dict(oracle_settings or {}),
            "seed": seed, "attempt_seeds": used, "stats": stats.as_dict()}
    entry = {"file": name, "shard": shard, "samples": len(kept), "stats": stats.as_dict(),
             "objects": sorted({s.object_id for s in kept})}
    data = shard_bytes(kept, arms, meta, compact=compact)
    # compute time of this shard (in the manifest only: the shard file stays a pure
    # function of the seed and the shard index)
    entry["seconds"] = round(time.perf_counter() - t_start, 1)
    if out_dir is None:
        return {**entry, "sha256": hashlib.sha256(data).hexdigest(), "data": data}
    return {**entry, "sha256": write_bytes(Path(out_dir) / name, data)}


def generate(skill: str, samples: int, out_dir: Path, *, workers: int = 2, executor: str = "local",
             address: str | None = None, seed: int = 0, shard_size: int = 50, resume: bool = False,
             backend: str = "pybullet", size_range: tuple[float, float] = SIZE_RANGE,
             oracle_settings: dict[str, Any] | None = None, retries: int = RAY_RETRIES,
             on_progress: Callable[[dict], None] | None = None, compact: bool = False) -> dict[str, Any]:
    """Generate ``samples`` kept samples of ``skill`` into ``out_dir`` (see module doc).

    With ``executor="ray"`` the shards are Ray tasks (see :func:`_run_ray`): a shard is
    retried up to ``retries`` times when its worker dies or it raises a transient error;
    a shard that still fails is left out, the others are written, and an
    :class:`RpoError` naming the failed shard ids is raised at the end (``resume=True``
    makes them later).

    ``compact=True`` stores only what training reads of each sample's clouds (see
    :mod:`~rpo_framework.datagen.format`); a resumed dataset keeps the choice it was
    made with."""
    from ..registry import get_registry

    reg = get_registry()
    reg.get("skill", skill)
    size_range = check_size_range(size_range)
    oracle_settings = dict(oracle_settings or {})
    reg.create("sampler", "oracle", **oracle_settings)  # unknown or bad settings fail here
    out_dir = Path(out_dir)
    if out_dir.exists() and (out_dir / "manifest.json").exists() and not resume:
        raise RpoError(f"{out_dir} already holds a dataset; pass --resume to continue it or choose another --out")
    out_dir.mkdir(parents=True, exist_ok=True)
    n_shards = -(-samples // shard_size)
    manifest = read_manifest(out_dir) if resume and (out_dir / "manifest.json").exists() else {
        "skill": skill, "arms": list(reg.get("skill", skill).arms), "format_version": 1, "seed": seed,
        "shard_size": shard_size, "mask_threshold": MASK_THRESHOLD, "code_version": __version__,
        "size_range": list(size_range), "oracle_settings": oracle_settings, "compact": bool(compact), "shards": []}
    # datasets from before the size range was an option used the default
    made_with = check_size_range(manifest.get("size_range", SIZE_RANGE))
    if resume and (manifest["skill"] != skill or manifest["seed"] != seed or manifest["shard_size"] != shard_size):
        raise RpoError(f"{out_dir}: --resume needs the same --skill, --seed and --shard-size as the run that made it "
                       f"(it has skill {manifest['skill']}, seed {manifest['seed']}, shard size {manifest['shard_size']})")
    if made_with != tuple(size_range):
        raise RpoError(f"{out_dir}: --resume needs the same --size-range as the run that made it "
                       f"({made_with[0]} {made_with[1]} m; this run asks for {size_range[0]} {size_range[1]} m)")
    manifest["size_range"] = list(made_with)
    if dict(manifest.get("oracle_settings") or {}) != oracle_settings:
        raise RpoError(f"{out_dir}: --resume needs the same --oracle-set values as the run that made it "
                       f"({manifest.get('oracle_settings') or 'none'}; this run asks for {oracle_settings or 'none'})")
    manifest["oracle_settings"] = oracle_settings
    if bool(manifest.get("compact", False)) != bool(compact):
        raise RpoError(f"{out_dir}: --resume needs the same --compact choice as the run that made it "
                       f"(it was made {'with' if manifest.get('compact') else 'without'} --compact)")
    manifest["compact"] = bool(compact)
    done = {s["shard"] for s in manifest["shards"]}
    # a shard written whole but not yet in the manifest (killed between the two) is adopted
    for i in range(n_shards):
        p = out_dir / f"shard-{i:05d}.npz"
        if i not in done and p.exists():
            from .format import read_shard

            arrays, meta = read_shard(p)
            manifest["shards"].append({"file": p.name, "shard": i, "samples": int(len(arrays["seed"])),
                                       "sha256": sha256_of(p), "stats": meta["stats"],
                                       "objects": sorted(set(int(x) for x in arrays["object_id"]))})
            done.add(i)
    todo = [i for i in range(n_shards) if i not in done]
    t0 = time.time()
    # "kept" counts the dataset's samples (a resumed run starts from those it has);
    # "new_kept" and "attempts" this run's, which the success rate and samples per minute use
    counters = {"attempts": 0, "kept": sum(s["samples"] for s in manifest["shards"]), "new_kept": 0,
                "target": samples}

    def record(entry: dict) -> None:
        manifest["shards"].append(entry)
        manifest["shards"].sort(key=lambda s: s["shard"])
        _summarise(manifest)
        write_manifest(out_dir, manifest)

    def tick(attempts: int, kept: int) -> None:
        counters["attempts"] += attempts
        counters["kept"] += kept
        counters["new_kept"] += kept
        if on_progress:
            el = time.time() - t0
            rate = counters["new_kept"] / el * 60 if el > 0 else 0.0
            on_progress({**counters, "elapsed_s": el, "per_min": rate,
                         "eta_s": (samples - counters["kept"]) / (rate / 60) if rate > 0 else None})

    args = [(skill, seed, i, shard_size, str(out_dir), backend, tuple(size_range), oracle_settings, bool(compact))
            for i in todo]
    failed: dict[int, str] = {}
    if executor == "ray":
        failed = _run_ray(args, address, out_dir, record, tick, retries=retries)
    elif workers <= 1:
        for a in args:
            entry = make_shard(*a, progress_queue=_Direct(tick))
            record(entry)
    else:
        _run_local(args, workers, record, tick)
    _summarise(manifest)
    write_manifest(out_dir, manifest)
    if failed:
        by_reason: dict[str, list[int]] = {}
        for i, why in sorted(failed.items()):
            by_reason.setdefault(why, []).append(i)
        reasons = "; ".join(f"shard{'s' * (len(ids) > 1)} {', '.join(map(str, ids))}: {why}"
                            for why, ids in by_reason.items())
        raise RpoError(f"{len(failed)} of {len(args)} shards failed (after up to {retries} retries each) and were "
                       f"not written — failed shard ids: {', '.join(map(str, sorted(failed)))} ({reasons}). "
                       f"The other {len(args) - len(failed)} are in {out_dir} and its manifest; run the same "
                       f"command again with --resume to make the missing shards")
    return manifest


def _run_local(args: list[tuple], workers: int, record: Callable, tick: Callable) -> None:
    """The shards of ``args`` on ``workers`` local processes. The workers die with this
    process (``PR_SET_PDEATHSIG`` on Linux, a parent check between attempts elsewhere),
    and an interrupt (Ctrl-C, SIGTERM) terminates them at once, so an interrupted run
    never leaves workers behind that go on writing shards."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(), q))
    try:
        pending = {ex.submit(make_shard, *a) for a in args}
        while pending:
            finished, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            _drain(q, tick)
            for f in finished:
                record(f.result())
        _drain(q, tick)
        ex.shutdown(wait=True)
    except BaseException:
        stop_pool(ex)
        raise


def _drain(q: Any, tick: Callable) -> None:
    import queue

    while True:
        try:
            tick(*q.get_nowait())
        except queue.Empty:
            return


_PARENT: dict[str, Any] = {}


def _worker_init(parent_pid: int, progress_queue: Any) -> None:
    """Runs in each local worker: progress goes to ``progress_queue``; the worker is killed
    when its parent dies."""
    _PARENT.update(pid=parent_pid, queue=progress_queue)
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:  # the parent died before the line above
        os._exit(1)


def _orphaned() -> bool:
    return "pid" in _PARENT and os.getppid() != _PARENT["pid"]


class _Direct:
    def __init__(self, fn):
        self.fn = fn

    def put(self, item):
        self.fn(*item)


def ray_plugin_modules(registry: Any = None) -> list[tuple[str, str, list[str]]]:
    """The plugins the driver has loaded, as ``(registration name, module name,
    [distribution, version])``: what a Ray worker registers (:func:`_register_plugins`)
    when its own installation lacks them. Plugins that are not modules are left out."""
    import types

    from ..registry import get_registry

    reg = registry or get_registry()
    out = []
    for name, plugin in reg.pm.list_name_plugin():
        if isinstance(plugin, types.ModuleType):
            dist = getattr(reg, "_dist", {}).get(id(plugin), ("(local)", "-"))
            out.append((str(name), plugin.__name__, [str(dist[0]), str(dist[1])]))
    return out


def ray_runtime_env(plugin_modules: list[tuple[str, str, list[str]]], stage: Path) -> dict[str, Any]:
    """The Ray job's ``runtime_env``: ``py_modules`` with the top-level packages of
    ``rpo_framework`` and of every loaded plugin module (``rpo_plugins`` and third-party
    ones), each copied under its import name into ``stage`` first (``rpo_plugins`` lives
    in a folder named ``plugins``, and Ray names a shipped package after its folder),
    without :data:`RAY_EXCLUDES`. Only these packages travel, not the checkout around
    them (``models/``, ``data/``). Their dependencies (numpy, pybullet, torch, ...) must be
    installed on the workers."""
    import importlib
    import shutil
    import sys

    tops = ["rpo_framework"] + [m.split(".")[0] for _, m, _ in plugin_modules]
    paths: list[str] = []
    for top in dict.fromkeys(tops):
        mod = sys.modules.get(top) or importlib.import_module(top)
        src_dirs = list(getattr(mod, "__path__", []))
        if len(src_dirs) > 1:  # a namespace package: it has to be installed on the workers
            continue
        if src_dirs:
            dest = stage / top
            shutil.copytree(src_dirs[0], dest, ignore=shutil.ignore_patterns(*RAY_EXCLUDES))
        elif getattr(mod, "__file__", None):
            dest = stage / f"{top}.py"
            shutil.copy2(mod.__file__, dest)
        else:
            continue
        paths.append(str(dest))
    return {"py_modules": paths, "excludes": list(RAY_EXCLUDES)}


def _register_plugins(plugin_modules: list[tuple[str, str, list[str]]]) -> None:
    """In a Ray worker: make sure the driver's plugins are registered (a worker whose
    installation has no ``rpo`` entry points, or other ones, still finds them)."""
    import importlib

    from ..registry import get_registry

    reg = get_registry()
    for name, module, dist in plugin_modules:
        mod = importlib.import_module(module)
        if not reg.pm.is_registered(mod):
            reg.register(mod, name=None if reg.pm.has_plugin(name) else name, distribution=(dist[0], dist[1]))


def _ray_shard(plugin_modules: list[tuple[str, str, list[str]]], code_version: str, *args: Any) -> dict[str, Any]:
    """A Ray task: shard ``args`` (``out_dir`` None) made on a worker, which writes
    nothing; the entry with the shard's bytes goes back to the driver."""
    _register_plugins(plugin_modules)
    return make_shard(*args, code_version=code_version)


def _failure_reason(exc: BaseException) -> str:
    """One line on why a Ray task failed: the task's own exception, or Ray's (a worker
    or node that died)."""
    import ray

    if isinstance(exc, ray.exceptions.RayTaskError) and getattr(exc, "cause", None) is not None:
        exc = exc.cause
    lines = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {lines[0]}" if lines else type(exc).__name__


def _run_ray(args: list[tuple], address: str | None, out_dir: Path, record: Callable, tick: Callable,
             retries: int = RAY_RETRIES) -> dict[int, str]:
    """The shards of ``args`` as Ray tasks on the cluster at ``address`` (default: a local
    Ray instance). Workers get this installation's code through the job's
    ``runtime_env`` (:func:`ray_runtime_env`) and the driver's plugin list; a worker
    writes nothing: the shard's bytes come back, and the driver writes them atomically
    into ``out_dir`` and records them. Returns ``{shard id: reason}`` of the shards that
    failed for good (after ``retries`` retries); the others are all written.

    If this process is already connected to Ray, that connection (and its runtime_env)
    is used as it is."""
    import tempfile

    try:
        import ray
    except ImportError:
        raise RpoError("--executor ray needs Ray: pip install 'rpo[ray]'") from None
    if retries < 0:
        raise RpoError(f"retries must be 0 or more, got {retries}")
    plugins = ray_plugin_modules()
    failed: dict[int, str] = {}
    started = False
    with tempfile.TemporaryDirectory(prefix="rpo-ray-ship-") as stage:
        if not ray.is_initialized():
            try:
                ray.init(address=address, runtime_env=ray_runtime_env(plugins, Path(stage)), log_to_driver=False)
            except (ConnectionError, ValueError, RuntimeError, ray.exceptions.RayError) as exc:
                raise RpoError(f"could not connect to Ray{f' at {address}' if address else ''}: {exc}") from None
            started = True
        task = ray.remote(max_retries=retries, retry_exceptions=list(RAY_RETRY_EXCEPTIONS))(_ray_shard)
        refs = {task.options(name=f"rpo-datagen-shard-{a[2]:05d}").remote(plugins, __version__, *a[:4], None, *a[5:]): a
                for a in args}
        try:
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=1)
                for r in ready:
                    shard = refs.pop(r)[2]
                    try:
                        res = ray.get(r)
                    except ray.exceptions.RayError as exc:
                        failed[shard] = _failure_reason(exc)
                        continue
                    data = res.pop("data")
                    if hashlib.sha256(data).hexdigest() != res["sha256"]:  # changed on the way
                        failed[shard] = "the shard's bytes arrived corrupted"
                        continue
                    res["sha256"] = write_bytes(out_dir / res["file"], data)
                    tick(res["stats"]["attempts"], res["samples"])
                    record(res)
        except BaseException:  # Ctrl-C, SIGTERM: the cluster stops working on this run
            cancel_ray_tasks(refs)
            raise
        finally:
            if started:
                ray.shutdown()
    return failed


def cancel_ray_tasks(refs: Any) -> None:
    """Cancel every Ray task of ``refs`` (force: their workers stop), ignoring tasks that
    are already done or gone; on an interrupted run, so that the cluster stops working on it."""
    import ray

    for r in refs:
        try:
            ray.cancel(r, force=True)
        except Exception:
            pass


def _summarise(manifest: dict[str, Any]) -> None:
    total = ShardStats()
    for s in manifest["shards"]:
        total.add(ShardStats(**{k: v for k, v in s["stats"].items() if k != "failures"},
                             failures=dict(s["stats"].get("failures", {}))))
    manifest["samples"] = sum(s["samples"] for s in manifest["shards"])
    manifest["attempts"] = total.attempts
    manifest["objects"] = len({o for s in manifest["shards"] for o in s.get("objects", [])})
    manifest["stats"] = total.as_dict()
