"""The one table of capture options: how each field of :class:`~solver.settings.CaptureSettings`
is reached from the command line (``solve``), the batch (``facecap_addon/batch.py``) and the
Blender panels.

Each interface only maps its own syntax onto the same settings object:

* argparse — :func:`add_arguments` adds one flag per option (booleans as ``--x/--no-x``); flags the
  user did not give leave the settings' defaults alone (:func:`settings_from_args`);
* Blender — ``facecap_addon.properties`` makes one property per option on ``scene.facecap`` (name,
  description, default, limits from here) and ``facecap_addon.settings`` reads them back;
* help texts and descriptions are the first sentence of the field's entry in the settings'
  numpydoc docstrings, so a field documented there is documented everywhere.

A field of ``CaptureSettings`` is either in :data:`OPTIONS` or in :data:`EXCLUDED` with the reason
(a test checks it).

>>> import argparse
>>> p = argparse.ArgumentParser(); add_arguments(p)
>>> s = settings_from_args(p.parse_args(["--jaw-mode", "fixed", "--no-smooth-pose"]))
>>> s.jaw_mode, s.smooth_pose, s.smooth_landmarks
('fixed', False, True)
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
from dataclasses import dataclass

from .errors import FacecapError
from .settings import (ACTOR_CALIBRATIONS, DETECTORS, JAW_MODES, NEUTRAL_CALIBRATIONS, PRIOR_METHODS, SMOOTHINGS,
                       CaptureSettings, TrackerSettings)

#: Panel groups, in the order the Solve panel draws them.
GROUPS = ("solve", "landmarks", "advanced")


@dataclass(frozen=True)
class Option:
    """How one settings field is exposed.

    ``group`` — where the Blender panel draws it; ``flag`` — the command-line flag (default
    ``--field-name``); ``label`` — Blender's short name; ``minimum``/``maximum`` — the allowed
    range (checked by every front end through :meth:`range`: argparse, the batch, the Blender
    settings reader; ``above``: the minimum itself is excluded), ``soft_maximum`` — the Blender
    slider's end; ``unit`` — shown after the label; ``none_value`` — for fields that may be None:
    the property value that stands for None in Blender (which has no "unset" numbers).
    """

    field: str
    group: str = "advanced"
    flag: str | None = None
    label: str | None = None
    minimum: float | None = None
    soft_maximum: float | None = None
    unit: str = ""
    none_value: float | None = None
    maximum: float | None = None
    above: bool = False

    @property
    def range(self) -> "Range":
        """The values this (numeric) option accepts."""
        kind = field_type(self.field)
        return Range(kind, self.minimum, self.maximum, self.above)

    @property
    def cli_flag(self) -> str:
        return self.flag or "--" + self.field.replace("_", "-")

    @property
    def blender_label(self) -> str:
        if self.label:
            return self.label
        return self.field.replace("_", " ").title().replace("Px", "(px)").replace("Pnp", "PnP")


OPTIONS: tuple[Option, ...] = (
    # --- solve: the knobs an animator changes
    Option("prior_method", "solve", label="Prior Term"),
    Option("prior_lambda", "solve", flag="--lambda", label="Prior λ", minimum=0.0, soft_maximum=1000.0,
           none_value=0.0, above=True),
    Option("prior_scale", "solve", label="Prior Weight", minimum=0.0, soft_maximum=10.0),
    Option("jaw_mode", "solve", label="Jaw Line"),
    Option("smooth_landmarks", "solve", label="Smooth Landmarks (Kalman)"),
    Option("smooth_pose", "solve", label="Smooth Head Pose (Kalman)"),
    Option("smoothing", "solve", label="Smoothing"),
    Option("actor_calibration", "solve", label="Actor Calibration"),
    Option("actor_seconds", "solve", label="Calibrate On", minimum=1.0, soft_maximum=30.0, unit="s",
           maximum=3600.0),
    Option("frame_start", "solve", flag="--start", label="First Video Frame", minimum=-1, none_value=-1),
    Option("frame_end", "solve", flag="--end", label="Last Video Frame", minimum=-1, none_value=-1),
    Option("gaze", "solve", label="Gaze (Iris Tracking)"),
    Option("neutral_calibration", "solve", label="Neutral Calibration"),
    # --- landmarks
    Option("detector", "landmarks", label="Detector"),
    # --- advanced: tracker internals
    Option("landmark_process_noise", minimum=0.0, unit="px²/s⁵"),
    Option("landmark_measurement_noise", minimum=1e-6, soft_maximum=20.0, unit="px"),
    Option("smoother_process_noise", minimum=0.0, unit="px²/s⁵"),
    Option("adaptive_landmark_noise"),
    Option("noise_adapt_rate", minimum=0.0, soft_maximum=1.0, maximum=1.0),
    Option("noise_min_px", minimum=0.0, unit="px"),
    Option("noise_max_px", minimum=0.0, unit="px"),
    Option("translation_process_noise", minimum=0.0),
    Option("translation_measurement_noise", minimum=1e-9),
    Option("rotation_process_noise", minimum=0.0),
    Option("rotation_measurement_noise", minimum=1e-9),
    Option("pnp_ransac", label="RANSAC PnP Every Frame"),
    Option("warm_pnp", label="Warm PnP"),
    Option("ransac_threshold_px", minimum=0.1, unit="px"),
    Option("ransac_iterations", minimum=1, maximum=100_000),
    Option("reject_outliers"),
    Option("min_inlier_fraction", minimum=0.0, soft_maximum=1.0, maximum=1.0),
    Option("joint_refine", label="Joint Pose + Weight Refinement"),
    Option("refit_after_smoothing"),
    Option("fit_iterations", minimum=1, soft_maximum=50, maximum=1000),
    Option("fit_tol", minimum=0.0),
    Option("damping", minimum=0.0),
    Option("first_frame_passes", minimum=1, soft_maximum=10, maximum=100),
    Option("jaw_weight", minimum=0.0, soft_maximum=5.0),
    Option("contour_passes", minimum=1, soft_maximum=5, maximum=20),
    Option("max_lost_frames", minimum=0, maximum=10**9),
    Option("recover_threshold_px", minimum=0.0, unit="px"),
    Option("lid_weight", label="Lid Blink Weight", minimum=0.0, soft_maximum=5000.0, unit="px²"),
    Option("network_weight", label="Network Score Weight", minimum=0.0, soft_maximum=2000.0, unit="px²"),
)

#: Settings fields no interface sets, and why.
EXCLUDED: dict[str, str] = {
    "fps": "taken from the take (the video's frame rate, or the landmark file's time stamps)",
    "temporal_term": "set by the capture session from 'smoothing' (off with fixed-interval smoothing)",
}

CHOICES: dict[str, tuple[str, ...]] = {"jaw_mode": JAW_MODES, "detector": DETECTORS,
                                       "prior_method": PRIOR_METHODS, "actor_calibration": ACTOR_CALIBRATIONS,
                                       "smoothing": SMOOTHINGS, "neutral_calibration": NEUTRAL_CALIBRATIONS}


def option(field: str) -> Option:
    """The :class:`Option` of a settings field."""
    for opt in OPTIONS:
        if opt.field == field:
            return opt
    raise KeyError(field)


def field_type(field: str) -> type:
    """``bool``, ``int``, ``float`` or ``str`` of a settings field (None-able floats → float)."""
    f = next(f for f in dataclasses.fields(CaptureSettings) if f.name == field)
    text = f.type if isinstance(f.type, str) else f.type.__name__
    for name, kind in (("bool", bool), ("int", int), ("float", float), ("str", str)):
        if text.startswith(name):
            return kind
    raise TypeError(f"settings field {field} has an unsupported type {text}")


def default(field: str):
    """The settings' default value of a field."""
    return getattr(CaptureSettings(), field)


