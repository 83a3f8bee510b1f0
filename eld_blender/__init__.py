"""ELD Mocap Cleanup: registration only (the manifest replaces bl_info)."""

from . import prefs

_modules = (prefs,)


def register() -> None:
    for module in _modules:
        module.register()


def unregister() -> None:
    for module in reversed(_modules):
        module.unregister()
