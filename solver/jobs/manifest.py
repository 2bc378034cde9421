"""The job manifest: many takes × many rigs, one entry per take, checked before any work starts.

A manifest is a JSON or a CSV file. Every relative path in it is relative to the manifest's own
folder (so a manifest on shared storage works from every machine that mounts it at one path).

JSON::

    {
      "output_dir": "out",                          # default: <manifest stem>_out beside it
      "defaults": {"rigs": [...], "prior": "ridge", "options": {"jaw_mode": "fixed"}},
      "takes": [
        {"name": "t01", "landmarks": "takes/t01.csv"},
        {"name": "t02", "video": "takes/t02.mp4", "camera": "cam.json",
         "rigs": [{"name": "hero", "rig": "rigs/hero.npz", "landmark_vertices": "rigs/hero_lmv.json"},
                  {"name": "ict", "rig": "rigs/ict", "landmark_vertices": "rigs/ict/vertex_indices.json",
                   "prior": "priors/ict.npz"}],
         "outputs": ["weights", "llf", "quality"]}
      ]
    }

(a bare list of takes is a manifest without ``output_dir`` or ``defaults``). Each take's entry
(``defaults`` supplies what a take leaves out; ``options`` are merged key by key):

``name``
    The job's name: its output folder and its name in the report; letters, digits, ``. _ -``.
    Default: the file stem of ``landmarks`` or ``video``. Unique.
``video``, ``landmarks``
    The take: a video (or image folder) and/or a landmark file (``python -m solver solve
    --landmarks``); at least one. The solver uses the landmarks when both are given; the Blender
    batch needs the video (its clip) and uses the landmarks instead of detecting.
``rigs``
    One or more rigs: a path (OBJ-set folder or rig ``.npz``) or ``{"name", "rig",
    "landmark_vertices", "prior", "object"}``. ``name`` (default: the path's stem) names the rig's
    outputs; ``object`` is the mesh in ``blend`` that the Blender batch bakes onto (without it the
    batch imports ``rig``, an OBJ-set folder).
``prior``
    For rigs without their own: a trained prior ``.npz``, ``"ridge"`` (needs no training) or
    ``"none"`` (the plain bounded fit). Required: the solve asks for an explicit choice.
``camera``, ``aam``
    Camera intrinsics JSON (default: guessed from the image size), an AAM ``.npz`` refining detected
    landmarks.
``actor``
    ``"off"`` (default), ``"online"`` or ``"take"``: actor calibration (``--actor-calibration``);
    the ``actor`` output writes the learnt actor rig, ``<rig>.actor.npz``.
``options``
    Capture settings by field name, as in ``python -m solver solve --help`` with ``_`` for ``-``
    (``{"jaw_mode": "fixed", "smooth_pose": false, "prior_scale": 0.5}``).
``outputs``
    What to write, in ``<output_dir>/<name>/``: ``weights`` (``<rig>.csv``, facecap's layout),
    ``llf`` (``<rig>.llf.csv``, Live Link Face), ``quality`` (``<rig>.quality.csv`` + ``.png``),
    ``actor`` (``<rig>.actor.npz``) — written by ``python -m solver run-manifest``; ``blend``
    (``<name>.blend``) — written by ``python -m facecap_addon.batch --manifest``. Default
    ``["weights", "quality", "blend"]``: each command writes its own part.
``output_dir``
    This take's folder (default ``<manifest output_dir>/<name>``).
``blend``
    The .blend the Blender batch opens first (its rig ``object`` s).
``neutral_frames``
    The take's frames where the performer's face is at rest (``[0, 1, 2]`` or ``"0-15, 240"``;
    ``--neutral-frames``; default: found in the take).
``rest_take``, ``rest_frames``
    Another take of the same performer, with the same detector and camera (a landmark file or a
    video), whose resting face is this take's rest (``--rest-take``): for takes that never rest.
    ``rest_frames`` marks its frames at rest (default: found). Not with ``neutral_frames``.

CSV: a header row with these column names, one row per take; ``rigs`` (or ``rig``),
``landmark_vertices``, ``prior``, ``object`` and ``outputs`` take ``;``-separated lists (one value for
all rigs or one per rig), ``options`` is ``key=value;key=value``; a rig's name is its path's stem.

>>> import json, os, tempfile
>>> d = tempfile.mkdtemp(); open(os.path.join(d, "t1.csv"), "w").close(); os.mkdir(os.path.join(d, "r"))
>>> m = os.path.join(d, "jobs.json")
>>> json.dump({"defaults": {"rigs": ["r"], "prior": "ridge"}, "takes": [{"landmarks": "t1.csv"}]}, open(m, "w"))
>>> [(j.name, j.rigs[0].name, j.outputs) for j in load_manifest(m).jobs]
[('t1', 'r', ('weights', 'quality', 'blend'))]
>>> json.dump({"takes": [{"landmarks": "t1.csv", "rigs": ["r"], "prior": "maybe"}]}, open(m, "w"))
>>> load_manifest(m)   # doctest: +ELLIPSIS
Traceback (most recent call last):
...
solver.errors.InputFileError: ...jobs.json: take 1 (t1): field 'prior': 'maybe' is not a file; ...
"""

