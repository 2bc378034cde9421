"""The manifest's jobs on a Dask ``distributed`` cluster: ``--scheduler tcp://HOST:8786``.

The cluster is started with Dask's own commands (on shared storage that every machine mounts at
the same path, with facecap installed or on ``PYTHONPATH``)::

    dask scheduler --host 0.0.0.0 --port 8786
    dask worker tcp://HOST:8786 --nthreads 2     # on each machine: 2 jobs at a time

Each job is the same task as on one machine (:func:`solver.jobs.runner.launch_job`: the job in a
fresh process that the task waits on), submitted with ``Client.submit`` and collected with
``distributed.as_completed``. A worker that dies mid-job takes its job process with it; the
scheduler gives the task to another worker (up to ``distributed.scheduler.allowed-failures``
deaths, default 3, then the job is recorded as failed), which starts it again from nothing: the
dead attempt left no stamp and no published output. ``distributed`` is imported only here.
"""

from __future__ import annotations

from ..errors import FacecapError, one_line


def _distributed():
    try:
        import distributed
    except ImportError:
        raise FacecapError("--scheduler needs Dask's 'distributed' package: pip install \"facecap[farm]\" "
                           "(or pip install distributed), or run without --scheduler on this machine") from None
    return distributed


def _connect(distributed, address: str, timeout: float):
    """A Dask client of the scheduler at ``address``, or one :class:`FacecapError` within
    ``timeout`` (+ 5 s). Why a thread: ``Client``'s own timeout covers the connection, not the
    handshake, and something that accepts the connection but speaks no Dask (a web server on that
    port) held it for ever (past 120 s); another answer made it allocate exabytes."""
    import threading

    out: dict = {}

    def connect() -> None:
        try:
            out["client"] = distributed.Client(address, timeout=timeout, set_as_default=False)
        except BaseException as exc:   # reported below, in the caller's thread
            out["error"] = exc

    worker = threading.Thread(target=connect, name="facecap-dask-connect", daemon=True)
    worker.start()
    worker.join(timeout + 5.0)
    hint = "start it with 'dask scheduler' (it prints its tcp:// address) and check the address"
    if worker.is_alive():
        raise FacecapError(f"--scheduler {address}: no Dask scheduler answered within {timeout + 5:.0f} s "
                           f"(something else listens there?); {hint}")
    if "error" in out:
        exc = out["error"]
        if isinstance(exc, KeyboardInterrupt):
            raise exc
        raise FacecapError(f"--scheduler {address}: cannot reach the Dask scheduler "
                           f"({type(exc).__name__}: {one_line(str(exc)) or 'no message'}); {hint}") from None
    return out["client"]


class DaskPool:
    """The pool of :func:`solver.jobs.runner.run_jobs` on a running Dask scheduler.

    Parameters
    ----------
    address : str
        ``tcp://HOST:8786``.
    timeout : float
        Seconds to wait for the scheduler before giving up with one error line.
    """

    def __init__(self, address: str, timeout: float = 20.0) -> None:
        distributed = _distributed()
        if "://" not in address:
            raise FacecapError(f"--scheduler {address}: give the scheduler's address as tcp://HOST:8786")
        self.client = _connect(distributed, address, timeout)
        self._as_completed = distributed.as_completed

    def submit(self, fn, *args, key: str | None = None):
        # pure=False: the same job submitted twice (--force) runs twice
        return self.client.submit(fn, *args, key=key, pure=False)

    def as_completed(self, futures):
        return self._as_completed(futures, loop=self.client.loop)

    def close(self) -> None:
        self.client.close()

    def terminate(self) -> None:
        """Ctrl-C of the run: the futures are released, so the scheduler starts no further job;
        the jobs already running finish (Dask cannot stop a running task), each whole and stamped."""

    def n_workers(self) -> int:
        return len(self.client.scheduler_info().get("workers", {}))
