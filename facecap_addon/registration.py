"""Registering the add-on's classes so that unregistering can never fail.

Blender unregisters an add-on more than once in some runs: a headless ``bpy`` session unregisters
FaceCap from its own exit handler (``facecap_addon.register``'s atexit) and then Blender's exit
disables every add-on again ("Exception in module unregister() … missing bl_rna"). So each module's
``unregister`` only removes what is still registered.
"""

from __future__ import annotations

from typing import Callable, Sequence

import bpy


def is_registered(cls) -> bool:
    """True while ``cls`` is registered with Blender (registering gives the class its own ``bl_rna``)."""
    return "bl_rna" in cls.__dict__


def classes_factory(classes: Sequence[type]) -> tuple[Callable[[], None], Callable[[], None]]:
    """``(register, unregister)`` of ``classes``, as ``bpy.utils.register_classes_factory`` makes
    them, except that ``unregister`` skips classes that are no longer registered (Blender's raises
    on the first one and leaves the rest registered)."""
    register, _unregister_all = bpy.utils.register_classes_factory(tuple(classes))

    def unregister() -> None:
        for cls in reversed(classes):
            if is_registered(cls):
                bpy.utils.unregister_class(cls)

    return register, unregister


def remove_pointer(owner: type, name: str) -> None:
    """``del owner.name`` (a PointerProperty added at register) when it is still there."""
    try:
        delattr(owner, name)
    except (AttributeError, RuntimeError):   # already removed (a second unregister)
        pass
