"""Sub-commands of ``python -m solver``; each module has ``register(subparsers)``.

What several commands (and the batch, ``facecap_addon/batch.py``) share lives here:
:func:`add_rig_arguments` (``--rig``, ``--landmark-vertices``), :func:`add_version_argument`
(``--version``) and :func:`plain_formatter`, the help formatter that prints the docstring-built
help texts as plain text.
"""

from __future__ import annotations

import argparse
import functools
import re


def add_rig_arguments(parser: argparse.ArgumentParser, rig_help: str = "rig: OBJ-set folder or rig .npz",
                      landmark_help: str = "JSON with the rig's 68 landmark vertex indices (iBUG order)",
                      finds_landmarks: bool = False) -> None:
    """Add the rig flags every rig-reading command takes: ``--rig`` (required) and ``--landmark-vertices``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    rig_help, landmark_help : str
        What the flags mean for this command (e.g. "the template rig" for ``fit-actor``).
    finds_landmarks : bool
        The command reads the rig folder's own landmark file when the flag is not given
        (:func:`landmark_vertices_arg`); the help says so.

    Examples
    --------
    >>> p = argparse.ArgumentParser()
    >>> add_rig_arguments(p)
    >>> p.parse_args(["--rig", "ict/"]).landmark_vertices is None
    True
    """
    parser.add_argument("--rig", required=True, help=rig_help)
    if finds_landmarks:
        landmark_help += " (default: the rig folder's vertex_indices.json or landmark_vertices.json, if any)"
    parser.add_argument("--landmark-vertices", help=landmark_help)


def version_text() -> str:
    """``facecap <version>``, the version written once, in :data:`solver.__version__`."""
    from .. import __version__

    return f"facecap {__version__}"


def add_version_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--version`` (prints :func:`version_text` and exits 0)."""
    parser.add_argument("--version", action="version", version=version_text(),
                        help="print facecap's version and exit")


# reST inline markup the help texts inherit from docstrings, in the order it is undone.
_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`([^`<]*?)\s*(?:<[^`>]*>)?`")     # :func:`x`, :class:`t <x>`
_LITERAL = re.compile(r"``(.+?)``")
_INTERPRETED = re.compile(r"(?<![\w`])`([^`\s](?:[^`]*[^`\s])?)`(?![\w`])")   # `x`
_STRONG = re.compile(r"(?<![\w*])\*\*(\S(?:.*?\S)?)\*\*(?![\w*])")
_EMPHASIS = re.compile(r"(?<![\w*/\\])\*([^\s*](?:[^*]*[^\s*])?)\*(?![\w*])")
_LITERAL_BLOCK = re.compile(r"(?<=\S)::$", re.MULTILINE)                    # "Layout::" → "Layout:"


def plain_text(text: str) -> str:
    """reST inline markup of a docstring as plain text, for ``--help``.

    ``:func:`~solver.x.f``` → ``f``, ``:mod:`solver.x``` → ``solver.x``, ````--rig```` → ``--rig``,
    ``**60**`` → ``60``, ``*mirrored*`` → ``mirrored``, a paragraph's closing ``::`` → ``:``.

    >>> plain_text("see :func:`~solver.retarget.livelink.write_livelink_csv` and ``--format llf``::")
    'see write_livelink_csv and --format llf:'
    >>> plain_text("**60 per second**, *not* expressions/*.obj")
    '60 per second, not expressions/*.obj'
    """
    def role(m: re.Match) -> str:
        target = m.group(1)
        return target.split(".")[-1] if target.startswith("~") else target

    text = _ROLE.sub(role, text)
    text = _LITERAL.sub(r"\1", text)
    text = _INTERPRETED.sub(r"\1", text)
    text = _STRONG.sub(r"\1", text)
    text = _EMPHASIS.sub(r"\1", text)
    return _LITERAL_BLOCK.sub(":", text)


class _PlainText:
    """Mixin for an argparse formatter: descriptions, epilogs and option help as plain text."""

    def _format_text(self, text):
        return super()._format_text(plain_text(text))

    def _expand_help(self, action):
        return plain_text(super()._expand_help(action))


@functools.lru_cache(maxsize=None)
def plain_formatter(base: type = argparse.HelpFormatter) -> type:
    """``base`` (an argparse formatter class) printing every help text through :func:`plain_text`.

    >>> p = argparse.ArgumentParser(description="uses ``--rig``", formatter_class=plain_formatter())
    >>> "``" in p.format_help()
    False
    """
    if issubclass(base, _PlainText):
        return base
    return type(f"Plain{base.__name__}", (_PlainText, base), {})


def use_plain_help(parser: argparse.ArgumentParser) -> None:
    """Give ``parser`` and all its sub-command parsers :func:`plain_formatter` (each keeps its own
    layout: raw or wrapped descriptions)."""
    parser.formatter_class = plain_formatter(parser.formatter_class)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                use_plain_help(sub)


def landmark_vertices_arg(args: argparse.Namespace, quiet: bool = False):
    """``--landmark-vertices``, else the landmark file inside the ``--rig`` folder (ICT-FaceKit's
    ``vertex_indices.json``; :func:`solver.rig.find_landmark_file`), said in one line unless
    ``quiet``; None when neither is there.

    >>> landmark_vertices_arg(argparse.Namespace(rig="no/such/rig", landmark_vertices=None)) is None
    True
    """
    from ..rig import find_landmark_file

    if args.landmark_vertices is not None:
        return args.landmark_vertices
    found = find_landmark_file(args.rig)
    if found is not None and not quiet:
        print(f"landmark vertices: {found} (in the rig folder; --landmark-vertices to choose others)")
    return found
