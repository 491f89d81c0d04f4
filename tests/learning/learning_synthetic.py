"""Synthetic datasets in the format of rpo_framework.datagen.format, for the learning tests.

Cuboids rest on the table (top z = 0.1); ``pull_right`` samples touch the top face with
the pad facing down and move the box in SE(2) about its centroid; ``grasp_reorient``
samples tip the box forward by 90 deg onto the side face that faces +x most, held by the
palms on the two faces on the tipping axis. Masks are the points that end within
MASK_THRESHOLD of the table.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rpo_framework.datagen.format import MASK_THRESHOLD, Sample, write_manifest, write_shard
from rpo_framework.geometry import (box_surface_points, downsample_uniform, make_transform, rotation_about,
                                    transform_points)

TABLE_Z = 0.1
TINY_GAT = {"latent": 16, "hidden": 32, "layers": 2}
TINY_POINTNET = {"latent": 16, "hidden": 32}


def table_cloud(center=(0.4, 0.0), half=0.3, z=TABLE_Z, spacing=0.01) -> np.ndarray:
    g = np.arange(-half, half + 1e-9, spacing)
    xy = np.array(np.meshgrid(g + center[0], g + center[1])).reshape(2, -1).T
    return np.column_stack([xy, np.full(len(xy), z)])


def _frame(y_axis, z_axis) -> np.ndarray:
    y = np.asarray(y_axis, float) / np.linalg.norm(y_axis)
    z = np.asarray(z_axis, float) - y * (np.asarray(z_axis, float) @ y)
    z /= np.linalg.norm(z)
    return np.column_stack([np.cross(y, z), y, z])


def make_sample(skill: str, size: np.ndarray, object_id: int, seed: int, surface: np.ndarray) -> Sample:
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(-np.pi, np.pi)
    centre = np.array([rng.uniform(0.3, 0.5), rng.uniform(-0.15, 0.15), TABLE_Z + size[2] / 2])
    T_box = make_transform(rotation_about([0, 0, 1], yaw), centre)
    dense = box_surface_points(T_box, size, spacing=0.008)
    pts = downsample_uniform(dense, 100, rng)
    R_box = T_box[:3, :3]
    if skill == "pull_right":
        d, th = rng.uniform(-0.08, 0.08, 2), rng.uniform(-0.5, 0.5)
        c = np.array([centre[0], centre[1], 0.0])
        T_o = make_transform(p=c + [d[0], d[1], 0]) @ make_transform(rotation_about([0, 0, 1], th)) @ make_transform(p=-c)
        p = centre + R_box @ [rng.uniform(-0.3, 0.3) * size[0], rng.uniform(-0.3, 0.3) * size[1], size[2] / 2]
        front = rotation_about([0, 0, 1], rng.uniform(-np.pi, np.pi)) @ [1.0, 0, 0]
        T_pc = {"right": make_transform(_frame([0, 0, 1], front), p)}
    else:
        # tip forward: the side face facing +x most ends down, the palms hold the faces on
        # the tipping axis (so the mask is a function of the cloud, as for a forward pitch)
        sides = np.concatenate([R_box[:, :2], -R_box[:, :2]], axis=1)
        forward = sides[:, np.argmax(sides[0])]
        axis = np.cross(forward, [0.0, 0.0, -1.0])
        axis /= np.linalg.norm(axis)
        R = rotation_about(axis, np.pi / 2)
        width = size[0] if abs(forward @ R_box[:, 0]) < 0.5 else size[1]  # extent along the axis
        shift = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), 0.0])
        new_c = np.array([centre[0], centre[1], TABLE_Z - ((dense - centre) @ R.T)[:, 2].min()]) + shift
        T_o = make_transform(p=new_c) @ make_transform(R) @ make_transform(p=-centre)
        n = axis if axis[1] >= 0 else -axis  # the left palm touches the +y side
        down = np.array([0.0, 0.0, -1.0])
        T_pc = {"left": make_transform(_frame(n, down), centre + n * width / 2),
                "right": make_transform(_frame(-n, down), centre - n * width / 2)}
    mask = transform_points(T_o, pts)[:, 2] - TABLE_Z < MASK_THRESHOLD
    return Sample(points=dense, points_ds=pts, T_o=T_o, T_o_requested=T_o, T_pc=T_pc, mask=mask,
                  surface_points=surface, object_id=object_id, object_size=np.asarray(size), seed=seed)


def make_dataset(folder: Path, skill: str, n_objects: int = 6, per_object: int = 10, seed: int = 0,
                 n_shards: int = 2) -> Path:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    arms = ["right"] if skill == "pull_right" else ["left", "right"]
    rng = np.random.default_rng(seed)
    surface = table_cloud()
    samples = []
    for k in range(n_objects):
        size = rng.uniform(0.05, 0.1, 3)
        for j in range(per_object):
            samples.append(make_sample(skill, size, k, seed * 100_000 + k * 1000 + j, surface))
    chunks = np.array_split(np.arange(len(samples)), n_shards)
    shards = []
    for i, idx in enumerate(chunks):
        name = f"shard-{i:05d}.npz"
        part = [samples[j] for j in idx]
        meta = {"skill": skill, "code_version": "test", "mask_threshold": MASK_THRESHOLD,
                "seeds": [s.seed for s in part], "shard": i}
        sha = write_shard(folder / name, part, arms, meta)
        shards.append({"file": name, "samples": len(part), "sha256": sha, "seeds": [s.seed for s in part]})
    write_manifest(folder, {"skill": skill, "arms": arms, "format_version": 1, "mask_threshold": MASK_THRESHOLD,
                            "shards": shards, "samples": len(samples), "attempts": len(samples), "stats": {}})
    return folder


class FakeSkill:
    def __init__(self, name: str, arms: tuple[str, ...], space: str):
        self.name, self.arms, self.subgoal_space = name, arms, space


PULL = FakeSkill("pull_right", ("right",), "SE2")
GRASP = FakeSkill("grasp_reorient", ("left", "right"), "SE3")
