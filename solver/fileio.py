"""The solver's files, read and written safely: every input checked before it is opened, every
output written atomically, every output path checked before the work starts.

* :func:`check_input_file` — an input must be a regular file (a FIFO would block, ``/dev/zero``
  would never end) no larger than a cap; :func:`read_npz` loads a ``.npz`` member by member with
  the sizes checked first, so a truncated or tampered file is one :class:`InputFileError`, never a
  ``BadZipFile`` traceback or a huge allocation.
* :func:`atomic_path` / :func:`atomic_open` / :func:`atomic_write_text` / :func:`atomic_save_npz` —
  the one atomic writer: a hidden temporary file beside the target, renamed over it with
  ``os.replace`` only when everything was written; on any exception (``KeyboardInterrupt`` and
  ``SystemExit`` included) the temporary file is removed and an existing target is left as it was.
  The result has the permissions of a normally created file (``0o666 & ~umask``, as the .blend
  files Blender saves), not ``mkstemp``'s 0600. A failing write (full disk, read-only folder) is
  an :class:`OutputFileError` naming the file.
* :func:`check_output_path` — before any work: the output is not a folder or a device (nor a name
  ending in ``/``), not one of the inputs, and its folder exists (or can be made) and accepts a file.
* :class:`OutputPlan` — every output of one run (main file and sidecars) checked up front with
  those rules against the inputs and each other, written to a staging folder and renamed into
  place together at the end: all or nothing.
* :func:`interrupts_as_exceptions` — SIGTERM raises :class:`Terminated` (a ``KeyboardInterrupt``)
  so a killed job cleans up exactly like Ctrl-C; the CLI and the batch exit 130 / 143.

>>> import tempfile, os
>>> d = tempfile.mkdtemp(); p = os.path.join(d, "a.txt")
>>> atomic_write_text(p, "hello\\n"); open(p).read(), os.listdir(d)
('hello\\n', ['a.txt'])
"""

from __future__ import annotations

import errno
import os
import signal
import stat
import struct
import sys
import tempfile
import threading
import zipfile
import zlib
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Iterable, Iterator

import numpy as np

from .errors import InputFileError, OutputFileError

#: Size caps of inputs read whole into memory: text files (landmarks, captures, markers, JSON) and
#: ``.npz`` files (rigs, priors, AAMs). A 1-hour 60 fps landmark CSV is ~200 MB.
MAX_TEXT_BYTES = 1 << 30
MAX_NPZ_BYTES = 8 << 30
_PROBE_BYTES = 4096


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C's ``KeyboardInterrupt`` so every cleanup runs (exit code 143)."""


