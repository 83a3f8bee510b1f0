"""Acclaim ASF/AMC reader (the CMU database's own format, used by the ELD paper).

The ASF is turned into the same :class:`Skeleton` as a BVH: one joint at the start of every bone
(plus ``root``), each joint's frame being the bone's ASF ``axis`` frame, and the bone's far end as
its tail. With ``C`` the axis rotation and ``M`` the AMC rotation of a bone, the world-aligned
rotation is ``W_b = W_parent @ C_b @ M_b @ inv(C_b)``, written here as the rest rotation
``inv(C_parent) @ C_b`` and the local rotation ``M_b``. Rotations compose as ``Rz @ Ry @ Rx``
(x first) for ``dof rx ry rz`` and ``axis XYZ``, as in the CMU tools.

ASF lengths are in ``:units length`` (CMU: 0.45), i.e. inches times 0.45; they are converted to cm.
"""

from __future__ import annotations

import os

import numpy as np

from .rotations import euler_to_matrix
from .skeleton import Motion, Skeleton

INCH_CM = 2.54


class ASFError(ValueError):
    """The ASF or AMC file is malformed."""


def _read_text(path: str | os.PathLike) -> str:
    try:
        with open(path, encoding="utf-8", errors="replace") as handle:
            return handle.read()
    except OSError as exc:
        raise ASFError(f"cannot read {path}: {exc}") from exc


def _euler_deg(values, order: str) -> np.ndarray:
    return euler_to_matrix(np.deg2rad(np.asarray(values, dtype=np.float64)), order)


def _sections(text: str) -> dict[str, list[list[str]]]:
    sections: dict[str, list[list[str]]] = {}
    current = None
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if line.startswith(":"):
            parts = line.split()
            current = parts[0][1:]
            sections[current] = [parts[1:]] if len(parts) > 1 else []
        elif current is not None:
            sections[current].append(line.split())
    return sections


def _units_to_cm(sec: dict, source: str) -> float:
    length_unit = 1.0
    for row in sec.get("units", []):
        if row[0] == "length":
            length_unit = float(row[1])
        if row[0] == "angle" and row[1].lower().startswith("rad"):
            raise ASFError(f"{source}: radians are not supported")
    return INCH_CM / length_unit


def _bones(rows: list[list[str]], to_cm: float, source: str) -> dict[str, dict]:
    """The :bonedata section: per bone its dof, axis (matrix), direction and length (cm)."""
    bones: dict[str, dict] = {}
    current: dict | None = None
    for row in rows:
        key = row[0]
        if key == "begin":
            current = {"dof": [], "axis": np.eye(3), "direction": np.zeros(3), "length": 0.0}
        elif key == "end":
            if current is None or "name" not in current:
                raise ASFError(f"{source}: bone without a name")
            bones[current["name"]] = current
            current = None
        elif current is not None:
            if key == "name":
                current["name"] = row[1]
            elif key == "direction":
                current["direction"] = np.array([float(v) for v in row[1:4]])
            elif key == "length":
                current["length"] = float(row[1]) * to_cm
            elif key == "axis":
                current["axis"] = _euler_deg([float(v) for v in row[1:4]], row[4].upper())
            elif key == "dof":
                current["dof"] = [d.lower() for d in row[1:]]
    return bones


def _hierarchy_order(rows: list[list[str]], bones: dict, source: str) -> tuple[list[str], dict[str, str | None]]:
    """The bones depth first (parents before children, file order kept) and each one's parent."""
    children: dict[str, list[str]] = {}
    for row in rows:
        if row[0] not in ("begin", "end"):
            children.setdefault(row[0], []).extend(row[1:])
    order: list[str] = []
    parent_of: dict[str, str | None] = {"root": None}
    queue = ["root"]
    while queue:
        name = queue.pop(0)
        order.append(name)
        kids = children.get(name, [])
        for kid in kids:
            if kid not in bones:
                raise ASFError(f"{source}: hierarchy names unknown bone {kid!r}")
            parent_of[kid] = name
        queue[0:0] = kids
    return order, parent_of


def _dof_channels(i, name, dofs, rot_cols, pos_cols, channel_names, source) -> str:
    """Number one bone's channels; returns its rotation order (unrotated axes last)."""
    rot_letters = ""
    for dof in dofs:
        axis = "xyz".index(dof[1])
        col = len(channel_names)
        if dof[0] == "r":
            rot_cols[i, axis] = col
            rot_letters += dof[1].upper()
        elif dof[0] == "t":
            pos_cols[i, axis] = col
        else:
            raise ASFError(f"{source}: unsupported dof {dof!r} on {name}")
        channel_names.append(f"{name}:{dof}")
    return rot_letters + "".join(a for a in "XYZ" if a not in rot_letters)


