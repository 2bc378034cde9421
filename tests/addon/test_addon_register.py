"""Registering and unregistering the add-on: unregister is safe however often Blender calls it
(issue 17: "Exception in module unregister() … missing bl_rna" at the exit of every headless run)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

bpy = pytest.importorskip("bpy")

from tests.addon.test_addon_helpers import ROOT, addon  # noqa: E402,F401 (addon: autouse fixture)

import facecap_addon  # noqa: E402
from facecap_addon import operators, panels, preferences, properties  # noqa: E402
from facecap_addon.registration import is_registered  # noqa: E402

MODULES = (preferences, properties, operators, panels)


def _every_class():
    return [cls for mod in MODULES for cls in mod.CLASSES]


def test_unregister_twice_then_register_again():
    facecap_addon.unregister()
    assert not any(is_registered(cls) for cls in _every_class())
    assert not hasattr(bpy.types.Scene, "facecap") and not hasattr(bpy.types.Object, "facecap")
    facecap_addon.unregister()                      # Blender's exit after the atexit handler
    facecap_addon.register()
    assert all(is_registered(cls) for cls in _every_class())
    assert hasattr(bpy.types.Scene, "facecap") and hasattr(bpy.ops.facecap, "solve_bake")


def test_unregister_after_classes_were_already_removed():
    """Some classes gone behind the add-on's back (a partial unregister): the rest is removed."""
    bpy.utils.unregister_class(operators.CLASSES[0])
    bpy.utils.unregister_class(panels.CLASSES[-1])
    del bpy.types.Scene.facecap
    facecap_addon.unregister()
    assert not any(is_registered(cls) for cls in _every_class())
    facecap_addon.register()
    assert all(is_registered(cls) for cls in _every_class())


def test_enabled_as_an_add_on_exits_without_a_traceback(tmp_path):
    """Enabled through Blender's add-on system (as the installed extension is), a headless run
    ends without 'Exception in module unregister()' (the atexit handler and Blender's exit both
    unregister)."""
    script = tmp_path / "enable.py"
    script.write_text(textwrap.dedent("""
        import bpy
        import addon_utils
        mod = addon_utils.enable("facecap_addon", default_set=True, handle_error=None)
        print("ENABLED", mod is not None and "facecap_addon" in bpy.context.preferences.addons)
    """))
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update(PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    run = subprocess.run([sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=300)
    out = run.stdout + run.stderr
    assert run.returncode == 0, out
    assert "ENABLED True" in out, out
    assert "Traceback" not in out and "Exception in module" not in out, out