from __future__ import annotations

import csv
import dataclasses
import io
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import FacecapError, InputFileError
from ..fileio import read_input_json, read_input_text
from ..settings import ACTOR_CALIBRATIONS

#: What each command writes; a take lists any of them in ``outputs``.
SOLVER_OUTPUTS = ("weights", "llf", "quality", "actor")
BLENDER_OUTPUTS = ("blend", "quality")
OUTPUTS = ("weights", "llf", "quality", "actor", "blend")
DEFAULT_OUTPUTS = ("weights", "quality", "blend")
PRIOR_WORDS = ("ridge", "none")
TAKE_FIELDS = ("name", "video", "landmarks", "rigs", "rig", "landmark_vertices", "prior", "object",
               "camera", "aam", "actor", "options", "outputs", "output_dir", "blend", "neutral_frames",
               "rest_take", "rest_frames")
RIG_FIELDS = ("name", "rig", "landmark_vertices", "prior", "object")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")


@dataclass(frozen=True)
class RigSpec:
    """One rig of a take: ``rig`` (OBJ-set folder or ``.npz``; None for a Blender ``object`` only),
    its landmark vertices, its prior (a path, ``"ridge"`` or ``"none"``) and its Blender object."""

    name: str
    rig: Path | None
    landmark_vertices: Path | None
    prior: str
    object: str | None = None


@dataclass(frozen=True)
class Job:
    """One take of a manifest, every path absolute; ``where`` names its entry in error messages."""

    name: str
    where: str
    rigs: tuple[RigSpec, ...]
    output_dir: Path
    video: Path | None = None
    landmarks: Path | None = None
    camera: Path | None = None
    aam: Path | None = None
    blend: Path | None = None
    actor: str = "off"
    options: dict = field(default_factory=dict)
    outputs: tuple[str, ...] = DEFAULT_OUTPUTS
    #: frames the user marks as the performer's rest, as written (``"0-15, 240"``; checked)
    neutral_frames: str | None = None
    #: another take whose resting face is this take's rest, and its frames at rest (as written)
    rest_take: Path | None = None
    rest_frames: str | None = None

    def input_paths(self) -> list[Path]:
        """Every input file or folder whose content decides whether the job's outputs are current."""
        paths = [self.video, self.landmarks, self.camera, self.aam, self.blend, self.rest_take]
        for r in self.rigs:
            paths += [r.rig, r.landmark_vertices, None if r.prior in PRIOR_WORDS else Path(r.prior)]
        return [p for p in paths if p is not None]

    def settings(self) -> dict:
        """Everything but the inputs' contents that decides the outputs (for the fingerprint)."""
        d = dataclasses.asdict(self)
        d.pop("where")
        return d

    def writes(self, kind: str) -> tuple[str, ...]:
        """The outputs that the ``kind`` command (``"solver"`` or ``"blender"``) writes for this take."""
        own = SOLVER_OUTPUTS if kind == "solver" else BLENDER_OUTPUTS
        if kind == "blender" and "blend" not in self.outputs:
            return ()
        return tuple(o for o in self.outputs if o in own)


