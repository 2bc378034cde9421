"""Every knob of a capture, in two plain dataclasses.

* :class:`TrackerSettings` — the per-frame tracker's knobs (:class:`solver.tracking.tracker.FaceTracker`).
* :class:`CaptureSettings` — a whole take (:class:`solver.session.CaptureSession`): the tracker's
  knobs plus the landmark source and the prior term.

The command line (``solve``, the batch) and the Blender panels expose these fields through one
table, :data:`solver.options.OPTIONS`, so a field added here appears everywhere at once.

>>> s = CaptureSettings(prior_method="ridge", prior_lambda=20.0)
>>> s.jaw_mode, s.landmark_measurement_noise
('fixed', 1.5)
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

from .errors import FacecapError

JAW_MODES = ("fixed", "downweight", "contour")
DETECTORS = ("mediapipe", "dlib")
PRIOR_METHODS = ("facecap", "paper", "neglog", "gaussian", "ridge")
ACTOR_CALIBRATIONS = ("off", "online", "take")
SMOOTHINGS = ("fixed-interval", "causal")
NEUTRAL_CALIBRATIONS = ("auto", "off")


@dataclass
class TrackerSettings:
    """Knobs of :class:`solver.tracking.tracker.FaceTracker` (plain values; the defaults are the tuned ones).

    Figures quoted below come from the closed-loop benchmark (``python -m solver bench``: ICT rig,
    alex_rom_4, σ = 1–4 px noise + 2 % outliers) unless another benchmark is named.

    Parameters
    ----------
    fps : float, default 30.0
        Nominal frame rate: the Kalman filters' time step when a frame has no time stamp, and their
        initial derivative spread. A capture session sets it from the take.
    smooth_landmarks : bool, default True
        Kalman-filter the 68 landmarks (constant acceleration) before PnP and the fit. The paper's
        landmark filter; dlib's raw jitter (~2.5 px) drops to ~1.1 px (findings.md).
    landmark_process_noise : float, default 5e4
        Spectral density of the landmark filter's acceleration noise (px²/s⁵): larger follows fast
        expressions closer, smaller smooths more.
    landmark_measurement_noise : float, default 1.5
        Standard deviation of a detected landmark coordinate (px) assumed by the landmark filter.
    adaptive_landmark_noise : bool, default False
        Let the landmark filter's measurement noise follow the noise estimated from the fit
        residuals. Closed loop: −6 % 3D error at σ = 4 px but +1 % at σ = 1–2 px, hence off.
    noise_adapt_rate : float, default 0.05
        Rate of that estimate's exponential average (per frame).
    noise_min_px : float, default 0.5
        Lower clip of the adapted measurement noise (px).
    noise_max_px : float, default 8.0
        Upper clip of the adapted measurement noise (px).
    smooth_pose : bool, default True
        Kalman-filter the head pose (translation, quaternion), as the paper does.
    translation_process_noise : float, default 5e3
        Pose filter: translation acceleration noise (rig units²/s⁵; cm for ICT).
    translation_measurement_noise : float, default 0.5
        Pose filter: standard deviation of a measured translation (rig units).
    rotation_process_noise : float, default 2.0
        Pose filter: quaternion acceleration noise (1/s⁵).
    rotation_measurement_noise : float, default 0.01
        Pose filter: standard deviation of a measured quaternion component.
    pnp_ransac : bool, default False
        RANSAC PnP on every frame, not only on acquisition and when tracking slips. Costs speed and
        did not lower the 3D error.
    warm_pnp : bool, default False
        A warm-started LM PnP on tracked frames before the joint refinement; the refinement does
        that step itself (same accuracy, ~25 % faster without).
    ransac_threshold_px : float, default 6.0
        RANSAC PnP inlier threshold (px).
    ransac_iterations : int, default 100
        RANSAC PnP iterations.
    reject_outliers : bool, default False
        Give landmarks RANSAC calls outliers zero weight in the fits. Off: against the previous
        frame's shape fast expressions look like outliers too, and it did not lower the 3D error
        (σ = 2 px, 2 % outliers of 10 px).
    min_inlier_fraction : float, default 0.75
        Outlier rejection acts only when at least this fraction of landmarks are inliers.
    joint_refine : bool, default True
        Refine pose and weights together by Gauss–Newton after PnP: removes the one-frame lag of a
        PnP against the previous frame's shape.
    refit_after_smoothing : bool, default False
        Refit the weights to the Kalman-smoothed pose (a second fit; no lower 3D error).
    fit_iterations : int, default 6
        Cap on Gauss–Newton iterations per fit.
    fit_tol : float, default 1e-4
        The fit stops when its next step would change no weight by more than this (the weights
        then change smoothly with the landmarks). See ``solver.fitting.fit._gauss_newton``.
    damping : float, default 1e-6
        Levenberg damping added to the Gauss–Newton normal matrix.
    prior_scale : float, default 1.0
        Multiplies the prior term's energy: a λ knob for any prior (0 = no prior influence).
    first_frame_passes : int, default 3
        PnP → fit alternations on the first frame after a (re)start (a better shape gives a better pose).
    jaw_mode : {"fixed", "downweight", "contour"}, default "fixed"
        Jaw-line landmarks 0–16 on fixed vertices, down-weighted, or following the face's
        silhouette. On fixed vertices ("fixed", right for synthetic landmarks projected
        from fixed vertices), with weight ``jaw_weight`` and left out of PnP ("downweight"), or moved
        each frame to the silhouette vertex of their strip ("contour", as eos does; best on real
        video: on single_face.mp4 the solved silhouette came 27 % closer to dlib's jaw line,
        ``benchmarks/bench_jawline.py``; yet its weights follow the head's turns, see
        :class:`CaptureSettings`).
    jaw_weight : float, default 1.0
        Weight of the jaw landmarks in the fits in "downweight" and "contour" modes.
    contour_passes : int, default 1
        "contour" mode: re-pick the silhouette and refit this many times per frame.
    max_lost_frames : int, default 10
        After this many consecutive lost frames the tracker forgets the face and starts afresh.
    recover_threshold_px : float, default 12.0
        A tracked frame whose mean reprojection error exceeds this (px) is solved again from a
        RANSAC PnP and the better solution kept (tracking slipped).
    temporal_term : bool, default True
        Let the prior's temporal term (if it has one) tie each frame to the previous frame's
        weights. The capture session turns it off with fixed-interval smoothing, whose two-sided
        smoothing of the landmarks replaces this causal (lagging) one.
    lid_weight : float, default 1000.0
        Weight (px² per unit of weight²) of the lids' own blink measurement in the fit once the
        rest is calibrated: each eye's opening (eye aspect ratio) against the performer's rest
        gives how far it is shut. ``benchmarks/bench_real.py`` blink peaks (MediaPipe / dlib):
        0 → 0.22 / 0.18, 100 → 0.52, 400 → 0.70 / 0.46, 1000 → 0.77 / 0.51 of the truth, every
        other score unchanged; ``single_face.mp4``'s shut eyes 0.36 → 0.70, its smiling open eyes
        0.18. 0 turns it off.
    network_weight : float, default 200.0
        Weight (px² per unit of weight²) of MediaPipe's own blendshape scores in the fit once the
        rest is calibrated, for the shapes 68 points barely see: puffed cheeks, rolled, pressed or
        shrugged lips, a jaw pushed forward. See :mod:`solver.tracking.network`. 0 turns it off,
        and the scores are then not asked for (no second network pass on mediapipe 0.10.21).
        A one-off sweep on ``benchmarks/bench_real.py``'s MediaPipe tracks (with mouthPucker in the
        set and the term in the rest trials then): 3D error 0.105 cm without, 0.098 / 0.097 /
        0.095 / 0.094 at 100 / 200 / 500 / 1000; but at 1000 the real videos' never-puckered
        segments follow the network's misreading (mouthPucker 0.23 / 0.25 against the hand labels'
        0.2), at 200 they read 0.13 / 0.15.
    """

    fps: float = 30.0
    smooth_landmarks: bool = True
    landmark_process_noise: float = 5e4
    landmark_measurement_noise: float = 1.5
    adaptive_landmark_noise: bool = False
    noise_adapt_rate: float = 0.05
    noise_min_px: float = 0.5
    noise_max_px: float = 8.0
    smooth_pose: bool = True
    translation_process_noise: float = 5e3
    translation_measurement_noise: float = 0.5
    rotation_process_noise: float = 2.0
    rotation_measurement_noise: float = 0.01
    pnp_ransac: bool = False
    warm_pnp: bool = False
    ransac_threshold_px: float = 6.0
    ransac_iterations: int = 100
    reject_outliers: bool = False
    min_inlier_fraction: float = 0.75
    joint_refine: bool = True
    refit_after_smoothing: bool = False
    fit_iterations: int = 6
    fit_tol: float = 1e-4
    damping: float = 1e-6
    prior_scale: float = 1.0
    first_frame_passes: int = 3
    jaw_mode: str = "fixed"
    jaw_weight: float = 1.0
    contour_passes: int = 1
    max_lost_frames: int = 10
    recover_threshold_px: float = 12.0
    temporal_term: bool = True
    lid_weight: float = 1000.0
    network_weight: float = 200.0

    def __post_init__(self) -> None:
        if self.jaw_mode not in JAW_MODES:
            raise FacecapError(f"jaw_mode must be one of {JAW_MODES}, got {self.jaw_mode!r}")


@dataclass
class CaptureSettings(TrackerSettings):
    """Every knob of a capture session: :class:`TrackerSettings` plus these.

    Parameters
    ----------
    jaw_mode : {"fixed", "downweight", "contour"}, default "fixed"
        Jaw-line landmarks 0–16 on fixed vertices, down-weighted, or following the face's
        silhouette, as in :class:`TrackerSettings`. "fixed" gives the better weights with the real
        detector in the loop (``benchmarks/bench_real.py``, five faces, "contour" → "fixed"): 3D
        error 0.099 → 0.097 cm (MediaPipe), 0.125 → 0.117 (dlib), 0.079 → 0.074 (dlib + AAM), jaw
        peak 0.87 → 0.90 / 0.80 → 0.86; and a rest whose head turns ±25° no longer opens the jaw
        (MediaPipe mean |w| 0.081 → 0.054, jawOpen 0.29 gone; dlib 0.081 → 0.076). The cost:
        MediaPipe's smile and brow peaks 0.52 → 0.49 and 0.74 → 0.71. "contour" fits the detected
        jaw line more closely (``benchmarks/bench_jawline.py``), but the weights it gives move with
        the head.
    detector : {"mediapipe", "dlib"}, default "mediapipe"
        Landmark source when the take is a video: MediaPipe Face Mesh mapped to the 68 iBUG points
        (Apache-2.0, bundled in the extension) or dlib's 68-point ERT (the paper's; its model is
        licensed for non-commercial use only, so it is an explicit choice).
    prior_method : {"facecap", "paper", "neglog", "gaussian", "ridge"}, default "facecap"
        Prior term made from the trained prior file: facecap's default, the paper's λ/P, −λ·log P,
        a Gaussian, or a plain ridge (which needs no file). "facecap" is the Gaussian prior +
        temporal term chosen by the closed-loop benchmark (:func:`solver.prior.terms.make_prior`).
    prior_lambda : float or None, default None
        The prior term's weight λ (empty: the method's default). See :data:`solver.prior.terms.DEFAULTS`.
    actor_calibration : {"off", "online", "take"}, default "off"
        Learn the performer's face from the take before trusting its expressions: "online" learns it
        during the take's first seconds and then holds it (those first frames are solved again with
        it), "take" learns it from the whole take's landmarks and then solves. Online calibrates on
        the first ``actor_seconds``; see :func:`solver.actor.calibration.fit_actor_from_landmarks`
        and ``benchmarks/bench_actor.py``.
    actor_seconds : float, default 5.0
        With online actor calibration: how many seconds of the take to calibrate on (at least 30
        frames with a face; some head rotation in them makes the face's depth observable).
    smoothing : {"fixed-interval", "causal"}, default "fixed-interval"
        How a whole take's landmarks and head pose are smoothed: "fixed-interval" runs the Kalman
        filters forward and then back over the take (Rauch–Tung–Striebel), so a blink or a jaw drop
        is not delayed; "causal" filters forward only, frame by frame, as a live capture must (a
        peak then comes up to 1–2 frames late). Either way only when Smooth Landmarks / Smooth Head
        Pose are on.
    smoother_process_noise : float, default 3e8
        Spectral density of the fixed-interval landmark smoother's acceleration noise (px²/s⁵). Higher
        than the causal filter's: a two-sided smoother with the causal q would flatten a blink (the
        eye aspect ratio's dip on single_face.mp4 from 0.11 to 0.24); 3e8 keeps the dip at the same
        frame (0.137) with less frame-to-frame jitter than the causal filter (mean |2nd difference|
        0.167 vs 0.174 px).
    frame_start : int or None, default None
        First video frame to solve, counted from 0 as in the ``frame`` column of landmark and
        weights files (not given, or −1 in Blender: the take's first). The solved frames keep their
        true times, so their keys land where the whole take's would.
    frame_end : int or None, default None
        Last video frame to solve, inclusive, counted from 0 (not given, or −1 in Blender: the
        take's last).
    gaze : bool, default True
        Solve where the eyes look from the iris centres (MediaPipe's iris points, or the pupil
        located in the image for dlib), write the eight eyeLook shapes and the Live Link eye angles
        from it; off: the eyeLook shapes come from the 68 eye points.
    neutral_calibration : {"auto", "off"}, default "auto"
        Make the performer's resting face, as the detector sees it, the rig's neutral before the
        expressions are read: a first solve of the take finds its rest (the neutral frames you mark,
        else the most plausible of the rests found in the take), and the take is solved again with
        the landmarks measured from that rest. "off" reads the expressions against the rig's own
        neutral (marked neutral frames then only go to actor calibration).
    """

    jaw_mode: str = "fixed"
    detector: str = "mediapipe"
    prior_method: str = "facecap"
    prior_lambda: float | None = None
    actor_calibration: str = "off"
    actor_seconds: float = 5.0
    smoothing: str = "fixed-interval"
    smoother_process_noise: float = 3e8
    frame_start: int | None = None
    frame_end: int | None = None
    gaze: bool = True
    neutral_calibration: str = "auto"

    @property
    def calibrates_rest(self) -> bool:
        """True when a solve of a whole take first finds the performer's rest (neutral calibration;
        not with online actor calibration, which learns the actor as it goes)."""
        return self.neutral_calibration != "off" and self.actor_calibration != "online"

    @property
    def uses_network_scores(self) -> bool:
        """True when the solve reads the detector's own blendshape scores: ``network_weight`` > 0
        and a calibrated rest, which they are measured from (:mod:`solver.tracking.network`).
        Entry points detect them only then: they cost a second network pass."""
        return self.network_weight > 0 and self.calibrates_rest

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.actor_calibration not in ACTOR_CALIBRATIONS:
            raise FacecapError(f"actor calibration must be one of {ACTOR_CALIBRATIONS}, "
                               f"got {self.actor_calibration!r}")
        if not self.actor_seconds > 0:
            raise FacecapError(f"actor seconds must be a positive number, got {self.actor_seconds}")
        if self.neutral_calibration not in NEUTRAL_CALIBRATIONS:
            raise FacecapError(f"neutral calibration must be one of {NEUTRAL_CALIBRATIONS}, "
                               f"got {self.neutral_calibration!r}")
        if self.smoothing not in SMOOTHINGS:
            raise FacecapError(f"smoothing must be one of {SMOOTHINGS}, got {self.smoothing!r}")
        if self.detector not in DETECTORS:
            raise FacecapError(f"detector must be one of {DETECTORS}, got {self.detector!r}")
        if self.prior_method not in PRIOR_METHODS:
            raise FacecapError(f"prior method must be one of {PRIOR_METHODS}, got {self.prior_method!r}")
        if self.prior_lambda is not None and not self.prior_lambda > 0:
            raise FacecapError(f"the prior weight λ must be a positive number, got {self.prior_lambda}")
        for name in ("frame_start", "frame_end"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, numbers.Integral) and value >= 0):
                raise FacecapError(f"{name.replace('_', ' ')} must be a video frame number ≥ 0 "
                                   f"(counted from 0), got {value!r}")
        if self.frame_start is not None and self.frame_end is not None and self.frame_end < self.frame_start:
            raise FacecapError(f"empty frame range: the last frame ({self.frame_end}) comes before the "
                               f"first ({self.frame_start})")
