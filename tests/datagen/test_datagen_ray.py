"""``rpo datagen --executor ray`` on a real Ray cluster: two nodes started with the ``ray``
command line (loopback only, one CPU each), the driver connected by address.

The nodes run with their own working directory and with ``RPO_DISABLE_PLUGIN_AUTOLOAD=1``,
so their workers load no ``rpo`` entry points: a shard only works there if the driver
shipped its code and its plugin list. Workers are killed for real (SIGKILL to the worker
process running a shard, found by its Ray process title).
"""

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from rpo_framework import __version__
from rpo_framework.datagen.format import iter_samples, read_manifest, read_shard, sha256_of, shard_paths
from rpo_framework.datagen.generate import (RAY_EXCLUDES, _register_plugins, generate, ray_plugin_modules,
                                            ray_runtime_env, shard_seeds)
from rpo_framework.errors import RpoError

RAY = shutil.which("ray") or str(Path(sys.executable).with_name("ray"))


def _free_ports(n):
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _start_node(args, log, cwd, env, deadline=90):
    """``ray start ... --block`` in its own process group; returns once the node is up."""
    with open(log, "wb") as f:
        proc = subprocess.Popen([RAY, "start", "--block", *args], cwd=cwd, env=env, stdout=f, stderr=subprocess.STDOUT,
                                start_new_session=True)
    end = time.time() + deadline
    while time.time() < end:
        text = Path(log).read_text(errors="replace")
        if "Ray runtime started" in text:
            return proc
        if proc.poll() is not None:
            break
        time.sleep(0.2)
    _stop(proc)
    raise RuntimeError(f"ray start failed:\n{Path(log).read_text(errors='replace')[-3000:]}")


