"""The add-on laid out as a development extension in a Blender user folder (tests, demo, benchmarks).

The package's files and the manifest are linked into ``<user>/extensions/user_default/eld_blender``,
so Blender enables it exactly as users get it: ``bl_ext.user_default.eld_blender``. Set
``BLENDER_USER_RESOURCES`` to ``user`` before bpy is imported.
"""

from __future__ import annotations

import shutil
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
ADDON_MODULE = "bl_ext.user_default.eld_blender"


def install_development_extension(user: Path) -> Path:
    target = Path(user) / "extensions" / "user_default" / "eld_blender"
    if target.exists():
        shutil.rmtree(target)
    target.mkdir(parents=True)
    for entry in (REPO / "eld_blender").iterdir():
        if entry.name != "__pycache__":
            (target / entry.name).symlink_to(entry)
    (target / "blender_manifest.toml").symlink_to(REPO / "blender_manifest.toml")
    return target
