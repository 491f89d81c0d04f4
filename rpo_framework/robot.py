"""The robot's description: the bimanual YuMi with flat palms, as data (no simulator needed).

One home for what the project knows about its robot:

* the run-time facts (:func:`robot_config`: ``rpo_framework/assets/yumi_palms.yaml`` — joint
  order, home configuration, link groups, self-collision filtering, compliance joints and
  gains, arm control, frictions, the camera rig the perception builds);
* the robot description as text (:func:`urdf_text`, :func:`kinematic_urdf`,
  :func:`absolute_mesh_paths`), which both simulator backends load and from which
  :mod:`rpo_framework.kinematics` reads its arm chains;
* the travel of the passive wrist compliance (:func:`compliance_travel`);
* the geometry of the flat palms, for samplers that place them and for pictures
  (:data:`PALM_BOXES`, :func:`palm_frame`, :func:`palms_clear`, ...).

A contact pose ``T_pc`` is the world pose of a palm's tip frame (``yumi_tip_*``): the gel
pad faces ``-y``, ``z`` is the palm's front (away from the wrist). :data:`PALM_CORNERS` are
the corners of the palm's volume in that frame — the pad with its backing plate, and the
palm body behind it towards the wrist — from the boxes of the robot description.
"""

from __future__ import annotations

import functools
import re
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .geometry import transform_points

# ------------------------------------------------------------------------------- facts


@functools.lru_cache(maxsize=1)
def robot_config() -> dict[str, Any]:
    """The run-time robot facts (``rpo_framework/assets/yumi_palms.yaml``)."""
    text = resources.files("rpo_framework").joinpath("assets", "yumi_palms.yaml").read_text()
    return yaml.safe_load(text)


def palm_name(arm: str) -> str:
    """Collision-group name of an arm's palm (``"palm_left"`` / ``"palm_right"``)."""
    return f"palm_{arm}"


# ------------------------------------------------------------------- robot description


def urdf_text() -> str:
    """The project's robot description (``rpo_framework/assets/yumi_palms.urdf``) as text."""
    return resources.files("rpo_framework").joinpath("assets", robot_config()["urdf"]).read_text()


def absolute_mesh_paths(text: str) -> str:
    """The robot description with its relative mesh file names (``meshes/*.obj`` beside
    the URDF) made absolute, for a copy written elsewhere (the backends load the robot from
    a temporary directory)."""
    assets = Path(str(resources.files("rpo_framework").joinpath("assets")))

    def absolute(m: re.Match) -> str:
        path = assets / m.group(2)
        if not path.is_file():
            raise RuntimeError(f"robot description: mesh {m.group(2)!r} not found in {assets}")
        return f'{m.group(1)}"{path.as_posix()}"'

    return re.sub(r'(<mesh filename=)"(?!/|package://)([^"]+)"', absolute, text)


def kinematic_urdf(text: str) -> str:
    """The robot with its palm and gel joints fixed at 0 (a query world's copy)."""
    cfg = robot_config()["compliance"]["joints"]
    for name in [*cfg["left"], *cfg["right"]]:
        text, n = re.subn(rf'(<joint name="{name}" type=)"prismatic"', r'\1"fixed"', text)
        if n != 1:
            raise RuntimeError(f"robot description has no prismatic joint {name!r}")
    return text


# ------------------------------------------------------------------------- compliance

#: Palm compliance travel (m) assumed when the robot description cannot be read.
DEFAULT_COMPLIANCE_TRAVEL = 0.0075


@functools.lru_cache(maxsize=None)
def compliance_travel(arm: str) -> float:
    """How far (m) the palm of ``arm`` gives way along its normal before it is rigid, by
    the robot description: the summed upper limits of the arm's compliance joints (palm
    and gel); :data:`DEFAULT_COMPLIANCE_TRAVEL` when the description cannot be read (the
    default of :meth:`rpo_framework.interfaces.Robot.compliance_travel`)."""
    try:
        assets = resources.files("rpo_framework").joinpath("assets")
        cfg = yaml.safe_load(assets.joinpath("yumi_palms.yaml").read_text())
        names = set(cfg["compliance"]["joints"][arm])
        root = ET.fromstring(assets.joinpath(cfg["urdf"]).read_text())
        total = 0.0
        for joint in root.iter("joint"):
            if joint.get("name") in names and joint.get("type") == "prismatic":
                total += float(joint.find("limit").get("upper"))
        return total if total > 0 else DEFAULT_COMPLIANCE_TRAVEL
    except Exception:  # no description in this installation: the facts' palm travel
        return DEFAULT_COMPLIANCE_TRAVEL


# ------------------------------------------------------------------------ palm geometry

#: Palm volume in the tip frame as (x, y, z) ranges (metres).
PALM_BOXES = (((-0.033, 0.033), (0.0, 0.013), (-0.038, 0.025)),
              ((-0.033, 0.033), (0.0, 0.103), (-0.143, -0.038)))
PALM_CORNERS = np.array([[x, y, z] for box in PALM_BOXES for x in box[0] for y in box[1] for z in box[2]])


def along_normal(T: np.ndarray, d: float) -> np.ndarray:
    """The tip pose ``T`` moved by ``d`` along its own ``+y`` (away from the object for
    ``d > 0``, into it for ``d < 0``)."""
    out = np.array(T, float)
    out[:3, 3] += d * out[:3, 1]
    return out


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


__all__ = [
    "DEFAULT_COMPLIANCE_TRAVEL",
    "PALM_BOXES",
    "PALM_CORNERS",
    "absolute_mesh_paths",
    "along_normal",
    "compliance_travel",
    "in_plane_fronts",
    "kinematic_urdf",
    "lowest_palm_z",
    "palm_frame",
    "palm_name",
    "palms_clear",
    "robot_config",
    "urdf_text",
]
