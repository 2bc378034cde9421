"""Actor calibration in the capture session (``actor_calibration`` "online" / "take") and the
``fit-actor`` / ``solve --actor-calibration`` commands, on the small synthetic face of
tests/solver/actor/test_actor_video.py: the actor is used, the result says so, bad input is a clear error."""

from __future__ import annotations

import json

import numpy as np
import pytest

from solver.cli import main
from solver.landmarks.io import LandmarkTrack, write_landmarks_csv
from solver.rig import Rig
from solver.session import CaptureSession
from solver.take import TakeSource
from solver.settings import CaptureSettings

from tests.solver.actor.test_actor_video import CAM, PRIOR, face_rig, offset_error, performer, take


def settings(**kw) -> CaptureSettings:
    return CaptureSettings(jaw_mode="fixed", **kw)


@pytest.fixture(scope="module")
def case():
    rig = face_rig()
    perf, off = performer(rig, mean_cm=0.4)
    pts, t, W = take(perf, n=120)
    return rig, perf, off, pts, t


def solve(rig, pts, t, **kw):
    return CaptureSession(rig, CAM, PRIOR, settings(**kw)).run(TakeSource.from_arrays(pts, t))


def test_off_solves_with_the_rig_and_has_no_actor(case):
    rig, _, _, pts, t = case
    result = solve(rig, pts, t)
    assert result.actor_rig is None and result.actor_report is None


@pytest.mark.parametrize("mode", ["online", "take"])
def test_actor_calibration_fits_the_performer_and_solves_with_it(case, mode):
    rig, perf, off, pts, t = case
    generic = solve(rig, pts, t)
    result = solve(rig, pts, t, actor_calibration=mode, actor_seconds=2.0)
    assert isinstance(result.actor_rig, Rig) and result.actor_report is not None
    assert offset_error(result.actor_report, off, rig) < 0.5 * 0.4     # most of the 4 mm offset found
    # every frame (the first seconds included, solved again) fits better than with the rig's face
    assert result.n_frames == generic.n_frames == len(pts)
    assert np.nanmean(result.reprojection_error_px) < 0.7 * np.nanmean(generic.reprojection_error_px)
    assert np.nanmean(result.reprojection_error_px[:60]) < np.nanmean(generic.reprojection_error_px[:60])
    assert not result.warnings


@pytest.mark.parametrize("mode", ["online", "take"])
def test_too_short_a_take_is_solved_with_the_rig_and_says_why(mode):
    rig = face_rig()
    pts, t, _ = take(rig, n=20)
    result = solve(rig, pts, t, actor_calibration=mode)
    assert result.actor_rig is None and result.n_frames == 20 and not result.lost.any()
    assert any("actor calibration skipped" in w and "30" in w for w in result.warnings), result.warnings


def test_bad_actor_settings_are_clear_errors():
    from solver.errors import FacecapError

    with pytest.raises(FacecapError, match="actor calibration must be one of"):
        CaptureSettings(actor_calibration="sometimes")
    with pytest.raises(FacecapError, match="actor seconds must be a positive"):
        CaptureSettings(actor_seconds=0)


# ---------------------------------------------------------------- the commands
@pytest.fixture(scope="module")
def files(case, tmp_path_factory):
    rig, _, _, pts, t = case
    d = tmp_path_factory.mktemp("actor")
    rig.save(d / "rig.npz")
    (d / "cam.json").write_text(json.dumps(dict(fx=CAM.fx, fy=CAM.fy, cx=CAM.cx, cy=CAM.cy, width=640,
                                                height=480)))
    write_landmarks_csv(d / "take.csv", LandmarkTrack(np.arange(len(pts)), t, pts, 640, 480))
    write_landmarks_csv(d / "short.csv", LandmarkTrack(np.arange(20), t[:20], pts[:20], 640, 480))
    return d


def fit_actor(d, *extra):
    return main(["fit-actor", "--rig", str(d / "rig.npz"), "--camera", str(d / "cam.json"),
                 "--jaw-mode", "fixed", *extra])


def test_fit_actor_writes_an_obj_set_all_at_once(files, tmp_path, capsys):
    """``--out DIR/``: the whole OBJ set appears together (staged, then renamed), and reads back."""
    from solver.rig import load_rig

    d = files
    assert fit_actor(d, "--landmarks", str(d / "take.csv"), "--no-prior", "--neutral-frames", "0",
                     "--out", str(tmp_path / "set") + "/") == 0
    back = load_rig(tmp_path / "set", use_cache=False)
    assert back.names == load_rig(d / "rig.npz").names
    assert not list(tmp_path.rglob(".facecap-stage.*"))


