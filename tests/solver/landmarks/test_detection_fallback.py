"""Detection that does not give up: MediaPipe on a crop around a dlib face box when MediaPipe alone
finds no face (a small face in a large frame), mapped back to the frame; the error never suggests
the detector that just failed."""

from __future__ import annotations

import numpy as np
import pytest

from solver.landmarks.fallback import FaceBoxFallback

cv2 = pytest.importorskip("cv2")


@pytest.fixture(scope="module")
def small_face():
    """The astronaut photo (public domain, scikit-image) pasted on a 1280×960 grey canvas, contrast
    lowered: a ~90 px face MediaPipe's short-range detector does not find on the whole frame."""
    data = pytest.importorskip("skimage.data")
    img = cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR)
    canvas = np.full((960, 1280, 3), 128, np.uint8)
    canvas[50:562, 60:572] = img
    flat = ((canvas.astype(float) - 128) * 0.5 + 128).clip(0, 255).astype(np.uint8)
    big = cv2.resize(img, None, fx=1.0, fy=1.0)
    return flat, big


def _mediapipe(**kw):
    pytest.importorskip("mediapipe")
    pytest.importorskip("dlib")
    from solver.landmarks.detectors import MediaPipeSource

    return MediaPipeSource(static=True, **kw)


def test_mediapipe_alone_fails_and_the_fallback_finds_the_face(small_face):
    flat, big = small_face
    plain = _mediapipe(fallback=False)
    try:
        assert plain.process(flat) is None                   # the case the fallback exists for
        reference = plain.process(big)                       # the same face, large: found directly
    finally:
        plain.close()
    assert reference is not None
    src = _mediapipe()
    try:
        pts = src.process(flat)
    finally:
        src.close()
    assert pts is not None and pts.shape == (68, 2)
    # mapped back to the frame: where the face is on the canvas (offset 60, 50 and contrast aside)
    iod = np.linalg.norm(reference[36] - reference[45])
    err = np.linalg.norm(pts - (reference + [60, 50]), axis=1).mean() / iod
    assert err < 0.05, err


def test_a_face_the_fallback_found_is_scored_on_its_crop(small_face):
    """The blendshape scores of a face only the fallback finds come from the crop it was found on
    (the whole-frame scorer misses that face as MediaPipe's landmarks did), and agree with the
    scores of the same face shown large."""
    from tests.conftest import has_task_model

    if not has_task_model():
        pytest.skip("MediaPipe's face_landmarker.task (the blendshape scores' model) is not installed")
    flat, big = small_face
    src = _mediapipe()
    try:
        assert src.process(flat) is not None and src.stats().get("fallback") == 1
        found = src.scores(flat)
        assert src.process(big) is not None and src.stats().get("fallback") == 1   # found directly
        reference = src.scores(big)
    finally:
        src.close()
    assert found is not None, src.scores_error_
    assert found[0] == reference[0]
    assert np.corrcoef(found[1], reference[1])[0, 1] > 0.8


class _StubMesh:
    """A mesh that sees a face only on small images (crops), like MediaPipe on a small face."""

    last_scores_: list = []    # the legacy Face Mesh's: no blendshape output

    def __init__(self):
        self.calls = []

    def detect(self, rgb):
        self.calls.append(rgb.shape)
        if max(rgb.shape[:2]) > 500:
            return []
        return [np.tile([[0.5, 0.5]], (478, 1))]

    def close(self):
        pass


def test_fallback_crop_maps_points_back_with_a_stubbed_mesh(monkeypatch):
    fb = FaceBoxFallback(use_cnn=False)
    fb._mesh = _StubMesh()
    monkeypatch.setattr(fb, "boxes", lambda gray, index=0, static=False: np.array([[300.0, 200.0, 350.0, 250.0]]))
    image = np.zeros((960, 1280, 3), np.uint8)
    pts = fb.find(image)
    assert pts is not None
    # the stub's centre point (0.5, 0.5 of the crop) is the centre of the crop around the box
    x0, y0, x1, y1 = fb.crop_box(np.array([300.0, 200.0, 350.0, 250.0]), image.shape)
    np.testing.assert_allclose(pts[0], [(x0 + x1) / 2 - 0.5, (y0 + y1) / 2 - 0.5], atol=0.6)
    assert max(fb._mesh.calls[0][:2]) >= 320                  # the small crop was upscaled first


def test_no_face_error_suggests_the_other_detector(tmp_path, capsys):
    pytest.importorskip("mediapipe")
    from solver.cli import main

    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((240, 320, 3), 90, np.uint8))
    assert main(["landmarks", "--image", str(blank), "--out", str(tmp_path / "p.pts")]) == 2
    err = capsys.readouterr().err
    assert "no face found" in err and "--detector dlib" in err and "--detector mediapipe" not in err