def _session_pids(sid):
    """The processes of session ``sid`` (a node's ``ray start``, its daemons and workers)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                if os.getsid(int(d)) == sid:
                    out.append(int(d))
            except OSError:
                pass
    return out


def _stop(proc):
    """Stop a node started by :func:`_start_node`: SIGTERM to its ``ray start --block``
    (which stops the node's processes), then SIGKILL to whatever is left in its session
    (only processes this test started: the session is the one ``ray start`` opened)."""
    sid = proc.pid  # start_new_session: the session's id is the leader's pid
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            pass
    for pid in _session_pids(sid):
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
    if proc.poll() is None:
        proc.wait(timeout=10)


def test_a_worker_without_entry_points_registers_the_drivers_plugins(monkeypatch):
    """What a Ray worker does first: the plugins the driver loaded (here: every built-in
    one) become known in a registry that loaded no entry points."""
    from rpo_framework import registry
    from rpo_framework.registry import Registry, get_registry

    driver = get_registry()
    shipped = ray_plugin_modules(driver)
    assert {m for _, m, _ in shipped} >= {"rpo_plugins.skills.pull", "rpo_plugins.backends.pybullet_backend",
                                         "rpo_plugins.samplers.oracle"}
    worker = Registry(load_entry_points=False)
    assert worker.names("skill") == []
    monkeypatch.setattr(registry, "_default", worker)
    _register_plugins(shipped)
    _register_plugins(shipped)  # a worker runs many shards: registering again changes nothing
    for kind in ("backend", "skill", "sampler", "precondition"):
        assert worker.names(kind) == driver.names(kind)
    assert {p.distribution for p in worker.plugins()} == {p.distribution for p in driver.plugins()}


def test_the_runtime_env_ships_the_packages_under_their_import_names(tmp_path):
    env = ray_runtime_env(ray_plugin_modules(), tmp_path)
    assert env["py_modules"] == [str(tmp_path / "rpo_framework"), str(tmp_path / "rpo_plugins")]
    assert env["excludes"] == RAY_EXCLUDES
    assert (tmp_path / "rpo_plugins" / "skills" / "pull.py").is_file()  # the folder is named plugins/ here
    assert (tmp_path / "rpo_framework" / "assets" / "yumi_palms.urdf").is_file()
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    assert not [p for p in files if "__pycache__" in p.parts or p.suffix == ".pyc"]
    assert sum(p.stat().st_size for p in files) < 5e6  # code and assets only, no models or data


@pytest.fixture(scope="module")
def cluster():
    import ray

    def probe():  # a Ray task (nested: shipped by value): where and how the workers run
        return {"cwd": os.getcwd(), "autoload_off": os.environ.get("RPO_DISABLE_PLUGIN_AUTOLOAD")}

    t0 = time.time()
    base = Path(tempfile.mkdtemp(prefix="rpo-ray-"))  # short: Ray's socket paths live under it
    token = base / "auth_token"
    token.write_text(secrets.token_hex(32))
    node_cwd = base / "node-cwd"
    node_cwd.mkdir()
    temp_dir = base / "t"
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token), "RPO_DISABLE_PLUGIN_AUTOLOAD": "1"}
    env.pop("RAY_ADDRESS", None)
    common = ["--num-cpus=1", "--node-ip-address=127.0.0.1", f"--temp-dir={temp_dir}", "--object-store-memory=80000000",
              "--disable-usage-stats"]
    gcs, dash, *ports = _free_ports(12)
    address = f"127.0.0.1:{gcs}"

    def node_ports():
        return [f"--node-manager-port={ports.pop()}", f"--object-manager-port={ports.pop()}",
                f"--dashboard-agent-listen-port={ports.pop()}", f"--dashboard-agent-grpc-port={ports.pop()}",
                f"--runtime-env-agent-port={ports.pop()}"]

    old_token = os.environ.get("RAY_AUTH_TOKEN_PATH")
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)  # the driver (this process) needs the token too
    procs = []
    try:
        procs.append(_start_node(["--head", f"--port={gcs}", "--include-dashboard=false", f"--dashboard-port={dash}",
                                  *common, *node_ports()],
                                 base / "head.log", node_cwd, env))
        procs.append(_start_node([f"--address={address}", *common, *node_ports()], base / "node2.log", node_cwd, env))
        ray.init(address=address, log_to_driver=False)
        try:
            deadline = time.time() + 60
            while len([n for n in ray.nodes() if n["Alive"]]) < 2 and time.time() < deadline:
                time.sleep(0.2)
            assert len([n for n in ray.nodes() if n["Alive"]]) == 2
            probes = ray.get([ray.remote(probe).options(num_cpus=1).remote() for _ in range(2)])
        finally:
            ray.shutdown()
        for p in probes:  # the workers run elsewhere than the driver, without entry points
            assert p["cwd"] == str(node_cwd) != os.getcwd() and p["autoload_off"] == "1"
        print(f"ray cluster up in {time.time() - t0:.1f} s")
        yield {"address": address, "base": base, "node_cwd": node_cwd, "temp_dir": temp_dir,
               "sids": {p.pid for p in procs}, "env": env}
    finally:
        for p in reversed(procs):
            _stop(p)
        if old_token is None:
            os.environ.pop("RAY_AUTH_TOKEN_PATH", None)
        else:
            os.environ["RAY_AUTH_TOKEN_PATH"] = old_token
        shutil.rmtree(base, ignore_errors=True)


def _shard_worker(cluster, shard):
    """The pid of the cluster's worker process running shard ``shard`` (by its Ray process
    title), or None."""
    title = f"ray::rpo-datagen-shard-{shard:05d}".encode()
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/cmdline", "rb") as f:
                if not f.read().startswith(title):
                    continue
            if os.getsid(int(d)) in cluster["sids"]:  # a worker of this cluster
                return int(d)
        except OSError:
            pass
    return None


class _Killer(threading.Thread):
    """While a run goes on: SIGKILLs the worker process running shard ``i``, ``kills[i]``
    times (each retry runs in another worker process)."""

    def __init__(self, cluster, kills, timeout=180):
        super().__init__(daemon=True)
        self.cluster, self.kills, self.timeout = cluster, dict(kills), timeout
        self.killed = {i: [] for i in kills}
        self.done = threading.Event()

    def run(self):
        end = time.time() + self.timeout
        while time.time() < end and not self.done.is_set():
            todo = [i for i, n in self.kills.items() if len(self.killed[i]) < n]
            if not todo:
                return
            for i in todo:
                pid = _shard_worker(self.cluster, i)
                if pid is None or pid in self.killed[i]:
                    continue
                time.sleep(0.3)  # well into the shard's work
                if _shard_worker(self.cluster, i) != pid:  # it finished (or died) meanwhile
                    continue
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    continue
                self.killed[i].append(pid)
            time.sleep(0.02)


def _check_dataset(folder, seed, n_shards):
    """Every shard in the manifest matches its file; no sample lost or duplicated; each
    shard's attempts are the deterministic stream of (seed, shard)."""
    man = read_manifest(folder)
    assert sorted(s["shard"] for s in man["shards"]) == list(range(n_shards))
    seeds = []
    for entry in man["shards"]:
        path = folder / entry["file"]
        assert sha256_of(path) == entry["sha256"]
        arrays, meta = read_shard(path)
        assert len(arrays["seed"]) == entry["samples"] == 1
        used = meta["attempt_seeds"]
        assert used == shard_seeds(seed, entry["shard"], len(used)) and int(arrays["seed"][-1]) == used[-1]
        assert meta["code_version"] == __version__
        seeds += [int(x) for x in arrays["seed"]]
    assert man["samples"] == n_shards == len(seeds) == len(set(seeds))
    assert not list(folder.glob(".*tmp*"))
    return man


def _stray_shards(cluster):
    return [p for p in cluster["base"].rglob("*") if "shard-" in p.name]