def test_fit_actor_from_landmarks_writes_a_rig_that_solve_reads(files, case, capsys):
    rig, perf, off, _, _ = case
    d = files
    assert fit_actor(d, "--landmarks", str(d / "take.csv"), "--no-prior", "--neutral-frames", "0",
                     "--out", str(d / "actor.npz")) == 0
    out = capsys.readouterr().out
    assert "actor:" in out and "wrote" in out
    actor = Rig.load(d / "actor.npz")
    assert actor.names == rig.names and np.array_equal(actor.landmark_vertices, rig.landmark_vertices)
    lm = rig.landmark_vertices
    moved = np.linalg.norm(actor.neutral[lm] - rig.neutral[lm], axis=1).mean()
    assert moved > 0.2, "the actor's neutral moved toward the performer's (4 mm at the landmarks)"
    # the actor rig is a rig like any other: solve needs no --landmark-vertices
    assert main(["solve", "--rig", str(d / "actor.npz"), "--camera", str(d / "cam.json"),
                 "--landmarks", str(d / "take.csv"), "--prior-method", "ridge", "--jaw-mode", "fixed",
                 "--out", str(d / "w.csv")]) == 0


def test_fit_actor_as_other_tools_call_it_needs_no_prior_flag(files, capsys):
    """The stable call (issue 7's CLI) has no prior flag: the bundled default prior is used, and said."""
    d = files
    assert main(["fit-actor", "--rig", str(d / "rig.npz"), "--landmarks", str(d / "take.csv"),
                 "--camera", str(d / "cam.json"), "--neutral-frames", "0,12,40", "--jaw-mode", "fixed",
                 "--out", str(d / "stable.npz")]) == 0
    assert "fit-actor: prior: facecap default (Live Link Face ROM takes, MIT)" in capsys.readouterr().out
    assert Rig.load(d / "stable.npz").n_shapes == Rig.load(d / "rig.npz").n_shapes


def test_solve_with_actor_calibration_from_the_command_line(files, capsys):
    d = files
    assert main(["solve", "--rig", str(d / "rig.npz"), "--camera", str(d / "cam.json"),
                 "--landmarks", str(d / "take.csv"), "--prior-method", "ridge", "--jaw-mode", "fixed",
                 "--actor-calibration", "online", "--actor-seconds", "2", "--out", str(d / "w2.csv"),
                 "--actor-out", str(d / "learnt.npz")]) == 0
    assert "actor:" in capsys.readouterr().out
    assert Rig.load(d / "learnt.npz").names == Rig.load(d / "rig.npz").names


@pytest.mark.parametrize("extra, message", [
    (["--landmarks", "short.csv", "--no-prior"], "at least 30 frames"),
    (["--landmarks", "take.csv", "--no-prior", "--neutral-frames", "500"], "outside the take"),
    (["--landmarks", "take.csv", "--no-prior", "--scan-units", "mm"], "go with --scan"),
    (["--scan", "take.csv"], "needs --scan-landmarks"),
    (["--landmarks", "missing.csv", "--no-prior"], "missing.csv"),
])
def test_fit_actor_bad_input_is_one_clear_line(files, capsys, extra, message):
    d = files
    extra = [str(d / e) if e.endswith(".csv") else e for e in extra]
    assert fit_actor(d, *extra, "--out", str(d / "bad.npz")) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err, err
    assert not (d / "bad.npz").exists()


def test_closing_the_steps_during_the_actor_fit_cancels_it(case, monkeypatch):
    """Cancel (the generator closed while the whole-take fit runs in its worker) stops the fit."""
    import threading

    import solver.actor.calibration as actor_video
    from solver.progress import Cancelled

    outcome = []
    real_fit = actor_video.fit_actor_from_landmarks

    def spy(*args, **kwargs):
        try:
            out = real_fit(*args, **kwargs)
        except Cancelled:
            outcome.append("cancelled")
            raise
        outcome.append("finished")
        return out

    monkeypatch.setattr(actor_video, "fit_actor_from_landmarks", spy)
    rig, _, _, pts, t = case
    gen = CaptureSession(rig, CAM, PRIOR, settings(actor_calibration="take")).steps(TakeSource.from_arrays(pts, t))
    for p in gen:
        if p.message.startswith("round"):      # the fit's own progress: it is running
            break
    gen.close()
    for th in threading.enumerate():
        if th.name.startswith("facecap: calibrating"):
            th.join(60)
    assert outcome == ["cancelled"]
