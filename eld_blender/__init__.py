"""ELD Mocap Cleanup: registration only (the manifest replaces bl_info)."""

from . import ops, prefs, props, ui

_modules = (prefs, props, ops, ui)


def register() -> None:
    for module in _modules:
        module.register()


def unregister() -> None:
    for module in reversed(_modules):
        module.unregister()
