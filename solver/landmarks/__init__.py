"""Stage 1, video frames → 68 iBUG points: frame reading (:mod:`.video`), the landmark-source
interface (:mod:`.source`) with its MediaPipe (:mod:`.mediapipe_source`, the default) and dlib
(:mod:`.dlib_source`) sources behind :func:`.detectors.make_source`, the performer AAM (:mod:`.aam`,
:mod:`.aam_shapes`), per-frame screening (:mod:`.screening`) and the landmark file formats (:mod:`.io`).
"""