@pytest.mark.slow
def test_shards_land_only_where_the_driver_writes_them(cluster, tmp_path):
    """`rpo datagen --executor ray --address ...` with a relative --out: the workers run in
    another directory (on a real cluster: another machine) and write nothing; the driver
    writes the shards and the manifest into its own --out."""
    t0 = time.time()
    driver_cwd = tmp_path / "driver"
    driver_cwd.mkdir()
    cmd = [sys.executable, "-m", "rpo_framework.cli", "datagen", "--skill", "pull_right", "--samples", "2",
           "--shard-size", "1", "--seed", "5", "--executor", "ray", "--address", cluster["address"], "--out", "ds"]
    res = subprocess.run(cmd, cwd=driver_cwd, env={k: v for k, v in cluster["env"].items() if k != "RPO_DISABLE_PLUGIN_AUTOLOAD"},
                         capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr[-3000:]
    out = driver_cwd / "ds"
    man = _check_dataset(out, 5, 2)
    assert sorted(p.name for p in out.iterdir()) == ["manifest.json", "shard-00000.npz", "shard-00001.npz"]
    for path in shard_paths(out):
        (s,) = list(iter_samples(path))
        assert s.mask.any() and s.points_ds.shape == (100, 3)
    assert man["skill"] == "pull_right" and json.loads((out / "manifest.json").read_text()) == man
    assert not (cluster["node_cwd"] / "ds").exists() and _stray_shards(cluster) == []
    # what the workers ran is the driver's code, shipped as py_modules
    shipped = {p.name for p in cluster["temp_dir"].glob("session_*/runtime_resources/py_modules_files/*/*")}
    assert {"rpo_framework", "rpo_plugins"} <= shipped
    print(f"ray datagen via the CLI: {time.time() - t0:.1f} s")


@pytest.fixture(scope="module")
def run_with_killed_workers(cluster, tmp_path_factory):
    """Three shards with one retry each: shard 1's worker is killed once (the retry makes
    it), shard 2's twice (it fails for good)."""
    t0 = time.time()
    out = tmp_path_factory.mktemp("killed")
    killer = _Killer(cluster, {1: 1, 2: 2})
    killer.start()
    try:
        with pytest.raises(RpoError) as err:
            generate("pull_right", 3, out, executor="ray", address=cluster["address"], seed=8, shard_size=1, retries=1)
    finally:
        killer.done.set()
        killer.join()
    print(f"ray datagen with killed workers: {time.time() - t0:.1f} s")
    return {"out": out, "error": str(err.value), "killed": killer.killed, "cluster": cluster}


@pytest.mark.slow
def test_a_killed_worker_is_retried_and_no_sample_is_lost_or_duplicated(run_with_killed_workers):
    run = run_with_killed_workers
    assert len(run["killed"][1]) == 1, "the worker of shard 1 was not seen running"
    assert not os.path.exists(f"/proc/{run['killed'][1][0]}")  # a real process, really gone
    man = read_manifest(run["out"])
    assert sorted(s["shard"] for s in man["shards"]) == [0, 1] and man["samples"] == 2
    seeds = []
    for entry in man["shards"]:  # the retried shard is the one an uninterrupted run makes
        arrays, meta = read_shard(run["out"] / entry["file"])
        assert sha256_of(run["out"] / entry["file"]) == entry["sha256"] and len(arrays["seed"]) == 1
        assert meta["attempt_seeds"] == shard_seeds(8, entry["shard"], len(meta["attempt_seeds"]))
        seeds += [int(x) for x in arrays["seed"]]
    assert len(set(seeds)) == 2
    assert not list(run["out"].glob(".*tmp*")) and _stray_shards(run["cluster"]) == []


@pytest.mark.slow
def test_a_shard_that_fails_for_good_is_reported_and_resume_makes_it(run_with_killed_workers, cluster):
    run, out = run_with_killed_workers, run_with_killed_workers["out"]
    assert len(run["killed"][2]) == 2  # the first attempt and its one retry
    msg = run["error"]
    print(msg)
    assert "1 of 3 shards failed" in msg and "failed shard ids: 2 (" in msg and "WorkerCrashedError" in msg
    assert "--resume" in msg
    man = read_manifest(out)
    assert 2 not in {s["shard"] for s in man["shards"]} and not (out / "shard-00002.npz").exists()
    before = {s["file"]: s["sha256"] for s in man["shards"]}
    t0 = time.time()
    generate("pull_right", 3, out, executor="ray", address=cluster["address"], seed=8, shard_size=1, resume=True)
    man = _check_dataset(out, 8, 3)
    assert {s["file"]: s["sha256"] for s in man["shards"] if s["shard"] != 2} == before  # kept as they were
    assert _stray_shards(cluster) == []
    print(f"ray datagen --resume of the failed shard: {time.time() - t0:.1f} s")