@dataclass(frozen=True)
class Manifest:
    """A parsed, validated manifest: its file, the default output folder and the jobs in order."""

    path: Path
    output_dir: Path
    jobs: tuple[Job, ...]

    def job(self, name: str) -> Job:
        for j in self.jobs:
            if j.name == name:
                return j
        raise FacecapError(f"{self.path}: no take named {name!r} (takes: "
                           f"{', '.join(j.name for j in self.jobs[:10])}{' …' if len(self.jobs) > 10 else ''})")


class _Entry:
    """Error messages of one take: ``<manifest>: take 3 (t03): field 'prior': …``."""

    def __init__(self, manifest: Path, where: str, data: dict) -> None:
        self.manifest, self.where, self.data = manifest, where, data

    def error(self, name: str, msg: str) -> InputFileError:
        return InputFileError(f"{self.manifest}: {self.where}: field '{name}': {msg}")

    def path(self, name: str, value, want: str = "file") -> Path | None:
        if value in (None, ""):
            return None
        if not isinstance(value, str):
            raise self.error(name, f"expected a path, got {value!r}")
        path = (self.manifest.parent / value).resolve()
        if not path.exists():
            raise self.error(name, f"{path} not found (relative paths are relative to the manifest's folder)")
        if want == "file" and not path.is_file():
            raise self.error(name, f"{path} is not a file")
        return path


def load_manifest(path, kind: str = "solver") -> Manifest:
    """Parse and validate a JSON or CSV manifest (see the module docstring).

    Parameters
    ----------
    path : str or Path
        ``*.json`` or ``*.csv``.
    kind : {"solver", "blender"}
        The command that runs it; the Blender batch also checks each rig has an ``object`` or an
        OBJ-set folder and each take a ``video``.

    Returns
    -------
    Manifest

    Raises
    ------
    InputFileError
        The first problem, one line: ``<manifest>: take N (name): field 'F': what is wrong``.
    """
    path = Path(path).resolve()
    if path.suffix.lower() == ".csv":
        entries, top = _csv_entries(path), {}
    elif path.suffix.lower() == ".json":
        top = read_input_json(path, "job manifest")
        if isinstance(top, list):
            top = {"takes": top}
        if not isinstance(top, dict) or not isinstance(top.get("takes"), list):
            raise InputFileError(f"{path}: a manifest is {{\"takes\": [ … ]}} or a list of takes")
        unknown = set(top) - {"takes", "defaults", "output_dir", "version"}
        if unknown:
            raise InputFileError(f"{path}: unknown top-level field(s) {', '.join(sorted(unknown))} "
                                 "(known: takes, defaults, output_dir)")
        defaults = top.get("defaults") or {}
        if not isinstance(defaults, dict):
            raise InputFileError(f"{path}: 'defaults' must be an object of take fields")
        entries = []
        for i, take in enumerate(top["takes"]):
            if not isinstance(take, dict):
                raise InputFileError(f"{path}: take {i + 1}: expected an object of fields, got {take!r}")
            for where, fields in (("defaults", defaults), (f"take {i + 1}", take)):
                if not isinstance(fields.get("options") or {}, dict):
                    raise InputFileError(f"{path}: {where}: 'options' must be an object of solve options "
                                         f'(e.g. {{"prior_scale": 0.5}}), got {fields["options"]!r}')
            merged = {**defaults, **take, "options": {**(defaults.get("options") or {}), **(take.get("options") or {})}}
            entries.append((f"take {i + 1}", merged))
    else:
        raise InputFileError(f"{path}: a job manifest is a .json or a .csv file")
    out_dir = top.get("output_dir") or f"{path.stem}_out"
    if not isinstance(out_dir, str):
        raise InputFileError(f"{path}: 'output_dir' must be a folder path")
    output_dir = (path.parent / out_dir).resolve()
    if output_dir.exists() and not output_dir.is_dir():
        raise InputFileError(f"{path}: 'output_dir' {output_dir} is a file, not a folder; name a folder")
    jobs = [_job(_Entry(path, where, data), output_dir, kind) for where, data in entries]
    if not jobs:
        raise InputFileError(f"{path}: the manifest lists no takes")
    seen: dict[str, str] = {}
    for j in jobs:
        if j.name in seen:
            raise InputFileError(f"{path}: {j.where}: field 'name': {j.name!r} is also {seen[j.name]}; "
                                 "every take needs its own name (its output folder)")
        seen[j.name] = j.where
    folders: dict[Path, str] = {}
    for j in jobs:
        if j.output_dir in folders:
            raise InputFileError(f"{path}: {j.where}: field 'output_dir': {j.output_dir} is also the folder of "
                                 f"{folders[j.output_dir]}; every take needs its own folder (its stamp)")
        folders[j.output_dir] = j.where
    for j in jobs:   # outputs never replace inputs: no input inside any take's folder
        for p in j.input_paths():
            owner = next((f for f in (p, *p.parents) if f in folders), None)
            if owner is not None:
                raise InputFileError(f"{path}: {folders[owner]}: field 'output_dir': {owner} holds {p}, an input "
                                     f"of {j.where}; outputs never replace inputs, give the take another folder")
    return Manifest(path, output_dir, tuple(jobs))


