"""Checks across inputs, in one place: does this landmark track belong to this video, this camera to
these images, this rig to a solve? Each reader checks its own file when it loads it (encoding,
regular file and size in :mod:`solver.fileio`; numbers, ranges and shapes in the reader:
:func:`solver.geometry.camera.check_camera`, :func:`solver.rig.check_landmark_vertices`,
``Rig.load``, ``KDEPrior.load``, ``AAM.load``, ``read_livelink_csv``, ``read_markers_csv``);
what needs two inputs at once is here, called by the session, the commands and the batch.

Every failure is an :class:`~solver.errors.InputFileError` saying what does not match and how to
fix it.
"""

from __future__ import annotations

import numpy as np

from .errors import FacecapError, InputFileError

#: Camera and image whose aspect ratios differ by more than this are not the same picture.
ASPECT_TOLERANCE = 0.01
#: A landmark file may run past a video's announced frame count by this fraction (containers
#: estimate the count) plus two frames before it is called another video's.
FRAME_COUNT_SLACK = 0.02
#: Average frame rates of a track and a video may differ by this fraction.
FPS_TOLERANCE = 0.05


def check_track_for_video(track, width: int, height: int, frame_count: int, fps: float | None,
                          exact_count: bool, landmarks_label, video_label) -> None:
    """A landmark track read from a file belongs to the video it is applied to: the same image
    size (when the file records one; else its points must lie on the video's image), no frame
    beyond the video's end, the same average frame rate (``fps`` None: not checked, e.g. for an
    image folder, whose rate is only a setting)."""
    fix = f"use the landmark file made from {video_label} ('python -m solver landmarks --video …')"
    size = track.image_size
    if size is not None and size != (int(width), int(height)):
        raise InputFileError(f"{landmarks_label} is for {size[0]}x{size[1]} images but {video_label} is "
                             f"{width}x{height}: landmarks and video do not match; {fix}")
    if len(track):
        last = int(track.frames.max())
        limit = frame_count - 1 if exact_count else frame_count * (1 + FRAME_COUNT_SLACK) + 2
        if frame_count > 0 and last > limit:
            raise InputFileError(f"{landmarks_label} has frames up to {last} but {video_label} has "
                                 f"{'' if exact_count else 'about '}{frame_count}; {fix}")
    if size is None:
        ok = ~track.lost
        pts = track.points[ok]
        if pts.size:
            outside = ((pts[..., 0] < -0.5 * width) | (pts[..., 0] > 1.5 * width)
                       | (pts[..., 1] < -0.5 * height) | (pts[..., 1] > 1.5 * height)).mean(axis=1) > 0.5
            if outside.mean() > 0.5:
                raise InputFileError(f"{landmarks_label}: most frames' landmarks lie outside the {width}x{height} "
                                     f"image of {video_label}; {fix}")
    # The average rate over the take (frames per second of time stamps), not the median step: a
    # variable-rate phone video's container gives its average (face_noface.mov: 26.4 fps from
    # steps of 1/30 and 1/24 s), and the frames of its own landmark file average the same.
    span = float(track.times[-1] - track.times[0]) if len(track) > 1 else 0.0
    if fps and span > 0:
        track_fps = float(track.frames[-1] - track.frames[0]) / span
        if abs(track_fps - fps) > FPS_TOLERANCE * fps:
            raise InputFileError(f"{landmarks_label} runs at {track_fps:.3f} frames/s but {video_label} at "
                                 f"{fps:.3f}; {fix}")


def check_camera_for_image(camera, image_size, source="camera"):
    """``camera`` for images of ``image_size`` (width, height): itself when the size matches,
    rescaled when only the resolution differs (a camera calibrated at 1920x1080 used on a 640x360
    take), an :class:`InputFileError` when the aspect ratio differs.

    A different aspect ratio is an error, not a warning: the take's images are then cropped or
    stretched relative to the calibration images, and neither the crop's offset nor the
    anamorphic factor can be read from the two sizes — any rescale would put the principal point
    and the focal ratio somewhere wrong, and the solve would silently turn that into wrong head
    depth and expression. Calibrating at the take's size, or leaving the camera out (a guess from
    the image size), is the honest fix.

    >>> from solver.geometry.camera import Camera
    >>> check_camera_for_image(Camera(1500, 1500, 959.5, 539.5, 1920, 1080), (640, 360)).fx
    500.0
    """
    if image_size is None:
        return camera
    w, h = int(image_size[0]), int(image_size[1])
    if (camera.width, camera.height) == (w, h) or not camera.width or not camera.height:
        return camera
    a_cam, a_img = camera.width / camera.height, w / h
    if abs(a_cam / a_img - 1.0) > ASPECT_TOLERANCE:
        raise InputFileError(f"{source}: calibrated for {camera.width}x{camera.height} images (aspect "
                             f"{a_cam:.3f}) but the take is {w}x{h} (aspect {a_img:.3f}): a cropped or "
                             "stretched image cannot reuse these intrinsics; calibrate at the take's size "
                             "('python -m solver calibrate') or leave the camera out to use a guess")
    return camera.scaled_to(w, h)


def check_rig_for_solving(rig, source="rig") -> None:
    """A rig a solve can use: 68 landmark vertices whose neutral positions span a plane or more
    (PnP needs them; a degenerate set gives OpenCV errors) and that some shape moves, finite
    vertices."""
    if rig.n_shapes == 0:
        raise InputFileError(f"{source}: the rig has no shapes (blendshapes) to solve")
    if rig.landmark_vertices is None:
        raise FacecapError(f"{source}: the rig has no landmark vertices; pass --landmark-vertices FILE "
                           "(a JSON list of 68 vertex indices in iBUG order)")
    if not (np.isfinite(rig.neutral).all() and np.isfinite(rig.deltas).all()):
        raise InputFileError(f"{source}: the rig's vertices contain NaN or infinite values")
    P = rig.neutral[rig.landmark_vertices].astype(np.float64)
    sv = np.linalg.svd(P - P.mean(0), compute_uv=False)
    if not sv[0] > 0 or sv[1] < 1e-3 * sv[0]:
        raise InputFileError(f"{source}: the 68 landmark vertices lie on one point or one line of the "
                             "rig; check the landmark-vertex indices (iBUG order on the face)")
    moves = np.abs(rig.deltas[:, rig.landmark_vertices]).max()
    if not moves > 1e-6 * np.ptp(P, axis=0).max():   # every weight would come out 0 (or the prior's)
        raise InputFileError(f"{source}: none of the rig's {rig.n_shapes} shapes moves any of its 68 landmark "
                             "vertices, so no expression can be seen; check that the expressions differ "
                             "from the neutral and the landmark-vertex indices (iBUG order on the face)")
