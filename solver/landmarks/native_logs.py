"""Keep the native libraries' log lines (MediaPipe, TFLite, OpenCV, FFmpeg) off a command's stderr.

MediaPipe's C++ core logs through absl (``W0000 00:00:… inference_feedback_manager.cc:114] …``), TFLite
prints ``INFO: Created TensorFlow Lite XNNPACK delegate for CPU.``; on a terminal these read like
crashes although nothing is wrong. The command line and the batch call :func:`quiet_native_logs`
first:

* it sets the libraries' own log levels where they have one, before they load (environment
  variables that are already set are left alone): ``GLOG_minloglevel`` and ``TF_CPP_MIN_LOG_LEVEL``
  (builds that log through glog / TensorFlow), ``OPENCV_LOG_LEVEL`` and ``OPENCV_FFMPEG_LOGLEVEL``
  (OpenCV and its FFmpeg reader; ``cv2.setLogLevel`` when OpenCV is already loaded);
* MediaPipe's wheels (0.10.x) link absl's logging statically and export no way to set its level
  (its graph threads also log on their own, between calls), so while a MediaPipe source is open
  (:func:`hold_native_filter` … :func:`release_native_filter`) the process's stderr runs through a
  pipe and a thread forwards every line but absl's ``I…``/``W…`` lines and TFLite's ``INFO:``
  lines as it arrives (errors, ``E…``/``F…``, and anything else pass through unchanged; a line
  still in the pipe when the process is killed by a signal is lost).

``FACECAP_NATIVE_LOGS=1`` keeps everything (for debugging a native library). Outside the command
line and the batch (in Blender, in a user's script) nothing is changed.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import re
import sys
import threading

KEEP_ENV = "FACECAP_NATIVE_LOGS"
LEVELS = {
    "GLOG_minloglevel": "2",          # glog: errors only
    "TF_CPP_MIN_LOG_LEVEL": "2",      # TensorFlow / TFLite builds that read it: errors only
    "OPENCV_LOG_LEVEL": "ERROR",
    "OPENCV_FFMPEG_LOGLEVEL": "-8",   # AV_LOG_QUIET: "moov atom not found" & co.; facecap says what is wrong
}
#: Lines of native noise: absl/glog info and warning lines, TFLite's INFO lines, absl's notice
#: that it logs to stderr before InitializeLog.
NOISE = re.compile(rb"^(?:[IW]\d{4} \d\d:\d\d:\d+\.\d+\s+\d+ [^\]]*\] |INFO: |WARNING: All log messages before "
                   rb"absl::InitializeLog\(\))")

_state = {"quiet": False}
_lock = threading.RLock()


def quiet_native_logs() -> bool:
    """Turn the native libraries' log lines off for this process (see the module docstring);
    returns False (and changes nothing) when ``FACECAP_NATIVE_LOGS`` is set."""
    if os.environ.get(KEEP_ENV, "").strip() not in ("", "0"):
        return False
    for name, value in LEVELS.items():
        os.environ.setdefault(name, value)
    cv2 = sys.modules.get("cv2")
    if cv2 is not None and hasattr(cv2, "setLogLevel"):
        cv2.setLogLevel(2)            # already loaded: its environment variable was read
    _state["quiet"] = True
    return True


def quiet_python_logging() -> None:
    """absl's Python logging (imported by MediaPipe) to errors only, when quiet."""
    absl_logging = sys.modules.get("absl.logging")
    if _state["quiet"] and absl_logging is not None:
        absl_logging.set_verbosity(absl_logging.ERROR)


def drop_noise(data: bytes) -> bytes:
    """``data`` (C-level stderr output) without its :data:`NOISE` lines.

    >>> drop_noise(b"INFO: Created TensorFlow Lite XNNPACK delegate for CPU.\\n"
    ...            b"W0000 00:00:1797778879.178056   10177 inference_feedback_manager.cc:114] Feedback\\n"
    ...            b"E0000 00:00:1797778879.2   10177 graph.cc:1] a real error\\n")
    b'E0000 00:00:1797778879.2   10177 graph.cc:1] a real error\\n'
    """
    return b"".join(line for line in data.splitlines(keepends=True) if not NOISE.match(line))


class _Pump:
    """The process's stderr (file descriptor 2) through a pipe; a thread writes all but the noise
    to the real stderr as it arrives (a partial line as soon as it cannot be noise: progress bars
    stay live)."""

    def __init__(self) -> None:
        sys.stderr.flush()
        self.saved = os.dup(2)
        read, write = os.pipe()
        os.dup2(write, 2)
        os.close(write)
        self.read = read
        self.thread = threading.Thread(target=self._run, name="facecap-native-stderr", daemon=True)
        self.thread.start()

    def _run(self) -> None:
        pending = b""
        while True:
            chunk = os.read(self.read, 65536)
            if not chunk:
                break
            lines = (pending + chunk).split(b"\n")
            pending = lines.pop()
            out = drop_noise(b"".join(line + b"\n" for line in lines))
            if pending and not pending.startswith((b"I", b"W")):   # cannot start a noise line
                out, pending = out + pending, b""
            if out:
                _write_all(self.saved, out)
        if pending:
            _write_all(self.saved, drop_noise(pending))
        os.close(self.read)

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            sys.stderr.flush()
        os.dup2(self.saved, 2)          # the pipe's last writer is gone: the thread reads the rest, ends
        self.thread.join(timeout=5.0)
        os.close(self.saved)


def _write_all(fd: int, data: bytes) -> None:
    while data:
        data = data[os.write(fd, data):]


_pump: dict = {"pump": None, "users": 0}


def hold_native_filter() -> bool:
    """Start filtering the native noise out of stderr (:func:`drop_noise`) until as many
    :func:`release_native_filter` calls; returns False (and does nothing) unless
    :func:`quiet_native_logs` was called. The MediaPipe sources hold it from their creation to their
    ``close()``: MediaPipe's graph threads log on their own, between and after its calls."""
    if not _state["quiet"]:
        return False
    with _lock:
        if _pump["pump"] is None:
            try:
                _pump["pump"] = _Pump()
            except (OSError, ValueError, AttributeError):   # no usable file descriptor 2
                return False
            atexit.register(_stop_pump)
        _pump["users"] += 1
    return True


def release_native_filter() -> None:
    """Give back one hold of the stderr filter (:func:`hold_native_filter`); the last one stops it."""
    with _lock:
        _pump["users"] = max(0, _pump["users"] - 1)
        if _pump["users"] == 0:
            _stop_pump()


def _stop_pump() -> None:
    with _lock:
        pump, _pump["pump"] = _pump["pump"], None
        if pump is not None:
            pump.stop()