def _csv_entries(path: Path) -> list[tuple[str, dict]]:
    text = read_input_text(path, "job manifest CSV")
    reader = csv.DictReader(io.StringIO(text))
    unknown = set(reader.fieldnames or []) - set(TAKE_FIELDS)
    if unknown:
        raise InputFileError(f"{path}: unknown column(s) {', '.join(sorted(unknown))} (known: {', '.join(TAKE_FIELDS)})")
    entries = []
    for row in reader:
        data = {k: v.strip() for k, v in row.items() if k is not None and v is not None and v.strip()}
        if None in row:
            raise InputFileError(f"{path}: row {reader.line_num}: more cells than header columns")
        rigs = _split(data.pop("rigs", data.pop("rig", "")))
        per_rig = {k: _split(data.pop(k, "")) for k in ("landmark_vertices", "prior", "object")}
        where = f"row {reader.line_num}"
        for k, values in per_rig.items():
            if len(values) > 1 and len(values) != len(rigs):
                raise InputFileError(f"{path}: {where}: field '{k}': give one value or one per rig ({len(rigs)})")
        data["rigs"] = [{"rig": r, **{k: v[min(i, len(v) - 1)] for k, v in per_rig.items() if v}}
                        for i, r in enumerate(rigs)]
        if "outputs" in data:
            data["outputs"] = _split(data["outputs"])
        if "options" in data:
            opts = {}
            for item in _split(data["options"]):
                key, eq, value = item.partition("=")
                if not eq:
                    raise InputFileError(f"{path}: {where}: field 'options': {item!r} is not key=value")
                opts[key.strip()] = value.strip()
            data["options"] = opts
        entries.append((where, data))
    return entries


def _split(text: str) -> list[str]:
    return [s.strip() for s in text.split(";") if s.strip()] if text else []


