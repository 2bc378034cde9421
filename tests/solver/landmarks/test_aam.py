"""AAM: recovers perturbed landmarks, guards against divergence, save/load, frame selection, CLI."""

from __future__ import annotations

import numpy as np
import pytest

from solver.landmarks.aam import AAM, procrustes_align, select_training_frames
from solver.cli import main as cli_main
from solver.errors import FacecapError, InputFileError
from solver.evaluation.synth_video import expression_frames, interocular, make_expression_video
from tests.solver.evaluation.test_synth_video import toy_face


@pytest.fixture(scope="module")
def toy_sequence():
    img, pts = toy_face(200, 170, iod=60, seed=1)
    frames = list(expression_frames(img, pts, 60, seed=7, photometric=0.3, noise_sigma=1.0))
    return [f for f, _ in frames], np.array([p for _, p in frames])


@pytest.fixture(scope="module")
def trained(toy_sequence):
    images, truth = toy_sequence
    train = select_training_frames(truth, k=15)
    return AAM(ref_iod=40).fit([images[i] for i in train], truth[train]), train


def _nme(a, b):
    return np.linalg.norm(a - b, axis=-1).mean(-1) / np.linalg.norm(b[..., 45, :] - b[..., 36, :], axis=-1)


def test_refine_recovers_perturbed_landmarks(toy_sequence, trained):
    images, truth = toy_sequence
    aam, train = trained
    rng = np.random.default_rng(0)
    test = [i for i in range(len(images)) if i not in set(train.tolist())][:20]
    before, after = [], []
    for i in test:
        d = interocular(truth[i])
        init = truth[i] + rng.normal(0, 0.03 * d, (68, 2)) + rng.uniform(-0.05, 0.05, 2) * d
        out = aam.refine(images[i], init)
        before.append(_nme(init, truth[i]))
        after.append(_nme(out, truth[i]))
    assert np.mean(after) < 0.5 * np.mean(before), (np.mean(before), np.mean(after))
    assert np.mean(np.array(after) < np.array(before)) > 0.8


def test_refine_falls_back_on_a_blank_image(trained):
    aam, _ = trained
    _, pts = toy_face(200, 170, iod=60, seed=1)
    blank = np.full((170, 200, 3), 128, np.uint8)
    out = aam.refine(blank, pts + 1.0)
    assert aam.last_fit_.fell_back
    np.testing.assert_array_equal(out, pts + 1.0)


def test_refine_rejects_bad_landmarks(trained, toy_sequence):
    aam, _ = trained
    images, truth = toy_sequence
    with pytest.raises(FacecapError, match="68"):
        aam.refine(images[0], truth[0][:10])
    bad = truth[0].copy()
    bad[3] = np.nan
    with pytest.raises(FacecapError):
        aam.refine(images[0], bad)
    far = truth[0] + 10000.0  # face outside the image: the initial landmarks come back unchanged
    np.testing.assert_array_equal(aam.refine(images[0], far), far)


def test_save_load_round_trip(tmp_path, trained, toy_sequence):
    aam, _ = trained
    images, truth = toy_sequence
    path = tmp_path / "aam.npz"
    aam.save(path)
    loaded = AAM.load(path)
    assert loaded.ref_iod == aam.ref_iod and loaded.scales == tuple(aam.scales)
    init = truth[5] + 1.5
    np.testing.assert_allclose(loaded.refine(images[5], init), aam.refine(images[5], init), atol=1e-9)


