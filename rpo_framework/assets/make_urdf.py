"""Generate ``yumi_palms.urdf`` from the robot facts (run by hand; the output is committed).

Usage::

    python rpo_framework/assets/make_urdf.py FACTS.yaml [OUT.urdf]

``FACTS.yaml`` is the project's robot fact sheet (joint origins, axes, limits, damping,
link extents, palm and table geometry). The generated description is the one the
simulator backends load:

* ``world`` -> ``yumi_body`` (fixed, z = 0.1), two 7-DOF arms with the facts' joint
  origins/axes/limits/damping, each ending in ``yumi_link_7_*``;
* each palm hangs off ``yumi_link_7_*`` on its prismatic compliance joint
  ``yumi_palm_*`` (axis +y, 0..7.5 mm), the gel pad on ``yumi_gel_*``, and a massless-ish
  fixed frame ``yumi_tip_*`` at the centre of the gel face (the contact frame ``T_pc``);
* ``table_top`` fixed to ``yumi_body`` (``yumi_body_to_table_top``), its top face at
  world z = 0.1.

Collision and visual geometry are boxes: every arm link is the axis-aligned box of its
``link_extents`` (conservative); the palm is ``mpalms_top`` + ``mpalms_body`` + a backing
plate behind the gel (filling ``mpalms_all_coarse`` above the body), the gel pad is
``mpalms_gel``; the robot body is a stack of boxes inside its extents that leaves room for
the shoulders (a single box of the body's extents would swallow the first arm links).
Masses are plausible guesses for a YuMi (about 8 kg per arm); inertias are those of solid
boxes of the link's extents.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import yaml

# Plausible link masses (kg), about 8 kg per arm. The palm and its gel pad must not be
# too light: with a 50 g palm and a 5 g pad, pybullet's solver let a palm pressed on a box
# push it sideways by up to 15 cm during a straight 10 cm pull; from ~100 g / 20 g on the
# box follows the palm to a few millimetres. (Pressing down, the palm's weight adds to
# the 1 N of its compliance spring.)
LINK_MASS = {1: 2.0, 2: 1.6, 3: 1.4, 4: 1.2, 5: 0.9, 6: 0.6, 7: 0.25}
PALM_MASS = 0.25
GEL_MASS = 0.05
TIP_MASS = 0.001
BODY_MASS = 15.0
TABLE_MASS = 10.0

# Boxes of the robot body in the yumi_body frame (min, max), inside the facts' body
# extents: the full-width base block up to 0.16 m and, above it, a narrower torso behind
# the shoulder joints (x <= -0.04, |y| <= 0.12) that leaves the elbows room to fold back.
BODY_BOXES = [
    ((-0.3607, -0.1997, -0.1), (0.1349, 0.1997, 0.16)),
    ((-0.3607, -0.12, 0.16), (-0.04, 0.12, 0.4709)),
]

COLORS = {
    "body": (0.75, 0.75, 0.78, 1.0),
    "arm": (0.88, 0.88, 0.9, 1.0),
    "wrist": (0.3, 0.3, 0.32, 1.0),
    "palm": (0.25, 0.45, 0.75, 1.0),
    "gel": (0.15, 0.15, 0.15, 1.0),
    "table": (0.72, 0.6, 0.45, 1.0),
}


def _fmt(v) -> str:
    return " ".join(f"{float(x):.10g}" for x in v)


def _box_inertia(mass: float, size) -> tuple[float, float, float]:
    x, y, z = (max(float(s), 1e-3) for s in size)
    return mass * (y * y + z * z) / 12, mass * (x * x + z * z) / 12, mass * (x * x + y * y) / 12


def _boxes_xml(boxes, color: str) -> str:
    out = []
    for lo, hi in boxes:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        c, s = (lo + hi) / 2, hi - lo
        geom = f'<origin xyz="{_fmt(c)}" rpy="0 0 0"/><geometry><box size="{_fmt(s)}"/></geometry>'
        out.append(f'    <visual>{geom}<material name="{color}"/></visual>')
        out.append(f"    <collision>{geom}</collision>")
    return "\n".join(out)


def _link(name: str, mass: float, boxes=(), color: str = "arm") -> str:
    if boxes:
        lo = np.min([b[0] for b in boxes], axis=0)
        hi = np.max([b[1] for b in boxes], axis=0)
        com, size = (lo + hi) / 2, hi - lo
    else:
        com, size = np.zeros(3), np.full(3, 0.01)
    ixx, iyy, izz = _box_inertia(mass, size)
    inertial = (f'    <inertial><origin xyz="{_fmt(com)}" rpy="0 0 0"/><mass value="{mass:.6g}"/>'
                f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>')
    body = "\n".join(x for x in (inertial, _boxes_xml(boxes, color)) if x)
    return f'  <link name="{name}">\n{body}\n  </link>'


def _joint(j: dict) -> str:
    lines = [f'  <joint name="{j["name"]}" type="{j["type"]}">',
             f'    <parent link="{j["parent"]}"/>', f'    <child link="{j["child"]}"/>',
             f'    <origin xyz="{_fmt(j["origin_xyz"])}" rpy="{_fmt(j["origin_rpy"])}"/>']
    if j["type"] != "fixed":
        lines.append(f'    <axis xyz="{_fmt(j["axis"])}"/>')
        lim = j.get("limit", {})
        effort = lim.get("effort", 10.0)
        velocity = lim.get("velocity", 1.0)
        lines.append(f'    <limit lower="{lim["lower"]:.10g}" upper="{lim["upper"]:.10g}" '
                     f'effort="{effort:.10g}" velocity="{velocity:.10g}"/>')
        damping = j.get("dynamics", {}).get("damping", 0.0)
        lines.append(f'    <dynamics damping="{damping:.10g}" friction="0"/>')
    lines.append("  </joint>")
    return "\n".join(lines)


def build_urdf(facts: dict) -> str:
    ext = {}
    for key, box in facts["link_extents"].items():
        for name in key.split("/"):
            ext[name.strip()] = (box["bbox_min"], box["bbox_max"])
    palm = facts["palm"]["mesh_extents_in_palm_frame"]
    top, body, gel, coarse = (palm[k] for k in ("mpalms_top", "mpalms_body", "mpalms_gel", "mpalms_all_coarse"))
    plate = ((body["bbox_min"][0], gel["bbox_max"][1], body["bbox_max"][2]),
             (body["bbox_max"][0], gel["bbox_max"][1] + 0.01, coarse["bbox_max"][2]))
    table = facts["table"]["top_extent_in_table_frame"]

    links = [
        '  <link name="world"/>',
        _link("yumi_body", BODY_MASS, BODY_BOXES, "body"),
        _link("table_top", TABLE_MASS, [(table["bbox_min"], table["bbox_max"])], "table"),
    ]
    for side in ("r", "l"):
        for i in range(1, 8):
            links.append(_link(f"yumi_link_{i}_{side}", LINK_MASS[i], [ext[f"yumi_link_{i}_{side}"]],
                               "wrist" if i == 7 else "arm"))
        links.append(_link(f"yumi_palm_{side}", PALM_MASS,
                           [(top["bbox_min"], top["bbox_max"]), (body["bbox_min"], body["bbox_max"]), plate], "palm"))
        links.append(_link(f"yumi_gel_{side}", GEL_MASS, [(gel["bbox_min"], gel["bbox_max"])], "gel"))
        links.append(_link(f"yumi_tip_{side}", TIP_MASS))
    joints = [_joint(j) for j in facts["joints"]]
    materials = "\n".join(f'  <material name="{k}"><color rgba="{_fmt(v)}"/></material>' for k, v in COLORS.items())
    header = ("<?xml version=\"1.0\"?>\n"
              "<!-- ABB YuMi (IRB 14000) with two flat palms: primitive collision geometry.\n"
              "     Generated by rpo_framework/assets/make_urdf.py from the robot facts; do not edit by hand. -->\n"
              '<robot name="yumi_palms">')
    return "\n".join([header, materials, *links, *joints, "</robot>", ""])


def main(argv: list[str]) -> int:
    if len(argv) not in (2, 3):
        print(__doc__)
        return 2
    facts = yaml.safe_load(Path(argv[1]).read_text())
    out = Path(argv[2]) if len(argv) == 3 else Path(__file__).with_name("yumi_palms.urdf")
    out.write_text(build_urdf(facts))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