def _job(e: _Entry, output_dir: Path, kind: str) -> Job:
    d = e.data
    unknown = set(d) - set(TAKE_FIELDS)
    if unknown:
        raise e.error(sorted(unknown)[0], f"unknown field (known: {', '.join(TAKE_FIELDS)})")
    video = e.path("video", d.get("video"), "any")
    landmarks = e.path("landmarks", d.get("landmarks"))
    if video is None and landmarks is None:
        raise e.error("video", "give the take's 'video' or 'landmarks' file")
    name = d.get("name") or (landmarks or video).stem
    if not isinstance(name, str) or not _NAME.match(name):
        raise e.error("name", f"{name!r}: use letters, digits, '.', '_' and '-' (it names a folder)")
    e.where = f"{e.where} ({name})"
    outputs = d.get("outputs", list(DEFAULT_OUTPUTS))
    if isinstance(outputs, str):
        outputs = _split(outputs)
    if not isinstance(outputs, list) or not outputs or any(o not in OUTPUTS for o in outputs):
        raise e.error("outputs", f"{outputs!r}: a list of {', '.join(OUTPUTS)}")
    actor = d.get("actor", "off")
    if actor not in ACTOR_CALIBRATIONS:
        raise e.error("actor", f"{actor!r}: one of {', '.join(ACTOR_CALIBRATIONS)}")
    if "actor" in outputs and actor == "off":
        raise e.error("outputs", "'actor' writes the actor learnt by 'actor': 'online' or 'take'; set one")
    options = _options(e, d.get("options") or {}, actor)
    blend = e.path("blend", d.get("blend"))
    rigs = _rigs(e, d.get("rigs"), d.get("prior"), options)
    out = d.get("output_dir")
    take_dir = (e.manifest.parent / out).resolve() if isinstance(out, str) and out else output_dir / name
    if out is not None and not isinstance(out, str):
        raise e.error("output_dir", f"expected a folder path, got {out!r}")
    job = Job(name, e.where, rigs, take_dir, video, landmarks, e.path("camera", d.get("camera")),
              e.path("aam", d.get("aam")), blend, actor, options, tuple(dict.fromkeys(outputs)),
              _frame_list(e, d.get("neutral_frames")), e.path("rest_take", d.get("rest_take"), "any"),
              _frame_list(e, d.get("rest_frames"), "rest_frames"))
    if job.rest_take is not None and job.neutral_frames is not None:
        raise e.error("rest_take", "'neutral_frames' marks the take's own rest and 'rest_take' takes it from "
                      "another take; give one of them")
    if job.rest_frames is not None and job.rest_take is None:
        raise e.error("rest_frames", "marks the rest take's frames at rest; give the take as 'rest_take'")
    if kind == "blender" and job.writes("blender"):
        _check_for_blender(e, job)
    return job


def _frame_list(e: _Entry, value, field_name: str = "neutral_frames") -> str | None:
    """A take's frame list field (its neutral frames, its rest take's ``rest_frames``) as flag text
    (a list of frame numbers or ``"0-15, 240"``), checked."""
    from ..options import parse_frame_list

    if value is None or value == "":
        return None
    if isinstance(value, list) and all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        value = ",".join(map(str, value))
    if not isinstance(value, (str, int)) or isinstance(value, bool):
        raise e.error(field_name, f"{value!r}: frame numbers, e.g. [0, 1, 2] or \"0-15, 240\"")
    try:
        parse_frame_list(str(value), field_name)
    except FacecapError as exc:
        raise e.error(field_name, str(exc)) from None
    return str(value)


def _rigs(e: _Entry, value, prior, options: dict) -> tuple[RigSpec, ...]:
    if isinstance(value, (str, dict)):
        value = [value]
    if not isinstance(value, list) or not value:
        raise e.error("rigs", "give one or more rigs: a path or {\"rig\": …, \"landmark_vertices\": …}")
    rigs, names = [], set()
    for item in value:
        item = {"rig": item} if isinstance(item, str) else item
        if not isinstance(item, dict) or set(item) - set(RIG_FIELDS):
            raise e.error("rigs", f"{item!r}: a rig is a path or an object with {', '.join(RIG_FIELDS)}")
        path = e.path("rigs", item.get("rig"), "any")
        if path is None and not item.get("object"):
            raise e.error("rigs", f"{item!r}: give the rig's 'rig' path (or its Blender 'object')")
        name = item.get("name") or (path.stem if path is not None else item["object"])
        if not _NAME.match(str(name)) or name in names:
            raise e.error("rigs", f"rig name {name!r}: letters, digits, '.', '_', '-', unique in the take "
                                  "(it names the rig's output files)")
        names.add(name)
        rigs.append(RigSpec(str(name), path, e.path("landmark_vertices", item.get("landmark_vertices")),
                            _prior(e, item.get("prior", prior), options), item.get("object")))
    return tuple(rigs)


