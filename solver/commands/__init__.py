"""Sub-commands of ``python -m solver``; each module has ``register(subparsers)``.

What several commands share lives here: :func:`add_rig_arguments` (``--rig``, ``--landmark-vertices``).
"""

from __future__ import annotations

import argparse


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