# ------------------------------------------------------------------------ ranges
@dataclass(frozen=True)
class Range:
    """The values a numeric option accepts: finite numbers of ``kind`` (``int`` or ``float``)
    from ``minimum`` (excluded when ``above``) to ``maximum``; None = unbounded on that side.

    >>> Range(float, 0.0, above=True).check(0.0, "--rig-scale")
    Traceback (most recent call last):
    ...
    solver.errors.FacecapError: --rig-scale must be a number > 0, got 0.0
    >>> Range(int, 1, 8).parse("3", "--supersample")
    3
    """

    kind: type = float
    minimum: float | None = None
    maximum: float | None = None
    above: bool = False

    def describe(self) -> str:
        """``"a number > 0"``, ``"a whole number from 1 to 8"``, …"""
        noun = "a whole number" if self.kind is int else "a number"
        fmt = (lambda v: f"{int(v)}") if self.kind is int else (lambda v: f"{v:g}")
        lo, hi = self.minimum, self.maximum
        if lo is not None and hi is not None and not self.above:
            return f"{noun} from {fmt(lo)} to {fmt(hi)}"
        parts = []
        if lo is not None:
            parts.append(f"{'>' if self.above else '≥'} {fmt(lo)}")
        if hi is not None:
            parts.append(f"≤ {fmt(hi)}")
        return f"{noun} {' and '.join(parts)}" if parts else f"a finite {noun[2:]}"

    def contains(self, value) -> bool:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        if not math.isfinite(value) or (self.kind is int and value != int(value)):
            return False
        if self.minimum is not None and (value <= self.minimum if self.above else value < self.minimum):
            return False
        return self.maximum is None or value <= self.maximum

    def check(self, value, what: str):
        """``value`` if it is in range, else a :class:`FacecapError` naming ``what`` and the range."""
        if not self.contains(value):
            raise FacecapError(f"{what} must be {self.describe()}, got {value}")
        return value

    def parse(self, text: str, what: str):
        """The number written as ``text``, checked (a :class:`FacecapError` otherwise)."""
        try:
            value = self.kind(text.strip()) if self.kind is int else float(text)
        except (ValueError, AttributeError):
            raise FacecapError(f"{what} must be {self.describe()}, got {text!r}") from None
        return self.check(value, what)

    def argparse_type(self, what: str):
        """An argparse ``type=`` that parses and checks (a bad value is argparse's one error line)."""
        def parse(text: str):
            try:
                return self.parse(text, what)
            except FacecapError as exc:
                raise argparse.ArgumentTypeError(str(exc)) from None
        parse.__name__ = self.kind.__name__   # argparse names the type in its messages
        return parse


