"""Shared fixtures: paths to the real data in ../shared/data (skipped when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

from solver.paths import shared_data_dir

SHARED = shared_data_dir()


def shared_path(*parts: str) -> Path:
    """A path under ../shared/data, or skip the test with the reason."""
    path = SHARED.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"shared data not present: {path}")
    return path


def has_task_model() -> bool:
    """True when MediaPipe's ``face_landmarker.task`` (its blendshape scores) can be found."""
    from solver.landmarks.mediapipe_source import find_task_model

    try:
        find_task_model()
    except Exception:  # noqa: BLE001 - any reason: no scores
        return False
    return True


@pytest.fixture(scope="session")
def ict_rig():
    """The ICT-FaceKit rig with its 68 landmark vertices (parsed once, then cached)."""
    from solver.rig import load_rig

    folder = shared_path("rigs", "ict_facekit")
    return load_rig(folder, folder / "vertex_indices.json")
