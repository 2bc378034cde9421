"""Sub-commands of ``python -m solver``; each module has ``register(subparsers)``.

What several commands share lives here: :func:`add_rig_arguments` (``--rig``, ``--landmark-vertices``).
"""

from __future__ import annotations

import argparse


def add_rig_arguments(parser: argparse.ArgumentParser, rig_help: str = "rig: OBJ-set folder or rig .npz",
                      landmark_help: str = "JSON with the rig's 68 landmark vertex indices (iBUG order)") -> None:
    """Add the rig flags every rig-reading command takes: ``--rig`` (required) and ``--landmark-vertices``.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        The command's parser.
    rig_help, landmark_help : str
        What the flags mean for this command (e.g. "the template rig" for ``fit-actor``).

    Examples
    --------
    >>> p = argparse.ArgumentParser()
    >>> add_rig_arguments(p)
    >>> p.parse_args(["--rig", "ict/"]).landmark_vertices is None
    True
    """
    parser.add_argument("--rig", required=True, help=rig_help)
    parser.add_argument("--landmark-vertices", help=landmark_help)