#: The ranges of every numeric command-line flag that is not a capture option (those are in
#: :data:`OPTIONS`), declared once: the commands (``solver/commands/*``) and the batch
#: (``facecap_addon/batch.py``) take their ``type=`` from here through :func:`number`.
FLAG_RANGES: dict[str, Range] = {
    "--rig-scale": Range(float, 0.0, 1e4, above=True),        # object scale of an imported OBJ set
    "--vmax": Range(float, 0.0, 1e4, above=True),             # heat-map colour scale, cm
    "--supersample": Range(int, 1, 8),                        # the image grows with its square
    "--time-offset": Range(float, -1e6, 1e6),                 # seconds
    "--top": Range(int, 0, 10**6),
    "--gt-frame": Range(int, 0, 10**9),
    "--heatmap-frames": Range(int, 0, 10**9),
    "--pattern": Range(int, 3, 100),                          # inner corners per side of a checkerboard
    "--square": Range(float, 0.0, 1e6, above=True),
    "--max-views": Range(int, 3, 1000),
    "--fps": Range(float, 0.01, 1000.0),                     # 1e-300 wrote 300-digit times
    "--max-frames": Range(int, 1, 10**9),
    "--overlay-frames": Range(int, 1, 64),
    "--n-frames": Range(int, 1, 200),                         # the AAM's most training frames
    "--ref-iod": Range(float, 16.0, 256.0),                   # × the AAM's scales 0.5–1: 8–256 px
    "--beta": Range(float, 0.0, 1e6),
    "--eps": Range(float, 0.0, 1e6, above=True),
    "--bandwidth-scale": Range(float, 1e-3, 1e3),          # 1e-160 overflowed the KDE, and its prior was unusable
    "--sigmas": Range(float, 0.0, 1e3),                       # bench: pixel noise levels
    "--min-std": Range(float, 0.0, 1e3, above=True),
    "--bench-frames": Range(int, 0, 10**9),                   # bench --frames (0 = all)
    "--stride": Range(int, 1, 10**6),
    "--tune-every": Range(int, 1, 10**6),
    "--ridge-lambda": Range(float, 0.0, 1e9, above=True),
    "--paper-lambda": Range(float, 0.0, 1e9, above=True),
}