def _prior(e: _Entry, value, options: dict) -> str:
    if value in (None, ""):
        raise e.error("prior", "give a trained prior .npz, 'ridge' (needs no training) or 'none' "
                               "(plain bounded fit); for all rigs or per rig")
    if value in PRIOR_WORDS:
        method = options.get("prior_method")
        if value == "none" and ({"prior_method", "prior_lambda"} & set(options)):
            raise e.error("prior", "'none' is the plain fit; options prior_method / prior_lambda need a prior")
        if value == "ridge" and method not in (None, "ridge"):
            raise e.error("prior", f"options prior_method {method!r} needs a trained prior .npz")
        return value
    path = (e.manifest.parent / str(value)).resolve()
    if not path.is_file():
        raise e.error("prior", f"{value!r} is not a file; give a trained prior .npz, 'ridge' or 'none'")
    return str(path)


def _options(e: _Entry, options, actor: str) -> dict:
    """Capture settings by field name, typed and checked by :class:`~solver.settings.CaptureSettings`."""
    from ..options import OPTIONS, check_settings, field_type
    from ..settings import CaptureSettings

    if not isinstance(options, dict):
        raise e.error("options", "an object of capture settings, e.g. {\"jaw_mode\": \"fixed\"}")
    known = {o.field for o in OPTIONS}
    out = {}
    for key, value in options.items():
        if key not in known:
            raise e.error("options", f"unknown capture setting {key!r} (see 'python -m solver solve --help'; "
                                     "use _ for -)")
        out[key] = _typed(e, key, value, field_type(key))
    if "actor_calibration" in out and out["actor_calibration"] != actor and actor != "off":
        raise e.error("options", "actor_calibration contradicts the take's 'actor'; give one of them")
    if actor != "off":
        out["actor_calibration"] = actor
    try:   # checked as solve checks its flags, so a bad value fails here, not when its take runs
        check_settings(dataclasses.replace(CaptureSettings(), **out))
    except FacecapError as exc:
        raise e.error("options", str(exc)) from None
    return out


def _typed(e: _Entry, key: str, value, kind: type):
    if kind is bool:
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0", "yes", "no"):
            return value.lower() in ("true", "1", "yes")
        if isinstance(value, bool):
            return value
    elif kind is str and isinstance(value, str):
        return value
    elif kind in (int, float) and not isinstance(value, bool):
        try:
            number = kind(value)
        except (TypeError, ValueError):
            pass
        else:
            if kind is float or float(value) == number:
                return number
    raise e.error("options", f"{key}: {value!r} is not a {kind.__name__}")


def option_flags(options: dict, skip: tuple[str, ...] = ()) -> list[str]:
    """The command-line flags of a take's ``options`` (as ``solve`` and the batch take them)."""
    from ..options import field_type, option

    argv: list[str] = []
    for name, value in options.items():
        if name in skip or value is None:
            continue
        flag = option(name).cli_flag
        if field_type(name) is bool:
            argv.append(flag if value else "--no-" + flag[2:])
        else:
            argv += [flag, str(value)]
    return argv


def _check_for_blender(e: _Entry, job: Job) -> None:
    if job.video is None:
        raise e.error("video", "the Blender batch needs the take's video (its Movie Clip); "
                               "the landmark file then replaces detection")
    folders = [r for r in job.rigs if r.object is None]
    for r in folders:
        if r.rig is None or not r.rig.is_dir():
            raise e.error("rigs", f"rig {r.name}: the Blender batch bakes onto an 'object' in 'blend' "
                                  "or imports an OBJ-set folder; a rig .npz cannot be imported")
        if r.landmark_vertices is None:
            raise e.error("landmark_vertices", f"rig {r.name}: importing an OBJ-set folder needs its "
                                               "68 landmark vertex indices")
    if len(folders) > 1:
        raise e.error("rigs", "the Blender batch imports one OBJ-set folder per take; give the others "
                              "as 'object's in 'blend'")
    if any(r.object for r in job.rigs) and job.blend is None:
        raise e.error("blend", "rigs with an 'object' need the take's 'blend' file")
    priors = {r.prior for r in job.rigs}
    if len(priors) > 1 and priors & set(PRIOR_WORDS):
        raise e.error("prior", "the Blender batch takes one prior word ('ridge', 'none') for all rigs or a "
                               ".npz per rig; do not mix them")
