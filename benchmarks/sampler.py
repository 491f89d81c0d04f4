#!/usr/bin/env python
"""Learned sampler speed: milliseconds per batch of proposals, ICP included.

For each skill (default ``grasp_reorient``, whose mask subgoals go through the ICP
registration onto the table's cloud, and ``pull_right``, an SE(2) skill) a cuboid is built
in the pybullet backend and observed with the simulated cameras; then every learned
variant (``gat_cvae`` joint_mask / indep_mask / joint_trans, ``pointnet_cvae``) is called
through its sampler plugin, ``sampler.sample(cloud, skill, context, 15)`` -- one batched
forward pass, contact choice, SE(2) projection or mask thresholding + ICP -- ``--warmup``
times, then timed ``--calls`` times (median and 90th percentile reported).

Models: the shipped ones (``models/<variant>/<skill>/best.json``, or ``--models DIR``)
where they exist; otherwise freshly initialised models written to a temporary folder with
the project's checkpoint writer (:func:`rpo_framework.learning.checkpoint.save_checkpoint`)
and loaded back through the same plugin path. The time does not depend on the weights
(same shapes, same operations); the ICP part varies somewhat with how many points the
mask selects and how fast ICP converges, so ICP timings of untrained models are indicative.

    python benchmarks/sampler.py                              # torch threads: 1 (see --threads)
    python benchmarks/sampler.py --threads 2 --calls 50 --skills grasp_reorient
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

VARIANTS = [("gat_cvae", "joint_mask", {}), ("gat_cvae", "joint_mask", {"icp_accept": 0.02}),
            ("gat_cvae", "indep_mask", {}), ("gat_cvae", "joint_trans", {}), ("pointnet_cvae", "pointnet", {})]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--skills", default="grasp_reorient,pull_right")
    ap.add_argument("--n", type=int, default=15, help="proposals per call (the single-step protocol's 15)")
    ap.add_argument("--calls", type=int, default=30, help="timed calls per variant (>= 30 for a stable median)")
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1,
                    help="torch intra-op threads for the forward pass (the samplers' torch_threads setting)")
    ap.add_argument("--models", type=Path, default=None, help="models folder (default: the shipped models/)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)

    import torch

    from rpo_framework.evaluation.single_step import problems
    from rpo_framework.trial import single_skill_task, skill_scene
    from rpo_framework.learning import default_models_dir, default_run_dir
    from rpo_framework.learning.checkpoint import save_checkpoint
    from rpo_framework.learning.models import build_model
    from rpo_framework.registry import get_registry

    reg = get_registry()
    skills = [s.strip() for s in a.skills.split(",") if s.strip()]
    for s in skills:
        reg.get("skill", s)
    models_dir = a.models or default_models_dir()
    tmp = tempfile.TemporaryDirectory(prefix="rpo-sampler-bench-")
    print(f"torch {torch.__version__}, torch threads {a.threads} (intra-op, set through the samplers' torch_threads), "
          f"{a.n} proposals per call, median of {a.calls} calls after {a.warmup} warm-up calls")
    import os

    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} (other processes slow these numbers)")
    print(f"{'skill':<16}{'sampler':<15}{'variant':<38}{'median ms':>10}{'p90 ms':>9}   weights")
    untrained = False
    for skill_name in skills:
        skill = reg.create("skill", skill_name)
        p = problems(skill_name, 1, 1, a.seed)[0]
        with skill_scene(single_skill_task(skill_name, p.size, p.start), seed=p.backend_seed, registry=reg) as scene:
            for sampler_name, variant, extra in VARIANTS:
                if extra and (getattr(skill, "subgoal_space", "SE3") != "SE3" or variant == "joint_trans"):
                    continue  # the extra settings are ICP settings: only mask subgoals use them
                run = default_run_dir(variant, skill_name, models_dir)
                if (run / "best.json").is_file():
                    where, source = models_dir, f"trained ({run})"
                else:
                    torch.manual_seed(a.seed)
                    model = build_model(variant, n_arms=len(skill.arms))
                    save_checkpoint(model, default_run_dir(variant, skill_name, tmp.name), "best", skill=skill_name,
                                    arms=list(skill.arms), n_points=len(scene.cloud.points_ds))
                    where, source, untrained = Path(tmp.name), "untrained (fresh initialisation)", True
                sampler = reg.create("sampler", sampler_name, variant=variant, checkpoints=str(where),
                                     torch_threads=a.threads, **extra)
                rng = np.random.default_rng(a.seed)
                times = []
                for k in range(a.warmup + a.calls):
                    ctx = scene.context(rng)
                    t0 = time.perf_counter()
                    out = sampler.sample(scene.cloud, skill, ctx, a.n)
                    dt = time.perf_counter() - t0
                    if len(out) != a.n:
                        raise SystemExit(f"{sampler_name}/{variant}: {len(out)} proposals instead of {a.n}")
                    if k >= a.warmup:
                        times.append(1e3 * dt)
                med = statistics.median(times)
                p90 = float(np.percentile(times, 90))
                icp = " + ICP" if getattr(skill, "subgoal_space", "SE3") == "SE3" and variant != "joint_trans" else ""
                icp += "".join(f" ({k} {v})" for k, v in extra.items())
                print(f"{skill_name:<16}{sampler_name:<15}{variant + icp:<38}{med:>10.1f}{p90:>9.1f}   {source}",
                      flush=True)
    if untrained:
        print("untrained models were timed where no trained one exists: the forward pass does not depend on the "
              "weights; the ICP part (+ ICP) varies with how many points the mask selects, so it is indicative.")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