# ================================================================ inputs
def check_input_file(path, what: str, max_bytes: int = MAX_TEXT_BYTES) -> Path:
    """``path`` as a :class:`~pathlib.Path` if it is a regular file of at most ``max_bytes``;
    otherwise an :class:`InputFileError` saying what it is instead (missing, a folder, a FIFO or
    device, too large). ``stat`` never blocks, so a FIFO is refused without being opened."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise InputFileError(f"{path}: {what} not found") from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read {what} ({exc.strerror or exc})") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputFileError(f"{path}: is a folder, expected a {what}")
    if not stat.S_ISREG(st.st_mode):
        kind = "a FIFO (named pipe)" if stat.S_ISFIFO(st.st_mode) else "a device or socket"
        raise InputFileError(f"{path}: is {kind}, not a regular file; save the {what} to a file first")
    if st.st_size > max_bytes:
        raise InputFileError(f"{path}: {st.st_size / 2**20:.0f} MiB is too large for a {what} "
                             f"(at most {max_bytes / 2**20:.0f} MiB)")
    return path


def read_npz(path, what: str, max_bytes: int = MAX_NPZ_BYTES) -> dict[str, np.ndarray]:
    """All arrays of a ``.npz`` as a dict (names without ``.npy``), every problem one
    :class:`InputFileError`: not a zip, truncated, a bad CRC, a member whose header announces
    more data than it holds (checked before anything is allocated), pickled objects."""
    path = check_input_file(path, what, max_bytes)
    out: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                with zf.open(info) as fh:
                    _check_npy_header(fh, info)
                with zf.open(info) as fh:
                    out[name] = np.lib.format.read_array(fh, allow_pickle=False)
                    fh.read()  # reach the member's end: zipfile checks its CRC there
    except InputFileError:
        raise
    except (zipfile.BadZipFile, zipfile.LargeZipFile, zlib.error, EOFError, OSError, ValueError,
            KeyError, NotImplementedError, RuntimeError, struct.error, MemoryError, OverflowError,
            TypeError, UnicodeError) as exc:
        raise InputFileError(f"{path}: not a readable {what} .npz (damaged or truncated: {exc}); "
                             "write it again") from None
    return out


def scalar(array):
    """The one value of a size-1 array from :func:`read_npz` as a Python scalar (``ValueError``
    otherwise, e.g. for an empty or longer array where a loader expects one number)."""
    a = np.asarray(array)
    if a.size != 1:
        raise ValueError(f"expected one value, found an array of shape {a.shape}")
    return a.reshape(()).item()


def _check_npy_header(fh: IO[bytes], info: zipfile.ZipInfo) -> None:
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        shape, _fortran, dtype = np.lib.format.read_array_header_1_0(fh)
    elif version == (2, 0):
        shape, _fortran, dtype = np.lib.format.read_array_header_2_0(fh)
    else:
        shape, _fortran, dtype = np.lib.format._read_array_header(fh, version)
    if dtype.hasobject:
        raise ValueError(f"member {info.filename} holds Python objects (pickles are never loaded)")
    n_bytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
    if n_bytes > info.file_size:
        raise ValueError(f"member {info.filename} announces {n_bytes} bytes but holds {info.file_size}")


# ================================================================ outputs
def _umask() -> int:
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # no /proc: the classic read-and-restore (not thread-safe, rarely reached)
    os.umask(mask)
    return mask


def _final_mode() -> int:
    return 0o666 & ~_umask()  # what open(path, "w") gives a new file; mkstemp's 0600 would stay


def _cannot_write(target: Path, exc: OSError) -> OutputFileError:
    reason = exc.strerror or str(exc)
    hint = {errno.ENOSPC: "free some space or write elsewhere", errno.EDQUOT: "free some space",
            errno.EROFS: "the folder is on a read-only file system; write elsewhere",
            errno.EACCES: "you may not write in that folder; write elsewhere",
            errno.EPERM: "you may not write in that folder; write elsewhere"}.get(exc.errno,
                                                                               "check the path")
    return OutputFileError(f"{target}: cannot write ({reason}); {hint}")


@contextmanager
def atomic_path(path, suffix: str | None = None, fsync: bool = False) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed over ``path`` when the block ends
    without an exception, removed otherwise (``path`` untouched). ``suffix`` (default: the
    target's) matters to writers that choose the format by the name (``cv2.imwrite``,
    ``np.savez``). ``fsync`` flushes the file and its folder to disk before returning."""
    target = Path(path)
    suffix = target.suffix if suffix is None else suffix
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp" + suffix, dir=target.parent)
        os.close(fd)
    except OSError as exc:
        raise _cannot_write(target, exc) from None
    tmp = Path(name)
    try:
        yield tmp
        try:
            if fsync:
                with open(tmp, "rb+") as fh:
                    os.fsync(fh.fileno())
            os.chmod(tmp, _final_mode())
            os.replace(tmp, target)
            if fsync:
                _fsync_dir(target.parent)
        except OSError as exc:
            raise _cannot_write(target, exc) from None
    finally:
        tmp.unlink(missing_ok=True)


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextmanager
def atomic_open(path, binary: bool = False, fsync: bool = False) -> Iterator[IO]:
    """An open file (text: UTF-8, ``\\n`` line ends; or binary) whose content replaces ``path``
    atomically when the block ends without an exception (see :func:`atomic_path`)."""
    target = Path(path)
    with atomic_path(target, fsync=fsync) as tmp:
        fh = open(tmp, "wb") if binary else open(tmp, "w", encoding="utf-8", newline="")
        try:
            yield fh
        finally:
            try:
                fh.close()
            except OSError as exc:
                raise _cannot_write(target, exc) from None


