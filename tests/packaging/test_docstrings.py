"""Docstrings of the solver (issue 15): every module and every public class and function has one,
and the public entry points of each stage document their parameters numpydoc-style, so
``help()`` and the option table (:mod:`solver.options` parses numpydoc) read the same way."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

SOLVER = Path(__file__).resolve().parents[2] / "solver"

#: The objects a user of the library starts from, one or more per stage: each needs a numpydoc
#: ``Parameters`` section (and says what it returns or holds).
ENTRY_POINTS = [
    "solver.session.CaptureSession",
    "solver.take.TakeSource",
    "solver.result.TakeResult",
    "solver.settings.CaptureSettings",
    "solver.rig.Rig",
    "solver.rig.load_rig",
    "solver.geometry.camera.Camera",
    "solver.landmarks.io.read_landmarks",
    "solver.landmarks.detectors.make_source",
    "solver.tracking.kalman.PolyKalman",
    "solver.tracking.tracker.FaceTracker",
    "solver.tracking.pose.solve_pnp",
    "solver.fitting.fit.fit_pose_and_weights",
    "solver.fitting.box_qp.solve_box_qp",
    "solver.prior.kde.KDEPrior",
    "solver.prior.terms.make_prior",
    "solver.actor.calibration.fit_actor_from_landmarks",
    "solver.evaluation.evaluate.evaluate_weights",
    "solver.retarget.livelink.read_livelink_csv",
    "solver.retarget.retargeter.retarget_take",
]


def _public_defs(tree: ast.Module):
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
            yield node


def test_every_module_class_and_function_has_a_docstring():
    missing = []
    for path in sorted(SOLVER.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        rel = path.relative_to(SOLVER.parent)
        if path.name != "__main__.py" and not ast.get_docstring(tree):
            missing.append(f"{rel} (module)")
        missing += [f"{rel}:{node.name}" for node in _public_defs(tree) if not ast.get_docstring(node)]
    assert not missing, "no docstring: " + ", ".join(missing)


@pytest.mark.parametrize("dotted", ENTRY_POINTS)
def test_entry_points_document_their_parameters_numpydoc_style(dotted):
    module, name = dotted.rsplit(".", 1)
    obj = getattr(importlib.import_module(module), name)
    doc = obj.__doc__ or ""
    assert "Parameters\n    ----------" in doc or "Parameters\n----------" in doc, f"{dotted}: no numpydoc Parameters"
