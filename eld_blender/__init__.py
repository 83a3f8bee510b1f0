"""ELD Mocap Cleanup: registration only (the manifest replaces bl_info).

The UI modules are imported in ``register()``, not here, so that ``eld_blender.core`` and
``eld_blender.inference`` import without Blender (training, evaluation and the core tests).
"""


def _modules():
    from . import ops, overlay, prefs, props, ui

    return (prefs, props, ops, ui, overlay)


def register() -> None:
    for module in _modules():
        module.register()


def unregister() -> None:
    for module in reversed(_modules()):
        module.unregister()
