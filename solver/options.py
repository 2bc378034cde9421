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
import re
from dataclasses import dataclass

from .errors import FacecapError
from .settings import (ACTOR_CALIBRATIONS, DETECTORS, JAW_MODES, PRIOR_METHODS, CaptureSettings,
                       TrackerSettings)

#: Panel groups, in the order the Solve panel draws them.
GROUPS = ("solve", "landmarks", "advanced")


@dataclass(frozen=True)
class Option:
    """How one settings field is exposed.

    ``group`` — where the Blender panel draws it; ``flag`` — the command-line flag (default
    ``--field-name``); ``label`` — Blender's short name; ``minimum``/``soft_maximum`` — limits of
    the Blender property (argparse checks values through the settings' own validation); ``unit`` —
    shown after the label; ``none_value`` — for fields that may be None: the property value that
    stands for None in Blender (which has no "unset" numbers).
    """

    field: str
    group: str = "advanced"
    flag: str | None = None
    label: str | None = None
    minimum: float | None = None
    soft_maximum: float | None = None
    unit: str = ""
    none_value: float | None = None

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
           none_value=0.0),
    Option("prior_scale", "solve", label="Prior Weight", minimum=0.0, soft_maximum=10.0),
    Option("jaw_mode", "solve", label="Jaw Line"),
    Option("smooth_landmarks", "solve", label="Smooth Landmarks (Kalman)"),
    Option("smooth_pose", "solve", label="Smooth Head Pose (Kalman)"),
    Option("actor_calibration", "solve", label="Actor Calibration"),
    Option("actor_seconds", "solve", label="Calibrate On", minimum=1.0, soft_maximum=30.0, unit="s"),
    Option("frame_start", "solve", flag="--start", label="First Video Frame", minimum=-1, none_value=-1),
    Option("frame_end", "solve", flag="--end", label="Last Video Frame", minimum=-1, none_value=-1),
    Option("gaze", "solve", label="Gaze (Iris Tracking)"),
    # --- landmarks
    Option("detector", "landmarks", label="Detector"),
    # --- advanced: tracker internals
    Option("landmark_process_noise", minimum=0.0, unit="px²/s⁵"),
    Option("landmark_measurement_noise", minimum=1e-6, soft_maximum=20.0, unit="px"),
    Option("adaptive_landmark_noise"),
    Option("noise_adapt_rate", minimum=0.0, soft_maximum=1.0),
    Option("noise_min_px", minimum=0.0, unit="px"),
    Option("noise_max_px", minimum=0.0, unit="px"),
    Option("translation_process_noise", minimum=0.0),
    Option("translation_measurement_noise", minimum=1e-9),
    Option("rotation_process_noise", minimum=0.0),
    Option("rotation_measurement_noise", minimum=1e-9),
    Option("pnp_ransac", label="RANSAC PnP Every Frame"),
    Option("warm_pnp", label="Warm PnP"),
    Option("ransac_threshold_px", minimum=0.1, unit="px"),
    Option("ransac_iterations", minimum=1),
    Option("reject_outliers"),
    Option("min_inlier_fraction", minimum=0.0, soft_maximum=1.0),
    Option("joint_refine", label="Joint Pose + Weight Refinement"),
    Option("refit_after_smoothing"),
    Option("fit_iterations", minimum=1, soft_maximum=50),
    Option("fit_tol", minimum=0.0),
    Option("damping", minimum=0.0),
    Option("first_frame_passes", minimum=1, soft_maximum=10),
    Option("jaw_weight", minimum=0.0, soft_maximum=5.0),
    Option("contour_passes", minimum=1, soft_maximum=5),
    Option("max_lost_frames", minimum=0),
    Option("recover_threshold_px", minimum=0.0, unit="px"),
)

#: Settings fields no interface sets, and why.
EXCLUDED: dict[str, str] = {
    "fps": "taken from the take (the video's frame rate, or the landmark file's time stamps)",
}

CHOICES: dict[str, tuple[str, ...]] = {"jaw_mode": JAW_MODES, "detector": DETECTORS,
                                       "prior_method": PRIOR_METHODS, "actor_calibration": ACTOR_CALIBRATIONS}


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
            target.add_argument(opt.cli_flag, type=kind, choices=CHOICES.get(opt.field),
                                metavar=None if opt.field in CHOICES else opt.field.split("_")[-1].upper(),
                                **kwargs)


def given_options(args: argparse.Namespace) -> dict:
    """The option values the user gave on the command line."""
    fields = {opt.field for opt in OPTIONS}
    return {k: v for k, v in vars(args).items() if k in fields}


def settings_from_args(args: argparse.Namespace, base: CaptureSettings | None = None) -> CaptureSettings:
    """``base`` (default :class:`CaptureSettings`) with the options given on the command line."""
    return dataclasses.replace(base or CaptureSettings(), **given_options(args))


# ------------------------------------------------------------------------ frame lists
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
                out.update(range(min(a, b), max(a, b) + 1))
            else:
                out.add(int(part))
        except ValueError:
            raise FacecapError(f"{what}: {part!r} is not a frame number or range "
                               "(expected e.g. '1, 12, 30-34')") from None
    if not out:
        raise FacecapError(f"{what}: no frame numbers given (expected e.g. '1, 12, 30-34')")
    return sorted(out)
