"""The layers of the code, read from the import statements (``ast``, nothing is imported).

* ``rpo_framework`` (the core) imports no plugin: nothing from ``rpo_plugins`` / ``plugins``.
* No backend imports another: the pybullet backend's modules (``pybullet_backend`` and the
  private ``_pybullet_*``) and the SAPIEN backend's (``sapien_backend``, ``_sapien_*``) import
  nothing of each other, and the shared private modules (``_base``, ``_common``, ...) import
  neither.
* No plugin imports the task schema (``rpo_framework.task``): plugins read the scene
  vocabulary (``rpo_framework.scene``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = {"rpo_framework": "rpo_framework", "rpo": "rpo", "plugins": "rpo_plugins"}
BACKENDS = ("pybullet", "sapien")


def module_name(path: Path) -> str:
    """The dotted import name of a source file (the folder plugins/ is ``rpo_plugins``)."""
    rel = path.relative_to(ROOT).with_suffix("")
    parts = [PACKAGES[rel.parts[0]], *rel.parts[1:]]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> list[tuple[int, list[str]]]:
    """Per import statement of a file, its line and the absolute module names it may load,
    relative ones resolved: ``from a import b`` may load ``a`` and ``a.b`` (``b`` may be a
    module); ``import a, c`` gives one entry per name."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, [a.name]) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join([*anchor, base] if base else anchor)
            found.append((node.lineno, [base, *(f"{base}.{a.name}" for a in node.names if a.name != "*")]))
    return found


def sources() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def backend_of(module: str) -> str | None:
    """Which backend a module of ``rpo_plugins.backends`` belongs to (``None``: shared or elsewhere)."""
    if not within(module, "rpo_plugins.backends"):
        return None
    leaf = module.split(".")[2] if module.count(".") >= 2 else ""
    for b in BACKENDS:
        if leaf == f"{b}_backend" or leaf.startswith(f"_{b}"):
            return b
    return None


def violations(files: list[Path] | None = None) -> list[str]:
    """Every import statement that breaks a rule, one line per statement and rule."""
    out = []
    for path in files if files is not None else sources():
        me = module_name(path)
        where = path.relative_to(ROOT)
        mine = backend_of(me)
        for line, names in imports_of(path):
            plugin = next((t for t in names if within(t, "rpo_plugins") or within(t, "plugins")), None)
            if within(me, "rpo_framework") and plugin:
                out.append(f"{where}:{line}: the core imports the plugin module {plugin}")
            schema = next((t for t in names if within(t, "rpo_framework.task")), None)
            if within(me, "rpo_plugins") and schema:
                out.append(f"{where}:{line}: a plugin imports the task schema ({schema}); use rpo_framework.scene")
            other = next((t for t in names if backend_of(t) not in (None, mine)), None)
            if within(me, "rpo_plugins.backends") and other:
                owner = f"the {mine} backend" if mine else "a shared backend module"
                out.append(f"{where}:{line}: {owner} imports the {backend_of(other)} backend's {other}")
    return sorted(set(out))


def test_the_layers_hold():
    assert violations() == []


def test_every_package_is_read():
    names = {module_name(p) for p in sources()}
    for expected in ("rpo_framework.planner", "rpo_framework.scene", "rpo", "rpo_plugins.backends._base",
                     "rpo_plugins.backends.pybullet_backend", "rpo_plugins.backends.sapien_backend",
                     "rpo_plugins.samplers.heuristic"):
        assert expected in names


@pytest.mark.parametrize("where, text, problem", [
    ("rpo_framework/_probe.py", "from rpo_plugins.backends import _common\n", "the core imports the plugin"),
    ("rpo_framework/geometry/_probe.py", "import plugins.samplers.heuristic\n", "the core imports the plugin"),
    ("plugins/samplers/_probe.py", "from rpo_framework.task import Surface\n", "imports the task schema"),
    ("plugins/skills/_probe.py", "from rpo_framework import task\n", "imports the task schema"),
    ("plugins/backends/sapien_backend.py", "from .pybullet_backend import pb\n", "the sapien backend imports"),
    ("plugins/backends/_sapien_probe.py", "from ._pybullet_world import pb\n", "the sapien backend imports"),
    ("plugins/backends/pybullet_backend.py", "from . import sapien_backend\n", "the pybullet backend imports"),
    ("plugins/backends/_base.py", "import rpo_plugins.backends.sapien_backend\n", "a shared backend module"),
])
def test_a_violation_is_found(tmp_path, monkeypatch, where, text, problem):
    """Each rule catches what it forbids (the probe file is read as if it lived at ``where``)."""
    fake_root = tmp_path / "src"
    target = fake_root / where
    target.parent.mkdir(parents=True)
    target.write_text(text)
    monkeypatch.setitem(globals(), "ROOT", fake_root)
    found = violations([target])
    assert len(found) == 1 and problem in found[0], found


def test_shared_helpers_are_allowed(tmp_path, monkeypatch):
    fake_root = tmp_path / "src"
    target = fake_root / "plugins/backends/sapien_backend.py"
    target.parent.mkdir(parents=True)
    target.write_text("from ._base import SceneBackend\nfrom ._vhacd import vhacd\nfrom rpo_framework.scene import Cuboid\n")
    monkeypatch.setitem(globals(), "ROOT", fake_root)
    assert violations([target]) == []
