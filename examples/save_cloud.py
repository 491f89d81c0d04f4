"""Save a simulated observation of a task's object as a point cloud to plan from.

The cloud is what the planner would see: the four simulated cameras' depth images fused
into the segmented object cloud on a 3 mm grid, in metres, in the robot's world frame (the
format ``rpo plan TASK --cloud FILE`` expects; ``.ply`` and ``.pcd`` are written with
Open3D, ``.npy`` as an (N, 3) float64 array)::

    python examples/save_cloud.py tasks/pull_grasp.yaml --out clean.ply
    python examples/save_cloud.py tasks/pull_grasp.yaml --out noisy.ply --set perception.noise.enabled=true
    python examples/save_cloud.py tasks/pull_grasp.yaml --out sparse.ply --drop 0.3
    rpo plan tasks/pull_grasp.yaml --cloud noisy.ply      # plan for the object the cloud shows
    rpo run tasks/pull_grasp.yaml --cloud noisy.ply       # ... and execute with the true object

``--frame`` writes the points in another frame: the file then holds ``inverse(FRAME) @ p``
for every world point ``p``, and ``--cloud-frame FRAME`` maps them back (FRAME as for
``--cloud-frame``: 16 numbers, 7 numbers ``x y z qx qy qz qw``, or a .npy/.txt file).
See docs/clouds.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without installing


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("task", help="task YAML file")
    parser.add_argument("--out", required=True, help="cloud file to write (.ply, .pcd or .npy)")
    parser.add_argument("--set", dest="set_", action="append", default=[], metavar="KEY=VALUE",
                        help="override a task value (repeatable), e.g. perception.noise.enabled=true")
    parser.add_argument("--seed", type=int, default=None, help="seed of the camera noise and --drop (default: the task's)")
    parser.add_argument("--drop", type=float, default=0.0, help="fraction of the points to remove at random (0-1)")
    parser.add_argument("--frame", default=None, help="write the points in this frame (see --cloud-frame)")
    args = parser.parse_args(argv)

    from rpo_framework.cloud import save_observed_cloud
    from rpo_framework.errors import RpoError
    from rpo_framework.registry import get_registry
    from rpo_framework.task import load_task

    try:
        reg = get_registry()
        task = load_task(args.task, args.set_, registry=reg)
        info = save_observed_cloud(task, args.out, reg, seed=args.seed, drop=args.drop, frame=args.frame)
    except RpoError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return RpoError.exit_code
    print(f"{info['file']}: {info['points']} points ({info['observed']} observed, {info['dropped']} dropped; "
          f"depth noise {'on' if info['noise'] else 'off'}, seed {info['seed']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