def test_load_errors(tmp_path):
    with pytest.raises(InputFileError, match="not found"):
        AAM.load(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(InputFileError, match="not a facecap AAM"):
        AAM.load(tmp_path / "other.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(InputFileError):
        AAM.load(tmp_path / "junk.npz")
    with pytest.raises(FacecapError, match="not trained"):
        AAM().refine(np.zeros((10, 10)), np.zeros((68, 2)))


def test_fit_errors(toy_sequence):
    images, truth = toy_sequence
    with pytest.raises(FacecapError, match="at least 3"):
        AAM().fit(images[:2], truth[:2])
    with pytest.raises(FacecapError, match="images but"):
        AAM().fit(images[:4], truth[:5])
    with pytest.raises(FacecapError, match="shape"):
        AAM().fit(images[:4], truth[:4, :10])


def test_shape_model_is_orthonormal_and_pose_free(trained):
    aam, _ = trained
    B = aam.shape_basis_
    np.testing.assert_allclose(B @ B.T, np.eye(len(B)), atol=1e-9)
    lev = aam.levels_[-1]
    np.testing.assert_allclose(lev.basis @ lev.basis.T, np.eye(len(lev.basis)), atol=1e-9)


def test_select_training_frames_picks_diverse_pose_free_shapes():
    _, pts = toy_face()
    rng = np.random.default_rng(1)
    T = 80
    shapes = np.repeat(pts[None], T, axis=0) + rng.normal(0, 0.2, (T, 68, 2))
    # frames 10.. are the neutral under large rotations/scales/shifts: pose alone is not diversity
    for t in range(10, 40):
        a, s = rng.uniform(-0.5, 0.5), rng.uniform(0.5, 2.0)
        R = s * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        shapes[t] = shapes[t] @ R.T + rng.uniform(-50, 50, 2)
    extremes = [5, 23, 47, 66]
    shapes[5, 8, 1] += 25        # jaw open
    shapes[23, 48:60, 0] *= 1.1  # wide mouth (on a posed frame)
    shapes[47, 17:27, 1] -= 12   # brows up
    shapes[66, 36:48, 1] += 4    # eyes shut-ish
    shapes[70] = np.nan          # lost frame
    picked = select_training_frames(shapes, k=5)
    assert len(picked) == 5 and list(picked) == sorted(picked)
    assert set(extremes) <= set(picked.tolist())
    assert 70 not in picked
    # fewer valid frames than k: all valid ones
    assert list(select_training_frames(shapes[68:72], k=15)) == [0, 1, 3]
    with pytest.raises(FacecapError):
        select_training_frames(np.full((3, 68, 2), np.nan))


def test_procrustes_removes_similarity():
    _, pts = toy_face()
    R = 1.7 * np.array([[np.cos(0.4), -np.sin(0.4)], [np.sin(0.4), np.cos(0.4)]])
    aligned, mean = procrustes_align(np.stack([pts, pts @ R.T + 30.0]))
    np.testing.assert_allclose(aligned[0], aligned[1], atol=1e-9)
    assert np.linalg.norm(mean) == pytest.approx(1.0)


# ------------------------------------------------------------------------------------------- CLI

@pytest.fixture(scope="module")
def toy_video(tmp_path_factory):
    folder = tmp_path_factory.mktemp("aamcli")
    img, pts = toy_face(200, 170, iod=60, seed=2)
    make_expression_video(img, pts, folder / "v.mp4", 30, seed=3, landmarks_csv=folder / "l.csv")
    return folder


def test_cli_picks_frames_and_trains(toy_video, tmp_path, capsys):
    out = tmp_path / "m.npz"
    rc = cli_main(["train-aam", "--video", str(toy_video / "v.mp4"), "--landmarks",
                   str(toy_video / "l.csv"), "--n-frames", "6", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "picked 6 diverse frames" in text
    assert AAM.load(out).n_train_ == 6
    rc = cli_main(["train-aam", "--video", str(toy_video / "v.mp4"), "--landmarks",
                   str(toy_video / "l.csv"), "--frames", "0,5,9,29", "--out", str(out)])
    assert rc == 0 and AAM.load(out).n_train_ == 4


@pytest.mark.parametrize("extra, message", [
    (["--frames", "1,x"], "not a frame number"),
    (["--frames", "1,2,500"], "not in"),
    (["--frames", "1,2"], "at least 3"),
    (["--frames", "1,1,2"], "at least 3"),       # a repeated frame counts once
    (["--frames", "5,-2,6"], "cannot be negative"),
    (["--n-frames", "2"], "at least 3"),
])
def test_cli_bad_frames(toy_video, tmp_path, capsys, extra, message):
    rc = cli_main(["train-aam", "--video", str(toy_video / "v.mp4"), "--landmarks",
                   str(toy_video / "l.csv"), "--out", str(tmp_path / "m.npz")] + extra)
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err
    assert not (tmp_path / "m.npz").exists()


def test_cli_bad_files(toy_video, tmp_path, capsys):
    base = ["train-aam", "--landmarks", str(toy_video / "l.csv")]
    assert cli_main(base + ["--video", str(tmp_path / "none.mp4"), "--out", str(tmp_path / "m.npz")]) == 2
    assert "not found" in capsys.readouterr().err
    assert cli_main(base + ["--video", str(toy_video / "v.mp4"), "--out", str(tmp_path / "m.txt")]) == 2
    assert ".npz" in capsys.readouterr().err
    lost = tmp_path / "lost.csv"
    lines = (toy_video / "l.csv").read_text().splitlines()
    header_at = next(i for i, l in enumerate(lines) if l.startswith("frame"))
    row = lines[header_at + 4].split(",")
    lines[header_at + 4] = ",".join(row[:2] + [""] * 136)
    lost.write_text("\n".join(lines) + "\n")
    rc = cli_main(["train-aam", "--video", str(toy_video / "v.mp4"), "--landmarks", str(lost),
                   "--frames", "1,2,3", "--out", str(tmp_path / "m.npz")])
    assert rc == 2 and "no landmarks" in capsys.readouterr().err


@pytest.mark.parametrize("scales, n_iter", [((1.0,), 4), ((0.4, 0.7, 1.0), (2, 2, 2))])
def test_other_scale_settings_refine(toy_sequence, scales, n_iter):
    images, truth = toy_sequence
    aam = AAM(ref_iod=36, scales=scales, n_iter=n_iter).fit(images[:12], truth[:12])
    assert len(aam.levels_) == len(scales)
    init = truth[30] + np.random.default_rng(3).normal(0, 1.5, (68, 2))
    out = aam.refine(images[30], init)
    assert _nme(out, truth[30]) < _nme(init, truth[30])
