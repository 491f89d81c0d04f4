"""Generate ``yumi_palms.urdf`` and its collision meshes from the robot facts and the
collision hulls (run by hand; the output is committed).

Usage::

    python rpo_framework/assets/make_urdf.py FACTS.yaml HULLS.yaml [OUT.urdf]

``FACTS.yaml`` is the project's robot fact sheet (joint origins, axes, limits, damping,
link extents, palm and table geometry); ``HULLS.yaml`` holds the convex hulls of the arm
links (in each link's frame, one hull for both arms) and of horizontal slabs of the robot
body (in the ``yumi_body`` frame). Both are reference files the developers keep outside
the package (``yumi_palms_facts.yaml``, ``yumi_collision_hulls.yaml``); nothing reads them
at run time, only this script, run by hand. ``OUT.urdf`` defaults to ``yumi_palms.urdf`` beside this
script; the meshes are written to ``meshes/`` beside it (``*.obj`` there are replaced).
The generated description is the one the simulator backends load:

* ``world`` -> ``yumi_body`` (fixed, z = 0.1), two 7-DOF arms with the facts' joint
  origins/axes/limits/damping, each ending in ``yumi_link_7_*``;
* each palm hangs off ``yumi_link_7_*`` on its prismatic compliance joint
  ``yumi_palm_*`` (axis +y, 0..7.5 mm), the gel pad on ``yumi_gel_*``, and a massless-ish
  fixed frame ``yumi_tip_*`` at the centre of the gel face (the contact frame ``T_pc``);
* ``table_top`` fixed to ``yumi_body`` (``yumi_body_to_table_top``), its top face at
  world z = 0.1.

Geometry. Every arm link (``meshes/yumi_link_<i>.obj``, shared by both arms) and the robot
body (``meshes/yumi_body_slab_<k>.obj``, one convex mesh per slab: the body is concave, a
4-6 cm high plinth in front, a narrow torso, the shoulder housings) is a convex triangle
mesh, collision and visual alike (so pybullet's rendered cameras and SAPIEN's ray-cast
cameras see the same robot). The backends load each mesh as one convex shape. The palm
is ``mpalms_top`` + ``mpalms_body`` + a backing plate behind the gel (filling
``mpalms_all_coarse`` above the body), the gel pad is ``mpalms_gel``: boxes of the facts.

Padding. Every hull is grown by ``PADDING`` = 5 mm before it is written
(:func:`padded_hull`): each vertex moves outwards by ``PADDING * m``, ``m`` the shortest
vector with ``n . m >= 1`` for the normal ``n`` of every hull face at that vertex (a knife
edge of a thin body slab, where ``m`` would be long, is replaced by a small ball cover
instead), so the hull grows by at least 5 mm in every direction and by at most 10 mm at
the sharpest corners; the link meshes keep their 48 vertices, the slabs have at most 93,
which keeps the collision query fast. Why 5 mm: the given hulls are 48 (body slabs: 40)
vertices picked from the full hulls and keep only 91-98 % of their volume, i.e. they lie
up to a few millimetres inside the coarse meshes, which themselves only approximate the
real shells; 5 mm makes the model conservative against that and against the few
millimetres of tracking error of the arms, while costing far less reach than the old
axis-aligned boxes of ``link_extents`` (1.8-2.6x a link hull's volume) and the old solid
body block up to 16 cm above the table. Two links reported touching are thus up to 1 cm
apart in reality, a link touching the table or a surface up to 5 mm. The palms and gel
pads are not padded: they are meant to touch.

Masses are plausible guesses for a YuMi (about 8 kg per arm); inertias are those of solid
boxes of the link's extents (unchanged by the collision meshes).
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

#: Outward padding (m) of the link and body hulls (see the module notes).
PADDING = 0.005
#: Where the meshes go, relative to the URDF (the URDF refers to them by this relative path).
MESH_DIR = "meshes"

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


def _corner_offset(normals: np.ndarray) -> np.ndarray | None:
    """The shortest ``m`` with ``n . m >= 1`` for each row ``n`` of ``normals`` (unit outward
    normals of the hull faces at one vertex), a 3-variable quadratic programme; ``None``
    where the solver finds none."""
    from scipy.optimize import minimize

    n_bar = normals.sum(axis=0)
    n_bar /= np.linalg.norm(n_bar)
    res = minimize(lambda m: m @ m, n_bar * 2.0, jac=lambda m: 2 * m, method="SLSQP",
                   constraints=[{"type": "ineq", "fun": lambda m: normals @ m - 1.0, "jac": lambda m: normals}],
                   options={"ftol": 1e-12, "maxiter": 200})
    worst = float((normals @ res.x).min())
    if not res.success or worst < 0.99:
        return None
    return res.x / min(1.0, worst)  # exactly feasible after the solver's rounding


#: A hull corner whose shortest offset ``m`` (see :func:`padded_hull`) is longer than this
#: (a knife edge, as at the thin body slabs' sloped fronts) is padded by a ball instead.
MAX_CORNER_OFFSET = 2.0


def _ball_cover() -> np.ndarray:
    """12 points whose convex hull (an icosahedron) contains the unit ball: the icosahedron's
    vertices scaled by its circumradius over its inradius (1.258)."""
    g = (1 + 5 ** 0.5) / 2
    P = np.array([(0, s1, s2 * g) for s1 in (-1, 1) for s2 in (-1, 1)], float)
    P = np.concatenate([P, np.roll(P, 1, axis=1), np.roll(P, 2, axis=1)])
    P /= np.linalg.norm(P, axis=1, keepdims=True)
    inradius = g * g / (3 ** 0.5 * (1 + g * g) ** 0.5)  # of the unit-circumradius icosahedron
    return P / inradius


def padded_hull(vertices, padding: float = PADDING) -> tuple[np.ndarray, np.ndarray]:
    """The convex hull of ``vertices`` grown outwards by ``padding``: (vertices, faces).

    Each hull vertex ``v`` moves to ``v + padding * m``, ``m`` the shortest vector with
    ``n_f . m >= 1`` for the normals ``n_f`` of all hull triangles at ``v``. Then ``n . m >= 1``
    for every unit ``n`` of the vertex's normal cone (a convex combination of the ``n_f``),
    so the support value of the hull grows by at least ``padding`` in each direction of that
    cone. A box corner moves by ``sqrt(3) * padding`` (the box grown by ``padding``), a point
    of a flat face by ``padding``. Where ``|m|`` would exceed ``MAX_CORNER_OFFSET`` (a knife
    edge, which would grow a spike), ``v`` is replaced by 12 points around it whose hull
    contains the ball of radius ``padding`` (at most 1.26x further out). Either way the padded
    hull contains the hull's Minkowski sum with that ball, and grows by at most
    ``MAX_CORNER_OFFSET * padding`` anywhere.
    """
    import trimesh

    hull = trimesh.convex.convex_hull(np.asarray(vertices, float))
    V, F, N = np.asarray(hull.vertices), np.asarray(hull.faces), np.asarray(hull.face_normals)
    points = []
    for i in range(len(V)):
        m = _corner_offset(N[np.any(F == i, axis=1)])
        if m is not None and np.linalg.norm(m) <= MAX_CORNER_OFFSET:
            points.append(V[i][None] + padding * m)
        else:
            points.append(V[i] + padding * _ball_cover())
    out = trimesh.convex.convex_hull(np.concatenate(points))
    if not (out.is_watertight and out.is_winding_consistent and out.volume > hull.volume):
        raise ValueError("padding did not give a closed convex mesh around the hull")
    return np.asarray(out.vertices), np.asarray(out.faces)


def obj_text(vertices: np.ndarray, faces: np.ndarray, comment: str) -> str:
    """A Wavefront .obj of a triangle mesh (faces 0-based in, 1-based out; outward winding)."""
    lines = [f"# {comment}", *(f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices),
             *(f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces)]
    return "\n".join(lines) + "\n"


def build_meshes(hulls: dict, padding: float = PADDING) -> dict[str, str]:
    """The padded convex meshes as .obj texts: ``{file name: text}`` with one
    ``yumi_link_<i>.obj`` per arm link (link frame) and one ``yumi_body_slab_<k>.obj`` per
    body slab (``yumi_body`` frame)."""
    meshes = {}
    for i in range(1, 8):
        V, F = padded_hull(hulls[f"link_{i}"]["vertices"], padding)
        meshes[f"yumi_link_{i}.obj"] = obj_text(V, F, f"yumi_link_{i} (both arms): convex hull padded by "
                                                f"{padding * 1000:g} mm, link frame; generated by make_urdf.py")
    for k, slab in enumerate(hulls["body_slabs"]):
        V, F = padded_hull(slab["vertices"], padding)
        z0, z1 = slab["z_range"]
        meshes[f"yumi_body_slab_{k}.obj"] = obj_text(
            V, F, f"yumi_body slab {k} (z {z0:g}..{z1:g}): convex hull padded by {padding * 1000:g} mm, "
                  "yumi_body frame; generated by make_urdf.py")
    return meshes


def _meshes_xml(files, color: str) -> str:
    out = []
    for f in files:
        geom = f'<origin xyz="0 0 0" rpy="0 0 0"/><geometry><mesh filename="{MESH_DIR}/{f}"/></geometry>'
        out.append(f'    <visual>{geom}<material name="{color}"/></visual>')
        out.append(f"    <collision>{geom}</collision>")
    return "\n".join(out)


def _boxes_xml(boxes, color: str) -> str:
    out = []
    for lo, hi in boxes:
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        c, s = (lo + hi) / 2, hi - lo
        geom = f'<origin xyz="{_fmt(c)}" rpy="0 0 0"/><geometry><box size="{_fmt(s)}"/></geometry>'
        out.append(f'    <visual>{geom}<material name="{color}"/></visual>')
        out.append(f"    <collision>{geom}</collision>")
    return "\n".join(out)


def _link(name: str, mass: float, boxes=(), color: str = "arm", meshes=(), extent=None) -> str:
    """A link with box geometry ``boxes`` and/or convex ``meshes``; its inertia is that of
    a solid box of ``extent`` (min, max), by default the boxes' bounding box."""
    if extent is None and boxes:
        extent = (np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0))
    if extent is not None:
        lo, hi = np.asarray(extent[0], float), np.asarray(extent[1], float)
        com, size = (lo + hi) / 2, hi - lo
    else:
        com, size = np.zeros(3), np.full(3, 0.01)
    ixx, iyy, izz = _box_inertia(mass, size)
    inertial = (f'    <inertial><origin xyz="{_fmt(com)}" rpy="0 0 0"/><mass value="{mass:.6g}"/>'
                f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>')
    body = "\n".join(x for x in (inertial, _boxes_xml(boxes, color), _meshes_xml(meshes, color)) if x)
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


def build_urdf(facts: dict, hulls: dict) -> str:
    """The URDF text; it refers to the meshes of :func:`build_meshes` under ``meshes/``."""
    ext = {}
    for key, box in facts["link_extents"].items():
        for name in key.split("/"):
            ext[name.strip()] = (box["bbox_min"], box["bbox_max"])
    palm = facts["palm"]["mesh_extents_in_palm_frame"]
    top, body, gel, coarse = (palm[k] for k in ("mpalms_top", "mpalms_body", "mpalms_gel", "mpalms_all_coarse"))
    plate = ((body["bbox_min"][0], gel["bbox_max"][1], body["bbox_max"][2]),
             (body["bbox_max"][0], gel["bbox_max"][1] + 0.01, coarse["bbox_max"][2]))
    table = facts["table"]["top_extent_in_table_frame"]
    slabs = [f"yumi_body_slab_{k}.obj" for k in range(len(hulls["body_slabs"]))]

    links = [
        '  <link name="world"/>',
        _link("yumi_body", BODY_MASS, color="body", meshes=slabs, extent=ext["yumi_body"]),
        _link("table_top", TABLE_MASS, [(table["bbox_min"], table["bbox_max"])], "table"),
    ]
    for side in ("r", "l"):
        for i in range(1, 8):
            links.append(_link(f"yumi_link_{i}_{side}", LINK_MASS[i], color="wrist" if i == 7 else "arm",
                               meshes=[f"yumi_link_{i}.obj"], extent=ext[f"yumi_link_{i}_{side}"]))
        links.append(_link(f"yumi_palm_{side}", PALM_MASS,
                           [(top["bbox_min"], top["bbox_max"]), (body["bbox_min"], body["bbox_max"]), plate], "palm"))
        links.append(_link(f"yumi_gel_{side}", GEL_MASS, [(gel["bbox_min"], gel["bbox_max"])], "gel"))
        links.append(_link(f"yumi_tip_{side}", TIP_MASS))
    joints = [_joint(j) for j in facts["joints"]]
    materials = "\n".join(f'  <material name="{k}"><color rgba="{_fmt(v)}"/></material>' for k, v in COLORS.items())
    header = ("<?xml version=\"1.0\"?>\n"
              "<!-- ABB YuMi (IRB 14000) with two flat palms: convex-mesh arm links and body slabs\n"
              f"     (meshes/*.obj, padded by {PADDING * 1000:g} mm), box palms, gel pads and table.\n"
              "     Generated by rpo_framework/assets/make_urdf.py from the robot facts and collision hulls;\n"
              "     do not edit by hand. -->\n"
              '<robot name="yumi_palms">')
    return "\n".join([header, materials, *links, *joints, "</robot>", ""])


def main(argv: list[str]) -> int:
    if len(argv) not in (3, 4):
        print(__doc__)
        return 2
    facts = yaml.safe_load(Path(argv[1]).read_text())
    hulls = yaml.safe_load(Path(argv[2]).read_text())
    out = Path(argv[3]) if len(argv) == 4 else Path(__file__).with_name("yumi_palms.urdf")
    mesh_dir = out.parent / MESH_DIR
    mesh_dir.mkdir(parents=True, exist_ok=True)
    meshes = build_meshes(hulls)
    for old in mesh_dir.glob("*.obj"):
        if old.name not in meshes:
            old.unlink()
    for name, text in meshes.items():
        (mesh_dir / name).write_text(text)
    out.write_text(build_urdf(facts, hulls))
    print(f"wrote {out} and {len(meshes)} meshes in {mesh_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