def atomic_write_bytes(path, data: bytes, fsync: bool = False) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_path`)."""
    with atomic_open(path, binary=True, fsync=fsync) as fh:
        try:
            fh.write(data)
        except OSError as exc:
            raise _cannot_write(Path(path), exc) from None


def atomic_write_text(path, text: str, fsync: bool = False) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (see :func:`atomic_path`)."""
    atomic_write_bytes(path, text.encode("utf-8"), fsync)


def atomic_save_npz(path, fsync: bool = False, **arrays) -> None:
    """``np.savez`` to ``path`` atomically (see :func:`atomic_path`)."""
    with atomic_path(path, suffix=".npz", fsync=fsync) as tmp:
        try:
            np.savez(tmp, **arrays)
        except OSError as exc:
            raise _cannot_write(Path(path), exc) from None


#: Image files an image-sequence folder is read from (:class:`solver.landmarks.video.VideoReader`,
#: the checkerboard photos of ``calibrate --images``).
IMAGE_EXTENSIONS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm")
#: Mesh files an OBJ-set folder is read from (:func:`solver.rig.find_obj_set`).
OBJ_SUFFIXES = (".obj", ".obj.xz")


def obj_stem(name: str) -> str:
    """A mesh file's name without its :data:`OBJ_SUFFIXES` (any case): ``"jawOpen.OBJ.xz"`` → ``"jawOpen"``."""
    for suffix in OBJ_SUFFIXES:
        if name.lower().endswith(suffix):
            return name[: -len(suffix)]
    return name


#: What facecap reads from an input folder: an image sequence's frames and an OBJ set's meshes
#: (the folder and its ``expressions/``).
FOLDER_INPUT_SUFFIXES = IMAGE_EXTENSIONS + OBJ_SUFFIXES


def _read_from_folder(path: Path, folder) -> bool:
    """Whether an input folder's reader would read ``path`` (or does: an output there replaces a
    frame or a mesh, or joins them next time)."""
    if not (os.path.isdir(folder) and path.name.lower().endswith(FOLDER_INPUT_SUFFIXES)):
        return False
    parent, root = os.path.realpath(path.parent), os.path.realpath(folder)
    return parent in (root, os.path.join(root, "expressions"))


def check_output_path(path, inputs: Iterable = (), what: str = "--out",
                      suffixes: Iterable[str] | None = None, probe: bool = True) -> Path:
    """Check an output path before the work starts; returns it as a :class:`~pathlib.Path`.

    Refused, each with a message saying how to fix it: a suffix not in ``suffixes``; an existing
    folder, device or read-only file of that name; the same file as one of ``inputs`` (compared
    with ``os.path.samefile`` where both exist, so links and other spellings are caught, else by
    resolved path, so two outputs of one command cannot collide either); an image or OBJ where an
    input folder's frames or meshes are read (:data:`FOLDER_INPUT_SUFFIXES`); a
    folder that cannot be made or does not accept a new file (a probe file is written, flushed to
    disk and removed, so read-only and full file systems are found now, not after the solve;
    ``probe=False`` skips that for a folder already probed).
    """
    text = os.fspath(path)
    path = Path(path)
    label = f"{what} {text}"
    if text.endswith(("/", os.sep)) or (os.altsep and text.endswith(os.altsep)):
        raise OutputFileError(f"{label}: ends in a path separator, so it names a folder; give a file "
                              f"name (e.g. {text}{'out' + (next(iter(suffixes)) if suffixes else '.csv')})")
    if text in ("", ".", ".."):
        raise OutputFileError(f"{label}: give a file name")
    allowed = [s.lower() for s in suffixes] if suffixes else None
    if allowed and path.suffix.lower() not in allowed:
        raise OutputFileError(f"{label}: use a name ending in {' or '.join(allowed)}")
    if path.is_dir():
        raise OutputFileError(f"{label}: is a folder; give a file name")
    if path.exists() and not path.is_file():
        raise OutputFileError(f"{label}: exists and is not a regular file (a device or FIFO); "
                              "give another name")
    for inp in inputs:
        if inp is None or inp == "":
            continue
        both = path.exists() and os.path.exists(inp)
        if os.path.samefile(path, inp) if both else os.path.realpath(path) == os.path.realpath(inp):
            raise OutputFileError(f"{label}: is also an input or another output ({inp}); outputs never "
                                  "replace inputs, choose another output name")
        if _read_from_folder(path, inp):
            raise OutputFileError(f"{label}: is in the input folder {inp} and named like the files read from "
                                  "it (its images or OBJs), so it would replace one or be read with them; "
                                  "write it to another folder")
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputFileError(f"{label}: the file is read-only; make it writable or choose another name")
    folder = path.parent
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise OutputFileError(f"{label}: {folder} is a file, not a folder")
    if probe:
        _probe_folder(folder, label)
    return path


def _probe_folder(folder: Path, label: str) -> None:
    try:
        fd, name = tempfile.mkstemp(prefix=".facecap-probe.", dir=folder)
    except OSError as exc:
        raise OutputFileError(f"{label}: cannot create files in {folder} ({exc.strerror or exc}); "
                              "write elsewhere") from None
    try:
        os.write(fd, b"\0" * _PROBE_BYTES)
        os.fsync(fd)
    except OSError as exc:
        raise OutputFileError(f"{label}: cannot write in {folder} ({exc.strerror or exc}); "
                              "free some space or write elsewhere") from None
    finally:
        os.close(fd)
        Path(name).unlink(missing_ok=True)


class OutputPlan:
    """Every file one run writes, checked before the work starts and written all or nothing.

    :meth:`add` checks a path with the rules of :func:`check_output_path` against the run's
    inputs *and every output added before it* (so a sidecar can neither replace an input, e.g.
    ``solve --landmarks w.quality.csv --out w.csv``, nor another output), and, with ``within``,
    that it stays inside that folder (a take name ``../x`` cannot write outside it).

    Inside ``with plan:`` writers write to :meth:`staged` paths: the same file names in a hidden
    staging folder beside each target (same file system, so suffix- and name-based writers and
    sidecars derived from a name all work). When the block ends without an exception every staged
    file is renamed over its target; on any exception (Ctrl-C and SIGTERM included) the staging
    folders, and any folder the plan made, are removed and every old output is left as it was.
    Ctrl-C and SIGTERM are held back during the renames, so a run ends with either all its new
    outputs or none. Planned outputs a run did not produce (no quality plot, nothing baked) are
    simply not written.

    >>> import tempfile, os
    >>> d = tempfile.mkdtemp(); plan = OutputPlan(inputs=[])
    >>> a = plan.add(os.path.join(d, "a.txt")); b = plan.add(os.path.join(d, "b.txt"), "--report")
    >>> with plan:
    ...     atomic_write_text(plan.staged(a), "A"); atomic_write_text(plan.staged(b), "B")
    >>> sorted(os.listdir(d))
    ['a.txt', 'b.txt']
    """

    def __init__(self, inputs: Iterable = ()) -> None:
        self.inputs = [os.fspath(p) for p in inputs if p not in (None, "")]
        self.outputs: list[Path] = []
        self._stages: dict[Path, Path] = {}     # target folder → its staging folder
        self._made: list[Path] = []             # folders the plan created (removed if left empty)
        self._probed: set[Path] = set()
        self.written: list[Path] = []

    def add(self, path, what: str = "--out", suffixes: Iterable[str] | None = None,
            within=None) -> Path:
        """Check ``path`` (see the class) and plan it; returns it as an absolute :class:`Path`."""
        if within is not None:
            root = Path(os.path.realpath(within))
            full = Path(os.path.realpath(path))
            if full != root and root not in full.parents:
                raise OutputFileError(f"{what} {path}: lies outside the output folder {within}; use a "
                                      "plain name (no '..' or absolute path)")
        folder = Path(os.path.abspath(path)).parent
        checked = check_output_path(path, [*self.inputs, *self.outputs], what, suffixes,
                                    probe=folder not in self._probed)
        self._probed.add(folder)        # one probe write per folder (an OBJ set has dozens of files)
        target = Path(os.path.abspath(checked))
        self.outputs.append(target)
        return target

    def staged(self, path) -> Path:
        """Where to write the planned output ``path`` inside the ``with`` block."""
        target = Path(os.path.abspath(path))
        if target not in self.outputs:
            raise KeyError(f"{path} is not a planned output")
        folder = target.parent
        if folder not in self._stages:
            self._make_folder(folder)
            try:
                self._stages[folder] = Path(tempfile.mkdtemp(prefix=".facecap-stage.", dir=folder))
            except OSError as exc:
                raise _cannot_write(target, exc) from None
        return self._stages[folder] / target.name

    def _make_folder(self, folder: Path) -> None:
        missing = []
        probe = folder
        while not probe.exists():
            missing.append(probe)
            probe = probe.parent
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _cannot_write(folder, exc) from None
        self._made.extend(reversed(missing))

    def __enter__(self) -> "OutputPlan":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self.commit()
        finally:
            self.discard()

    def commit(self) -> list[Path]:
        """Rename every staged file over its target (signals held back meanwhile); returns them."""
        ready = [t for t in self.outputs if t.parent in self._stages and (self._stages[t.parent] / t.name).exists()]
        with _signals_held():
            for target in ready:
                try:
                    os.replace(self._stages[target.parent] / target.name, target)
                except OSError as exc:
                    kept = f"; already written: {', '.join(map(str, self.written))}" if self.written else ""
                    raise OutputFileError(f"{target}: cannot write ({exc.strerror or exc}){kept}") from None
                self.written.append(target)
        return list(self.written)

    def discard(self) -> None:
        """Remove the staging folders and the folders the plan made that are still empty."""
        import shutil

        for stage in self._stages.values():
            shutil.rmtree(stage, ignore_errors=True)
        self._stages.clear()
        for folder in reversed(self._made):
            try:
                folder.rmdir()
            except OSError:
                pass
        self._made.clear()


@contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM are delivered only after the block (a few renames) has ended."""
    blockable = hasattr(signal, "pthread_sigmask") and threading.current_thread() is threading.main_thread()
    if blockable:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        if blockable:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)


# ================================================================ signals
@contextmanager
def interrupts_as_exceptions() -> Iterator[None]:
    """Inside the block Ctrl-C raises ``KeyboardInterrupt`` and SIGTERM raises :class:`Terminated`,
    so atomic writers remove their temporary files and old outputs stay intact; one that the code it
    landed in wrapped into another exception leaves the block as itself (:func:`interrupt_behind`).
    Outside the main thread (where Python cannot set handlers) the block runs unchanged."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum, frame):
        raise Terminated()

    try:
        old_term = signal.signal(signal.SIGTERM, on_term)
        old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    except (ValueError, OSError):
        yield
        return
    try:
        yield
    except Exception as exc:
        interrupt = interrupt_behind(exc)
        if interrupt is None:
            raise
        raise type(interrupt)() from None    # a fresh one: the caught one is in this chain
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)


def release_after_interrupt() -> None:
    """After Ctrl-C or SIGTERM, before exiting: free what the interrupted work left behind now,
    while the interpreter is whole, and ignore what third-party finalisers raise meanwhile.

    Otherwise they run during interpreter shutdown and print tracebacks after facecap's one
    "interrupted" line: MediaPipe's Tasks objects do (an ``Image`` interrupted inside its
    ``__init__``, a landmarker whose ``__del__`` runs once its modules are gone;
    ``tests/robustness/test_hostile_inputs.py`` on Python 3.13). The process is about to exit, so nothing
    else is lost by ignoring them."""
    import gc

    sys.unraisablehook = lambda unraisable: None
    gc.collect()


def interrupt_behind(exc: BaseException) -> KeyboardInterrupt | None:
    """The ``KeyboardInterrupt`` (or :class:`Terminated`) ``exc`` is, or was raised from or while
    handling, else None. A signal can land in code that wraps what it raises: Ctrl-C during an import
    whose class body runs ``__set_name__`` comes out as a ``RuntimeError`` caused by the interrupt."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def reraise_interrupt(exc: BaseException) -> None:
    """Raise the Ctrl-C / SIGTERM behind ``exc`` (:func:`interrupt_behind`), if there is one: for an
    ``except Exception`` that handles what it catches (records a failed take, goes on without an
    optional part) and must not swallow an interrupt that the code it landed in wrapped."""
    interrupt = interrupt_behind(exc)
    if interrupt is not None:
        raise interrupt from None


def exit_code(exc: KeyboardInterrupt) -> int:
    """130 for Ctrl-C, 143 for SIGTERM (128 + the signal number, as shells report them)."""
    return 128 + (signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT)


def read_input_text(path, what: str) -> str:
    """Text of a user's input file (UTF-8, BOM allowed); a missing, unreadable, non-regular
    (FIFO, device), oversized or non-text file is an :class:`InputFileError` naming the file and
    ``what`` it should have been (see :func:`check_input_file`)."""
    path = check_input_file(path, what)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError:
        raise InputFileError(f"{path}: not a text file (not UTF-8); expected a {what}") from None
    except MemoryError:
        raise InputFileError(f"{path}: too large to read as a {what}") from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read {what} ({exc.strerror or exc})") from None
    if "\0" in text:
        raise InputFileError(f"{path}: holds binary data (NUL bytes), not a text {what}")
    return text


def read_input_json(path, what: str):
    """Parsed JSON of a user's input file; errors as :func:`read_input_text`, plus the line of a
    JSON syntax error."""
    import json

    text = read_input_text(path, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputFileError(f"{path}: not valid JSON (line {exc.lineno}: {exc.msg})") from None
    except (ValueError, RecursionError) as exc:  # integers of > 4300 digits, absurd nesting
        raise InputFileError(f"{path}: not usable JSON ({type(exc).__name__}: {str(exc)[:80]})") from None