def number(flag: str, key: str | None = None):
    """The argparse ``type=`` of a numeric flag, from :data:`FLAG_RANGES` (``key``: its entry when
    it differs from the flag)."""
    return FLAG_RANGES[key or flag].argparse_type(flag)


def check_settings(settings: CaptureSettings) -> CaptureSettings:
    """``settings`` if every numeric option is in its range (:attr:`Option.range`), else one
    :class:`FacecapError` naming the first one out of range — for front ends that do not parse
    flags (the Blender panels, a settings object built in Python)."""
    for opt in OPTIONS:
        value = getattr(settings, opt.field)
        if field_type(opt.field) in (int, float) and value is not None:
            opt.range.check(value, opt.cli_flag)
    return settings


# ------------------------------------------------------------------------ documentation
_ENTRY = re.compile(r"^(\w+) : ([^\n]*)\n((?:    [^\n]*\n?)+)", re.MULTILINE)


def _field_docs() -> dict[str, str]:
    import inspect

    docs: dict[str, str] = {}
    for cls in (TrackerSettings, CaptureSettings):  # the subclass's entries win (jaw_mode)
        # cleandoc: Python 3.13 strips docstring indentation at compile time, 3.11 does not
        for name, _type, body in _ENTRY.findall(inspect.cleandoc(cls.__doc__ or "")):
            docs[name] = " ".join(line.strip() for line in body.splitlines()).strip()
    return docs


FIELD_DOCS = _field_docs()


def _plain(text: str) -> str:
    """Docstring markup removed (``:func:`x``` → x, double backquotes → none)."""
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", text)
    return text.replace("``", "")


def description(field: str) -> str:
    """The field's documentation, first sentence, without markup (for tooltips and ``--help``)."""
    text = _plain(FIELD_DOCS.get(field, ""))
    end = re.search(r"\.(\s|$)", text)
    return text[:end.start() + 1] if end else text


def blender_description(field: str) -> str:
    """The tooltip of the field's Blender property: :func:`description` with the unit (when the
    text does not name it already) and, for a field that may be None, the number that stands for
    None in Blender instead of "empty".

    >>> blender_description("prior_lambda")
    "The prior term's weight λ (0: the method's default)."
    """
    opt = option(field)
    text = description(field)
    if opt.none_value is not None:
        text = text.replace("(empty:", f"({opt.none_value:g}:")
    if opt.unit and f"({opt.unit})" not in text:
        text += f" ({opt.unit})"
    return text


