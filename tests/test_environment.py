"""The test extra installs everything the project ships, so no test can skip for a package."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest

from skip_policy import skip_is_for_a_missing_package

#: Every third-party package a shipped plugin or executor imports.
SHIPPED = ["numpy", "scipy", "torch", "torch_geometric", "pybullet", "sapien", "open3d", "ompl",
           "pluggy", "yaml", "pydantic", "trimesh", "typer", "rich", "ray", "safetensors", "numba"]


@pytest.mark.parametrize("module", SHIPPED)
def test_every_shipped_package_is_installed(module):
    if module == "open3d":  # imported through the project's loader, which preloads libusb
        from rpo_framework.geometry._open3d import import_open3d

        assert import_open3d().__name__ == "open3d"
    else:
        importlib.import_module(module)


def test_a_skip_for_a_missing_package_fails_the_run(pytester):
    here = Path(__file__).parent
    pytester.makeconftest((here / "conftest.py").read_text().replace(
        'Path(__file__).parent / "plugins"', repr(str(here / "plugins"))))
    pytester.makepyfile(test_skips="""
        import pytest

        def test_missing():
            pytest.importorskip("surely_not_a_module_rpo")

        def test_gpu():
            pytest.skip("needs a GPU")
    """)
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(failed=1, skipped=1)


@pytest.mark.parametrize("reason, counts", [
    ("could not import 'ray': No module named 'ray'", True),
    ("sapien is not installed", True),
    ("needs a GPU", False),
    ("no Vulkan render device: sapien is not installed with rendering", False),
    ("reads /proc", False),
])
def test_which_skips_count_as_missing_packages(reason, counts):
    assert skip_is_for_a_missing_package(reason) is counts


def test_pyproject_lists_every_package_folder():
    """A folder with an ``__init__.py`` that pyproject.toml does not list is left out of a
    built wheel (the editable install hides it)."""
    import tomllib

    root = Path(__file__).resolve().parents[1]
    cfg = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(cfg["packages"])
    folders = {name: root / path for name, path in cfg["package-dir"].items()}
    folders.setdefault("rpo", root / "rpo")
    found = set()
    for name, folder in folders.items():
        for init in folder.rglob("__init__.py"):
            rel = init.parent.relative_to(folder).parts
            found.add(".".join((name, *rel)))
    assert found - listed == set()