def parse_asf(text: str, source: str = "") -> Skeleton:
    sec = _sections(text)
    for needed in ("root", "bonedata", "hierarchy"):
        if needed not in sec:
            raise ASFError(f"{source or 'ASF'}: no :{needed} section")
    to_cm = _units_to_cm(sec, source)
    root = {row[0]: row[1:] for row in sec["root"]}
    root_order = [t.upper() for t in root.get("order", "TX TY TZ RX RY RZ".split())]
    root_position = np.array([float(v) for v in root.get("position", [0, 0, 0])]) * to_cm
    root_c = _euler_deg([float(v) for v in root.get("orientation", [0, 0, 0])], root.get("axis", ["XYZ"])[0].upper())
    bones = _bones(sec["bonedata"], to_cm, source)
    order, parent_of = _hierarchy_order(sec["hierarchy"], bones, source)

    index = {name: i for i, name in enumerate(order)}
    n = len(order)
    parents = np.array([-1 if parent_of[nm] is None else index[parent_of[nm]] for nm in order], dtype=np.int64)
    offsets, rest, tails = np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((n, 3))
    rot_cols, pos_cols = -np.ones((n, 3), dtype=np.int64), -np.ones((n, 3), dtype=np.int64)
    rot_orders: list[str] = []
    channel_names: list[str] = []
    axis_of = {"root": root_c, **{name: bone["axis"] for name, bone in bones.items()}}
    for i, name in enumerate(order):
        c = axis_of[name]
        if name == "root":
            offsets[i], rest[i], dofs = root_position, root_c, [t.lower() for t in root_order]
        else:
            p = parent_of[name]
            c_parent_inv = axis_of[p].T
            rest[i] = c_parent_inv @ c
            if p != "root":
                offsets[i] = c_parent_inv @ (bones[p]["direction"] * bones[p]["length"])
            dofs = bones[name]["dof"]
            tails[i] = c.T @ (bones[name]["direction"] * bones[name]["length"])
        rot_orders.append(_dof_channels(i, name, dofs, rot_cols, pos_cols, channel_names, source))
        if np.linalg.norm(tails[i]) <= 1e-3:
            tails[i] = [0.0, 0.1, 0.0]
    return Skeleton(
        joint_names=tuple(order),
        parents=parents,
        offsets=offsets,
        rest_rotations=rest,
        rotation_orders=tuple(rot_orders),
        rotation_channels=rot_cols,
        position_channels=pos_cols,
        channel_names=tuple(channel_names),
        tail_offsets=tails,
        position_scale=to_cm,
    )


def read_asf(path: str | os.PathLike) -> Skeleton:
    return parse_asf(_read_text(path), source=os.fspath(path))


def parse_amc(text: str, skeleton: Skeleton, source: str = "", fps: float = 120.0) -> Motion:
    """Parse an AMC take for ``skeleton``. AMC files carry no frame rate; CMU captured at 120 fps."""
    lines = [ln.strip() for ln in text.splitlines()]
    body = [ln for ln in lines if ln and not ln.startswith(("#", ":"))]
    # A frame is a line holding only its number, then one "bone values..." line per bone.
    markers = [k for k, ln in enumerate(body) if ln.isdigit()]
    if not markers:
        raise ASFError(f"{source or 'AMC'}: no frames")
    lines_per_frame = (markers[1] - markers[0]) if len(markers) > 1 else len(body) - markers[0]
    if (
        markers[0] != 0
        or len(body) != len(markers) * lines_per_frame
        or any(b - a != lines_per_frame for a, b in zip(markers[:-1], markers[1:], strict=True))
    ):
        raise ASFError(f"{source or 'AMC'}: frames of unequal length (truncated file?)")
    tokens = np.array(" ".join(body).split())
    frame_len = tokens.size // len(markers)
    if tokens.size != frame_len * len(markers):
        raise ASFError(f"{source or 'AMC'}: frames of unequal length (truncated file?)")
    table = tokens.reshape(len(markers), frame_len)
    first = table[0]
    name_cols = [k for k in range(1, frame_len) if not _is_float(first[k])]
    if not np.all(table[:, name_cols] == first[name_cols]):
        raise ASFError(f"{source or 'AMC'}: bone order changes between frames")
    frame_numbers = table[:, 0].astype(np.int64)
    if not np.array_equal(frame_numbers, np.arange(frame_numbers[0], frame_numbers[0] + len(table))):
        raise ASFError(f"{source or 'AMC'}: frame numbers are not consecutive")

    channels = np.zeros((len(table), len(skeleton.channel_names)))
    column_of = {label: k for k, label in enumerate(skeleton.channel_names)}
    for pos, col in enumerate(name_cols):
        bone = first[col]
        end = name_cols[pos + 1] if pos + 1 < len(name_cols) else frame_len
        labels = [lab for lab in skeleton.channel_names if lab.split(":")[0] == bone]
        if len(labels) != end - col - 1:
            raise ASFError(f"{source}: {bone} has {end - col - 1} values, the ASF declares {len(labels)} dof")
        values = table[:, col + 1 : end].astype(np.float64)
        for k, label in enumerate(labels):
            channels[:, column_of[label]] = values[:, k]
    return Motion(skeleton, channels, 1.0 / fps, source)


def _is_float(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def read_amc(path: str | os.PathLike, skeleton: Skeleton, fps: float = 120.0) -> Motion:
    return parse_amc(_read_text(path), skeleton, source=os.fspath(path), fps=fps)