# ------------------------------------------------------------------------ argparse
def add_arguments(parser: argparse.ArgumentParser, group_title: str = "capture settings") -> None:
    """One flag per option, in an argument group; unspecified flags stay at the settings' defaults."""
    basic = parser.add_argument_group(group_title)
    advanced = parser.add_argument_group("advanced tracker settings")
    for opt in OPTIONS:
        target = advanced if opt.group == "advanced" else basic
        kind = field_type(opt.field)
        dflt = default(opt.field)
        help_text = f"{description(opt.field)} (default {dflt})"
        kwargs = dict(dest=opt.field, default=argparse.SUPPRESS, help=help_text.replace("%", "%%"))
        if kind is bool:
            target.add_argument(opt.cli_flag, action=argparse.BooleanOptionalAction, **kwargs)
        else:
            target.add_argument(opt.cli_flag, type=kind if kind is str else opt.range.argparse_type(opt.cli_flag),
                                choices=CHOICES.get(opt.field),
                                metavar=None if opt.field in CHOICES else opt.field.split("_")[-1].upper(),
                                **kwargs)


def given_options(args: argparse.Namespace) -> dict:
    """The option values the user gave on the command line."""
    fields = {opt.field for opt in OPTIONS}
    return {k: v for k, v in vars(args).items() if k in fields}


def settings_from_args(args: argparse.Namespace, base: CaptureSettings | None = None) -> CaptureSettings:
    """``base`` (default :class:`CaptureSettings`) with the options given on the command line."""
    return check_settings(dataclasses.replace(base or CaptureSettings(), **given_options(args)))


# ------------------------------------------------------------------------ frame lists
#: :func:`parse_frame_list` refuses a range of this many frames or more: expanded, a range is a
#: list (``0-99999999999999`` took the machine's 24 GB before the kernel ended it).
MAX_FRAME_RANGE = 1_000_000


def parse_frame_list(text: str, what: str = "frames") -> list[int]:
    """``"1, 5, 10-12"`` → ``[1, 5, 10, 11, 12]`` (sorted, unique; ranges inclusive), with a clear
    error naming ``what`` for anything else. Frame numbers are the interface's own (0-based on the
    command line, 1-based clip frames in Blender).

    >>> parse_frame_list("12, 1;3-5")
    [1, 3, 4, 5, 12]
    """
    out: set[int] = set()
    for part in text.replace(";", ",").split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part.lstrip("-"):
                a, b = (int(x) for x in part.split("-", 1))
                if abs(b - a) >= MAX_FRAME_RANGE:
                    raise FacecapError(f"{what}: {part!r} spans {abs(b - a) + 1:,} frames, more than any take "
                                       f"({MAX_FRAME_RANGE:,} frames is over 9 hours at 30 fps); give the "
                                       "frames of the take, e.g. '0-15, 240'")
                out.update(range(min(a, b), max(a, b) + 1))
            else:
                out.add(int(part))
        except ValueError:
            raise FacecapError(f"{what}: {part!r} is not a frame number or range "
                               "(expected e.g. '1, 12, 30-34')") from None
    if not out:
        raise FacecapError(f"{what}: no frame numbers given (expected e.g. '1, 12, 30-34')")
    return sorted(out)


def format_frame_list(frames, limit: int | None = 6) -> str:
    """Frame numbers as :func:`parse_frame_list` reads them, runs as ranges; after ``limit`` runs
    (None: no limit), ``…`` and how many frames were left out.

    >>> format_frame_list([0, 1, 2, 3, 7, 9, 10])
    '0-3, 7, 9-10'
    >>> parse_frame_list(format_frame_list([0, 1, 2, 3, 7, 9, 10]))
    [0, 1, 2, 3, 7, 9, 10]
    >>> format_frame_list(range(0, 20, 2), limit=3)
    '0, 2, 4 … (7 more)'
    """
    values = sorted({int(f) for f in frames})
    runs: list[list[int]] = []
    for f in values:
        if runs and f == runs[-1][1] + 1:
            runs[-1][1] = f
        else:
            runs.append([f, f])
    limit = len(runs) if limit is None else limit
    shown = ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs[:limit])
    rest = sum(b - a + 1 for a, b in runs[limit:])
    return shown + (f" … ({rest} more)" if rest else "")
