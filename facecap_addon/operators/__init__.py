"""FaceCap operators, one module per stage of the workflow (as the panels): video → rig (and ``actor``:
fit the rig to the performer's face) →
landmarks → camera → prior → solve (and ``drivers``: other rigs follow the control properties;
``evaluate``: error heat maps against ground truth), then ``livelink`` (Live Link Face CSV in and out) and
``retarget`` (a take onto other rigs; mapping JSON and presets). ``common`` holds what they share
(one-line error reports, the step-job runner for long work)."""

from __future__ import annotations

from ..registration import classes_factory
from . import actor, camera, drivers, evaluate, landmarks, livelink, prior, retarget, rig, solve, video
from .prior import PACKED_PRIOR_TEXT, gather_prior_data, packed_prior_path, prior_file  # noqa: F401
from .rig import landmark_description  # noqa: F401
from .solve import make_solve_job  # noqa: F401

CLASSES = (*video.CLASSES, *rig.CLASSES, *actor.CLASSES, *landmarks.CLASSES, *camera.CLASSES, *prior.CLASSES,
           *solve.CLASSES, *drivers.CLASSES, *evaluate.CLASSES, *livelink.CLASSES, *retarget.CLASSES)

register, unregister = classes_factory(CLASSES)
