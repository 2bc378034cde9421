"""Landmark detection into the Movie Clip, AAM training from the tracks, re-detection with it,
and a solve from the tracks — on a short synthetic face video (a public-domain portrait warped
through expressions), headless bpy."""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")
pytest.importorskip("skimage")
pytest.importorskip("dlib")

from tests.addon.test_addon_helpers import addon, SHAPES  # noqa: E402,F401 (addon: autouse fixture)
from tests.conftest import has_task_model  # noqa: E402

from facecap_addon import keyframes, rig_io, scene_io  # noqa: E402

N = 6


def _rig_from_points(points):
    """A 68-vertex rig shaped like the given 2D landmarks (cm, +y up, a rounded face depth)."""
    from solver.rig import Rig

    c = points - points.mean(0)
    scale = 6.3 / np.linalg.norm(points[36:42].mean(0) - points[42:48].mean(0))
    x, y = c[:, 0] * scale, -c[:, 1] * scale
    z = 4.0 * np.sqrt(np.clip(1 - (x / 9) ** 2 - (y / 12) ** 2, 0, 1))
    neutral = np.c_[x, y, z]
    rng = np.random.default_rng(0)
    deltas = rng.normal(size=(len(SHAPES), 68, 3)) * 0.3
    return Rig(neutral, deltas, SHAPES, np.arange(68))


@pytest.fixture(scope="module")
def face_video(tmp_path_factory):
    import cv2
    import skimage.data

    from solver.landmarks.detectors import landmarks_from_image
    from solver.evaluation.synth_video import frame_face, make_expression_video

    photo = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR)
    pts = landmarks_from_image(photo, "dlib")
    assert pts is not None
    img, lm = frame_face(photo, pts, size=(320, 240))
    path = tmp_path_factory.mktemp("detect") / "astronaut.mp4"
    truth, times = make_expression_video(img, lm, path, n_frames=N, seed=0)
    return path, truth, times


@pytest.mark.slow
def test_detect_train_aam_redetect_solve(face_video, tmp_path):
    path, truth, times = face_video
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    assert bpy.ops.facecap.load_video(filepath=str(path), set_frame_rate=True,
                                      set_frame_range=True) == {"FINISHED"}
    clip = scene.facecap.clip
    assert scene.frame_end == scene.frame_start + N - 1
    scene.facecap.detector = "dlib"
    assert bpy.ops.facecap.detect_landmarks() == {"FINISHED"}
    frames, pts = scene_io.read_landmark_tracks(clip, N)
    assert len(scene_io.landmark_tracks(clip)) == 68
    err = np.linalg.norm(pts - truth, axis=2)
    assert np.nanmedian(err) < 4.0, np.nanmedian(err)
    np.testing.assert_allclose(list(clip["facecap_times"]), times, atol=1e-6)
    if has_task_model():    # MediaPipe's blendshape scores of every tracked frame, kept for the solve
        found = ~np.isnan(pts).any(axis=(1, 2))
        assert sorted(scene_io.network_scores(clip).by_frame) == np.flatnonzero(found).tolist()

    # the user corrects a marker with Blender's tools; the AAM trains on the corrected tracks
    track = scene_io.landmark_tracks(clip)[30]
    x, y = truth[2, 30]
    track.markers.find_frame(3).co = ((x + 0.5) / clip.size[0], 1 - (y + 0.5) / clip.size[1])
    _, corrected = scene_io.read_landmark_tracks(clip, N)
    assert np.linalg.norm(corrected[2, 30] - truth[2, 30]) < 1e-3
    scene.facecap.aam_frames = 4
    scene.facecap.aam_path = str(tmp_path / "aam.npz")
    scene.facecap.aam_frame_list = "1, 3-4, 99"                          # frame 99 does not exist
    with pytest.raises(RuntimeError, match=r"\[99\]"):
        bpy.ops.facecap.train_aam()
    scene.facecap.aam_frame_list = "1, 3-4, 6"                           # the user's choice
    assert bpy.ops.facecap.train_aam() == {"FINISHED"}
    scene.facecap.aam_frame_list = ""                                    # automatic choice
    assert bpy.ops.facecap.train_aam() == {"FINISHED"}
    assert (tmp_path / "aam.npz").exists()
    assert bpy.ops.facecap.detect_landmarks(use_aam=True) == {"FINISHED"}
    _, refined = scene_io.read_landmark_tracks(clip, N)
    assert np.nanmedian(np.linalg.norm(refined - truth, axis=2)) < 4.0

    # solve from the tracks onto a rig generated from the face's own first-frame layout
    obj = rig_io.object_from_rig(_rig_from_points(truth[0]), "Face")
    scene.facecap.rig_object = obj
    assert bpy.ops.facecap.solve_bake() == {"FINISHED"}
    curves = keyframes.read_shape_key_curves(obj.data.shape_keys.animation_data.action)
    fr, _ = curves["jawOpen"]
    np.testing.assert_allclose(fr, keyframes.scene_frames(scene, times), atol=1e-4)
