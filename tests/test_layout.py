"""The package's tree shows its layers, and the paths of the flat layout keep working (an import alias:
the old name is the moved module itself, so code, pickles and `python -m` written against it work)."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

import quadplan

LAYERS = {"worlds", "flight", "planners", "perception", "kernels", "sweeps", "outputs", "common"}


def test_the_top_of_the_package_is_its_layers_and_the_two_entry_points():
    top = {p.name for p in Path(quadplan.__file__).parent.iterdir()
           if not p.name.startswith(("__pycache__", ".")) and not p.name.endswith(".so")}
    assert top == LAYERS | {"__init__.py", "__main__.py", "cli.py", "env.py"}


@pytest.mark.parametrize("old", sorted(quadplan._MOVED))
def test_an_old_module_path_is_the_moved_module(old):
    if old == "_fastctl" and importlib.util.find_spec(f"quadplan.{quadplan._MOVED[old]}._fastctl") is None:
        pytest.skip("the compiled segment was not built")      # tests/test_fastctl.py says so
    moved = importlib.import_module(f"quadplan.{quadplan._MOVED[old]}.{old}")
    assert importlib.import_module(f"quadplan.{old}") is moved
    assert getattr(importlib.import_module("quadplan"), old) is moved


def test_python_dash_m_on_an_old_path_runs_the_moved_module(tmp_path):
    p = subprocess.run([sys.executable, "-m", "quadplan.report", str(tmp_path)], capture_output=True, text=True,
                       timeout=120, env=dict(os.environ, MUJOCO_GL="disable"))
    assert p.returncode == 2 and "no episodes.jsonl here" in p.stderr


def test_every_package_of_the_source_tree_is_in_the_wheel():
    """pyproject lists the packages explicitly: a new folder left out installs without it (the wheel then
    fails at import, as the perception layer once did)."""
    import tomllib

    root = Path(quadplan.__file__).parent
    listed = set(tomllib.loads((root.parent / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(("quadplan", *p.parent.relative_to(root).parts)) for p in root.rglob("__init__.py")}
    assert found - listed == set()
