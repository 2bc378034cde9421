"""Errors that facecap reports to users as one clear line (never a traceback).

One hierarchy, rooted in :class:`FacecapError`: the CLI, the batch and the add-on's operators catch
``FacecapError`` and show its message; anything else is a bug and is reported as such.

* :class:`InputFileError` — a file is missing, unreadable or malformed;
* :class:`OutputFileError` — an output cannot be written (a read-only or full folder, a folder of
  that name, the same file as an input);
* :class:`DependencyError` — an optional package (a landmark model, a reader) is not installed;
* :class:`FacecapWarning` — a problem the work survives, printed as one ``warning: …`` line;
* the add-on adds ``RigError`` (a Blender object cannot be used as a face rig) and the batch
  ``BatchError`` (bad command-line arguments), both subclasses of :class:`FacecapError`.
"""


class FacecapError(Exception):
    """A problem with the user's input: the message says what is wrong and how to fix it."""


class InputFileError(FacecapError):
    """A file is missing, unreadable or malformed."""


class OutputFileError(FacecapError):
    """An output file cannot be written (read-only or full folder, a folder of that name, an input)."""


class DependencyError(FacecapError):
    """An optional package or model that this feature needs is not installed."""


class FacecapWarning(UserWarning):
    """Something the user should know (a prior that matches few shapes, frames rejected): the CLI
    and the batch print it as one ``warning: …`` line on stderr; the work goes on."""


def one_line(text) -> str:
    """``text`` as one printable line: line breaks of any kind (``str.splitlines`` knows eight) and
    other control characters — which a damaged file's header can bring into a message — escaped.

    >>> print(one_line("header 'a\\x0bb'\\nnext"))
    header 'a\\x0bb'\\nnext
    """
    out = []
    for ch in str(text):
        if ch.isprintable() or ch == " ":
            out.append(ch)
        else:
            out.append(ch.encode("unicode_escape").decode("ascii"))
    return "".join(out)


def os_error_line(exc: OSError) -> str:
    """What the file system refused, as one line naming the file (a name too long for the file
    system, a full disk, a path through a file …) and how to go on.

    >>> os_error_line(OSError(36, "File name too long", "/tmp/" + "x" * 300))[:40]
    'File name too long: /tmp/xxxxxxxxxxxxxxx'
    """
    name = exc.filename if exc.filename is not None else ""
    shown = str(name) if len(str(name)) <= 120 else f"{str(name)[:60]}…{str(name)[-40:]}"
    what = exc.strerror or type(exc).__name__
    return one_line(f"{what}: {shown} (check the path and that the disk has room)" if shown else
                    f"{what} (a file could not be read or written; check the paths and the disk)")


def print_warnings_as_lines(prefix: str = "warning: "):
    """A context manager under which every warning is printed as one plain line on stderr: a
    :class:`FacecapWarning` as ``prefix + message`` (each time it is raised), any other (NumPy's,
    a library's) as ``prefix + message (Category)`` as often as Python's filters show it, never
    with the source file, line number and code that Python's default format adds (which reads like
    a crash)."""
    import contextlib
    import sys
    import warnings

    @contextlib.contextmanager
    def manager():
        with warnings.catch_warnings():
            warnings.simplefilter("always", FacecapWarning)
            shown = warnings.showwarning

            def show(message, category, filename, lineno, file=None, line=None):
                text = one_line(message)
                if not issubclass(category, FacecapWarning):
                    text += f" ({category.__name__})"
                print(f"{prefix}{text}", file=sys.stderr if file is None else file, flush=True)
            warnings.showwarning = show
            try:
                yield
            finally:
                warnings.showwarning = shown
    return manager()
