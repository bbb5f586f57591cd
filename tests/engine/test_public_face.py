"""engine's public face: every public module of engine/ is in ``engine.__all__``, its
docstring's table and reachable as ``engine.<name>`` (imported on first access)."""

from __future__ import annotations

import importlib
import os
import pkgutil
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

import engine

ROOT = Path(__file__).resolve().parents[2]
PUBLIC_MODULES = sorted(
    m.name for m in pkgutil.iter_modules(engine.__path__) if not m.name.startswith("_")
)
"""The public (non-underscore) modules and packages directly under engine/."""


def test_every_public_module_is_in_all_and_the_docstring_table() -> None:
    assert PUBLIC_MODULES, "no public module found under engine/"
    missing = [name for name in PUBLIC_MODULES if name not in engine.__all__]
    assert not missing, f"public modules of engine/ not in engine.__all__: {missing}"
    undocumented = [
        name for name in PUBLIC_MODULES if f":mod:`engine.{name}`" not in (engine.__doc__ or "")
    ]
    assert not undocumented, f"public modules not in engine's docstring table: {undocumented}"
    listed = {name for name in engine.__all__ if isinstance(getattr(engine, name), ModuleType)}
    assert listed == set(PUBLIC_MODULES), "engine.__all__ lists a module that is not public"


@pytest.mark.parametrize("name", PUBLIC_MODULES)
def test_each_public_module_is_an_attribute_of_engine(name: str) -> None:
    module = getattr(engine, name)
    assert module is importlib.import_module(f"engine.{name}")
    assert name in dir(engine)


def test_import_engine_imports_no_submodule_until_asked() -> None:
    """``import engine`` stays cheap: the lazy attribute imports on first access."""
    code = (
        "import sys, engine; "
        f"print(sorted(m for m in {PUBLIC_MODULES!r} if 'engine.' + m in sys.modules)); "
        "engine.control_charts; print('engine.control_charts' in sys.modules)"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, env=env
    )
    assert out.stdout.split("\n")[:2] == ["[]", "True"]
