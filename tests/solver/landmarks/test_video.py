"""Video streaming: metadata, true (variable-rate) timestamps, rotation tags, image folders, clear errors."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest

from tests.conftest import shared_path
from solver.errors import InputFileError
from solver.landmarks.video import open_video, read_image


def write_mp4(path, n=5, size=(64, 48)):
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, size)
    assert writer.isOpened()
    for i in range(n):
        img = np.zeros((size[1], size[0], 3), np.uint8)
        img[:10, :20] = 255  # bright block top-left, to see where rotation moves it
        img[-1, -1] = i
        writer.write(img)
    writer.release()


def set_rotation_90(path):
    """Patch the track header's display matrix to a 90° rotation (what phones write for portrait)."""
    data = bytearray(path.read_bytes())
    box = data.find(b"tkhd") - 4
    assert box > 0 and data[box + 8] == 0  # version-0 tkhd: matrix at byte 48 of the box
    data[box + 48: box + 84] = struct.pack(">9i", 0, 65536, 0, -65536, 0, 0, 0, 0, 1 << 30)
    path.write_bytes(bytes(data))


@pytest.mark.slow
def test_single_face_metadata_and_frames():
    reader = open_video(shared_path("videos", "single_face.mp4"))
    assert (reader.width, reader.height, reader.fps, reader.frame_count) == (640, 360, 30.0, 72)
    assert reader.rotation == 0 and reader.is_video
    frames = [(f.index, f.time, f.image.shape) for f in reader]
    assert [i for i, _, _ in frames] == list(range(72))
    assert all(s == (360, 640, 3) for _, _, s in frames)
    np.testing.assert_allclose([t for _, t, _ in frames], np.arange(72) / 30.0, atol=1e-6)
    # re-iterable, and limit/step
    assert [f.index for f in reader.frames(limit=3, step=2)] == [0, 2, 4]


@pytest.mark.slow
def test_variable_frame_rate_timestamps_hevc():
    reader = open_video(shared_path("videos", "face_noface.mov"))  # HEVC, 30 fps then 24 fps
    times = np.array([f.time for f in reader])
    assert len(times) == 169 and times[0] == 0.0
    dt = np.diff(times)
    assert (dt > 0).all()
    assert np.median(dt[5:60]) == pytest.approx(1 / 30, abs=1e-3)
    assert np.median(dt[-60:]) == pytest.approx(1 / 24, abs=1e-3)
    # 72 frames at 30 fps then 97 at 24 fps: about 6.36 s, where index/30 would say 5.6 s
    assert times[-1] == pytest.approx(72 / 30 + 96 / 24, abs=0.05)


def test_rotation_tag(tmp_path):
    path = tmp_path / "rot.mp4"
    write_mp4(path)
    set_rotation_90(path)
    upright = open_video(path)
    assert upright.rotation == 90 and upright.rotation_applied
    assert (upright.width, upright.height) == (48, 64)
    img = next(iter(upright)).image
    assert img.shape[:2] == (64, 48)
    raw = open_video(path, auto_rotate=False)
    assert raw.rotation == 90 and not raw.rotation_applied
    img_raw = next(iter(raw)).image
    assert img_raw.shape[:2] == (48, 64)
    # the stored frame rotated by 90° clockwise is the upright one
    np.testing.assert_array_equal(cv2.rotate(img_raw, cv2.ROTATE_90_CLOCKWISE)[..., 0] > 128,
                                  img[..., 0] > 128)


def test_image_folder_natural_order(tmp_path):
    for i in (1, 2, 10):
        img = np.full((20, 30, 3), i, np.uint8)
        cv2.imwrite(str(tmp_path / f"frame{i}.png"), img)
    (tmp_path / "notes.txt").write_text("ignored")
    reader = open_video(tmp_path, fps=25)
    assert (reader.width, reader.height, reader.fps, reader.frame_count, reader.is_video) == (30, 20, 25.0, 3, False)
    frames = list(reader)
    assert [int(f.image[0, 0, 0]) for f in frames] == [1, 2, 10]
    np.testing.assert_allclose([f.time for f in frames], [0, 0.04, 0.08])
    assert open_video(tmp_path).fps == 30.0  # default


def test_single_image_is_one_frame(tmp_path):
    cv2.imwrite(str(tmp_path / "a.jpg"), np.zeros((10, 12, 3), np.uint8))
    frames = list(open_video(tmp_path / "a.jpg"))
    assert len(frames) == 1 and frames[0].image.shape == (10, 12, 3)


def test_errors_name_file_and_reason(tmp_path):
    with pytest.raises(InputFileError, match=r"nope\.mp4: not found"):
        open_video(tmp_path / "nope.mp4")
    (tmp_path / "empty.mp4").write_bytes(b"")
    with pytest.raises(InputFileError, match=r"empty\.mp4: file is empty"):
        open_video(tmp_path / "empty.mp4")
    (tmp_path / "text.mp4").write_text("this is not a video\n" * 50)
    with pytest.raises(InputFileError, match=r"text\.mp4: cannot open as a video"):
        open_video(tmp_path / "text.mp4")
    folder = tmp_path / "folder"
    folder.mkdir()
    with pytest.raises(InputFileError, match="folder holds no images"):
        open_video(folder)
    cv2.imwrite(str(folder / "0001.png"), np.zeros((8, 8, 3), np.uint8))
    (folder / "0002.png").write_bytes(b"broken")
    reader = open_video(folder)
    with pytest.raises(InputFileError, match=r"0002\.png: not a readable image"):
        list(reader)
    with pytest.raises(InputFileError, match="image not found"):
        read_image(tmp_path / "missing.png")
    with pytest.raises(InputFileError, match="fps must be a positive"):
        open_video(folder, fps=-1)
