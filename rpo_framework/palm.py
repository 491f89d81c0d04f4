"""Geometry of the flat palms, for samplers that place them (no simulator needed).

A contact pose ``T_pc`` is the world pose of a palm's tip frame: the gel pad faces ``-y``,
``z`` is the palm's front (away from the wrist). :data:`PALM_CORNERS` are the corners of
the palm's volume in that frame — the pad with its backing plate, and the palm body
behind it towards the wrist — from the boxes of the robot description.
"""

from __future__ import annotations

import numpy as np

from .geometry import transform_points

#: Palm volume in the tip frame as (x, y, z) ranges (metres).
PALM_BOXES = (((-0.033, 0.033), (0.0, 0.013), (-0.038, 0.025)),
              ((-0.033, 0.033), (0.0, 0.103), (-0.143, -0.038)))
PALM_CORNERS = np.array([[x, y, z] for box in PALM_BOXES for x in box[0] for y in box[1] for z in box[2]])


def lowest_palm_z(T_pc: np.ndarray) -> float:
    """Height of the palm's lowest corner when its tip frame is at ``T_pc``."""
    return float(transform_points(T_pc, PALM_CORNERS)[:, 2].min())


def palm_frame(normal: np.ndarray, front_hint: np.ndarray) -> np.ndarray:
    """Rotation of a tip frame touching a face of outward ``normal`` (its ``y`` axis) with its
    front (``z``) along ``front_hint`` made orthogonal to the normal."""
    y = normal / np.linalg.norm(normal)
    z = front_hint - y * (front_hint @ y)
    z /= np.linalg.norm(z)
    return np.column_stack([np.cross(y, z), y, z])


def in_plane_fronts(u: np.ndarray, v: np.ndarray, m: int, rng: np.random.Generator) -> np.ndarray:
    """``(m, 3)`` palm fronts in the plane of the orthonormal ``u``, ``v`` (a face's plane):
    ``m`` equal steps of the full circle at a random phase, in random order."""
    ang = rng.uniform(0, 2 * np.pi / m) + 2 * np.pi * rng.permutation(m) / m
    return np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v


def palms_clear(p: np.ndarray, normal: np.ndarray, fronts: np.ndarray, T_o: np.ndarray,
                start_z: float, goal_z: float) -> np.ndarray:
    """For each front (``(m, 3)``) of a palm touching ``p`` on a face of outward ``normal``:
    whether its lowest corner stays at or above ``start_z`` now and ``goal_z`` after the
    object's move ``T_o`` (the palm moves with the object)."""
    xs = np.cross(normal, fronts)  # tip frame [x, y, z] = [normal x front, normal, front]
    c = PALM_CORNERS
    world = p + c[None, :, 0:1] * xs[:, None] + c[None, :, 1:2] * normal + c[None, :, 2:3] * fronts[:, None]
    moved = world @ T_o[:3, :3].T + T_o[:3, 3]
    return (world[..., 2].min(axis=1) >= start_z) & (moved[..., 2].min(axis=1) >= goal_z)
