"""Weir Liquid: mark objects, bake with Weir outside Blender's main thread,
play the cache back. Registered in order; exceptions are not swallowed."""
from __future__ import annotations

import bpy

from . import bake_control, operators, panels, playback, preferences, properties

_CLASSES = (*preferences.CLASSES, *operators.CLASSES, *panels.CLASSES)


def register() -> None:
    """Register properties, then preferences, operators and panels, then the handler."""
    properties.register()
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    playback.register()


def unregister() -> None:
    """Stop running bakes and remove everything ``register`` added, in reverse."""
    bake_control.kill_all()
    playback.unregister()
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
    properties.unregister()
