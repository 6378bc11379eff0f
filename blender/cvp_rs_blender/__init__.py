"""cvp-rs for Blender: mark feature pairs on a rigged source and a static target, transfer, and
get the target as an animated armature (View3D → sidebar → cvp-rs).

The pure logic (``pairs``, ``spaces``) imports without Blender; ``register`` pulls in the bpy
parts (``ops``, ``ui``) only when Blender enables the add-on.
"""

from __future__ import annotations

_modules: list = []


def register() -> None:
    from . import ops, ui

    _modules[:] = [ops, ui]
    for m in _modules:
        m.register()


def unregister() -> None:
    for m in reversed(_modules):
        m.unregister()
    _modules.clear()
