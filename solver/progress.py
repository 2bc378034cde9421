"""The vocabulary of long work: step generators and progress callbacks.

A *step generator* yields :class:`Progress` and returns its result (``StopIteration.value``);
:func:`run_steps` drives one to the end, Blender's modal operators a few steps per timer tick, and
closing it half-way (cancel) leaves no trace. :class:`Cancelled` says the user stopped it.

A long plain function instead takes an optional ``progress(fraction 0..1, message)`` keyword
and calls it at natural step boundaries
(a tracker pass every few frames, a joint iteration, an NRICP stiffness step, a transferred
shape). A caller may raise from the callback to stop the work (the add-on's worker thread raises
:class:`Cancelled` there); the callback never changes results.

>>> seen = []
>>> part = span(lambda f, m: seen.append((round(f, 2), m)), 0.5, 1.0)
>>> part(0.5, "half of the second half")
>>> seen
[(0.75, 'half of the second half')]
>>> span(None, 0.0, 0.5)(0.3, "nobody listens")     # no callback: a no-op
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Generator

from .errors import FacecapError

#: ``progress(fraction, message)``: fraction of the whole call done (0..1), a short message
ProgressCallback = Callable[[float, str], None]


class Cancelled(FacecapError):
    """The user cancelled a running job; nothing was written."""


@dataclass
class Progress:
    """One step done: ``done`` of ``total`` (total 0 when unknown) and a short message."""

    done: int
    total: int
    message: str = ""

    @property
    def fraction(self) -> float:
        return min(1.0, self.done / self.total) if self.total else 0.0


def run_steps(gen: Generator, on_progress: Callable[[Progress], None] | None = None,
              cancel: Callable[[], bool] | None = None):
    """Drive a step generator to the end and return its result.

    ``on_progress`` sees every :class:`Progress`; when ``cancel()`` turns true the generator is
    closed and :class:`Cancelled` raised.
    """
    while True:
        try:
            p = next(gen)
        except StopIteration as stop:
            return stop.value
        if on_progress is not None:
            on_progress(p)
        if cancel is not None and cancel():
            gen.close()
            raise Cancelled("cancelled: nothing was written")


def span(progress: ProgressCallback | None, start: float, end: float) -> ProgressCallback:
    """A callback mapping a part's own 0..1 onto ``start..end`` of ``progress`` (no-op if None)."""
    if progress is None:
        return lambda fraction, message="": None

    def part(fraction: float, message: str = "") -> None:
        f = min(max(float(fraction), 0.0), 1.0)
        progress(start + (end - start) * f, message)
    return part


def notify(progress: ProgressCallback | None, fraction: float, message: str = "") -> None:
    """Call ``progress`` if there is one."""
    if progress is not None:
        progress(float(fraction), message)


def threaded_steps(work, label: str):
    """A step generator around one long, bpy-free solver call ``work(report)``: it runs in a worker
    thread while the generator yields :class:`Progress` (so a modal operator shows a bar and Esc
    works) and returns its result. ``report(fraction, message)`` is handed to ``work`` as its
    progress callback; once the job is cancelled (the generator closed) it raises
    :class:`Cancelled` in the worker, which stops at its next report. ``execute``
    (background mode) drives the same generator to the end; so does the capture session for its
    actor fit (:meth:`solver.session.CaptureSession.steps`)."""
    import threading

    state = {"fraction": 0.0, "message": label, "result": None, "error": None}
    cancelled = threading.Event()

    def report(fraction: float, message: str = "") -> None:
        if cancelled.is_set():
            raise Cancelled("cancelled: nothing was written")
        state["fraction"], state["message"] = float(fraction), message or label

    def run() -> None:
        try:
            state["result"] = work(report)
        except BaseException as exc:      # noqa: BLE001 - re-raised in the generator's thread
            state["error"] = exc

    worker = threading.Thread(target=run, name=f"facecap: {label}", daemon=True)
    worker.start()
    try:
        while worker.is_alive():
            worker.join(0.05)
            yield Progress(int(1000 * state["fraction"]), 1000, state["message"])
    finally:
        if worker.is_alive():             # closed early: cancel, and let the worker stop itself
            cancelled.set()
    if state["error"] is not None:
        raise state["error"]
    return state["result"]
