"""BVH reader (plain or gzip, LF or CRLF) into a :class:`Skeleton` and :class:`Motion`.

A small reader of our own rather than a PyPI one: it must run inside Blender, which bundles
numpy only, and it parses the MOTION block in one vectorised step.
"""

from __future__ import annotations

import gzip
import os
import warnings
import zlib

import numpy as np

from .skeleton import Motion, Skeleton, default_tail_offsets

_AXES = {"x": 0, "y": 1, "z": 2}
#: Reader limits, far above any rig (human rigs nest 10 to 30 deep): past them a file is refused.
MAX_DEPTH = 256  # nested joints; the writer recurses once per level
MAX_CHANNELS = 6  # per joint: three positions and three rotations
#: Frame Times outside this range (seconds) are no capture rate (10,000 fps to 0.1 fps)
FRAME_TIME_RANGE_S = (1e-4, 10.0)
#: Values beyond this many times the rig's size (positions) or this many degrees (rotations) are refused:
#: no take moves that far, and past it float precision is gone from the maths.
ABSURD_FACTOR = 1e6
#: An OFFSET longer than this (in the file's units: 10,000 km in cm) is no bone
ABSURD_OFFSET = 1e9


def _shown(token: str, most: int = 40) -> str:
    """A token for a message, cut short: a hostile file's token may be megabytes long."""
    return repr(token if len(token) <= most else token[:most] + "...")


class BVHError(ValueError):
    """The file is not a BVH take this reader understands."""


_GZIP_MAGIC = b"\x1f\x8b"
_BOMS = ((b"\xef\xbb\xbf", "utf-8-sig"), (b"\xff\xfe", "utf-16"), (b"\xfe\xff", "utf-16"))


def read_bvh_text(path: str | os.PathLike) -> str:
    """The text of a BVH file: gzip by its content whatever its name; UTF-8, or UTF-16 or UTF-8 with a BOM."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as handle:
            data = handle.read()
        if data[:2] == _GZIP_MAGIC:
            data = gzip.decompress(data)
    except (OSError, EOFError, zlib.error) as exc:  # gzip: EOFError when truncated, zlib.error when corrupt
        raise BVHError(f"{path}: cannot read it ({exc})") from exc
    encoding = next((name for bom, name in _BOMS if data.startswith(bom)), "utf-8")
    text = data.decode(encoding, errors="replace")
    del data  # a long take's text is 100s of MB: one copy at a time
    if "\x00" in text[:4096]:
        raise BVHError(f"{path}: not a text file (NUL bytes: UTF-16 without a byte-order mark, or binary data)")
    return text.replace("\r\n", "\n").replace("\r", "\n") if "\r" in text else text


class _Hierarchy:
    """Reads the HIERARCHY tokens: joints, their offsets, channels and end sites."""

    def __init__(self, tokens: list[str], where: str):
        self.tokens, self.where = tokens, where
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: dict[int, list[float]] = {}
        self.orders: dict[int, str] = {}
        self.rot_cols: dict[int, list[int]] = {}
        self.pos_cols: dict[int, list[int]] = {}
        self.channel_names: list[str] = []
        self.end_sites: dict[int, list[float]] = {}
        self.stack: list[int] = []
        self.pending_end = False

    def read(self) -> _Hierarchy:
        handlers = {"ROOT": self._joint, "JOINT": self._joint, "End": self._end, "{": self._open, "}": self._close,
                    "OFFSET": self._offset, "CHANNELS": self._channels}  # fmt: skip
        where, i = self.where, 1
        try:
            while i < len(self.tokens):
                handler = handlers.get(self.tokens[i])
                if handler is None:
                    raise BVHError(f"{where}: unexpected token {_shown(self.tokens[i])} in HIERARCHY")
                i = handler(i)
            if self.stack:
                raise BVHError(f"{where}: unbalanced braces in HIERARCHY")
            if not self.names:
                raise BVHError(f"{where}: the HIERARCHY has no joints")
            without = [name for j, name in enumerate(self.names) if j not in self.offsets]
            if without:
                raise BVHError(f"{where}: joint {_shown(without[0])} has no OFFSET")
        except BVHError:
            raise
        except (IndexError, KeyError, ValueError) as exc:
            raise BVHError(f"{where}: malformed HIERARCHY ({_shown(str(exc), 80)})") from exc
        return self

    def _joint(self, i: int) -> int:
        name = self.tokens[i + 1]
        if len(self.stack) >= MAX_DEPTH:
            raise BVHError(f"{self.where}: joints nested deeper than {MAX_DEPTH} (at {_shown(name)})")
        base, n = name, 1
        while name in self.names:  # duplicate names exist in the wild; Blender suffixes .001 too
            name, n = f"{base}.{n:03d}", n + 1
        self.names.append(name)
        self.parents.append(self.stack[-1] if self.stack else -1)
        return i + 2

    def _end(self, i: int) -> int:
        self.pending_end = True
        return i + 2  # "End Site"

    def _open(self, i: int) -> int:
        self.stack.append(-2 if self.pending_end else len(self.names) - 1)
        return i + 1

    def _close(self, i: int) -> int:
        self.stack.pop()
        self.pending_end = False
        return i + 1

    def _offset(self, i: int) -> int:
        where, tokens = self.where, self.tokens
        vec = [float(v) for v in tokens[i + 1 : i + 4]]
        if len(vec) != 3:
            raise BVHError(f"{where}: an OFFSET with {len(vec)} values, not 3")
        if not all(abs(v) <= ABSURD_OFFSET for v in vec):  # NaN fails this too
            raise BVHError(f"{where}: an OFFSET of {_shown(' '.join(tokens[i + 1 : i + 4]))} is no bone")
        if self.pending_end:
            self.end_sites[[s for s in self.stack if s >= 0][-1]] = vec
        elif not self.names or len(self.names) - 1 in self.offsets:
            raise BVHError(f"{where}: an OFFSET that belongs to no joint, or a joint's second one")
        else:
            self.offsets[len(self.names) - 1] = vec
        return i + 4

    def _channels(self, i: int) -> int:
        where, count, joint = self.where, int(self.tokens[i + 1]), len(self.names) - 1
        if joint in self.rot_cols:
            raise BVHError(f"{where}: joint {_shown(self.names[joint])} has a second CHANNELS line")
        if not 0 <= count <= MAX_CHANNELS:
            raise BVHError(
                f"{where}: joint {_shown(self.names[joint])} has {count} channels "
                f"(at most {MAX_CHANNELS}: three positions and three rotations)"
            )
        rot, pos, order = [-1, -1, -1], [-1, -1, -1], ""
        for name in self.tokens[i + 2 : i + 2 + count]:
            low = name.lower()
            kind = rot if low.endswith("rotation") else pos if low.endswith("position") else None
            if kind is None or low[0] not in _AXES or len(low) != 9:
                raise BVHError(f"{where}: unknown channel {_shown(name)}")
            axis = _AXES[low[0]]
            if kind[axis] >= 0:
                raise BVHError(f"{where}: joint {_shown(self.names[joint])} repeats channel {name}")
            kind[axis] = len(self.channel_names)
            if kind is rot:
                order += low[0].upper()
            self.channel_names.append(f"{self.names[joint]}:{name}")
        self.rot_cols[joint], self.pos_cols[joint] = rot, pos
        # BVH lists rotations outermost first; Blender's order names the first applied. Axes a
        # joint does not rotate about are put last (their angle is 0, so their place is free).
        applied = order[::-1]
        self.orders[joint] = applied + "".join(a for a in "XYZ" if a not in applied)
        return i + 2 + count

    def skeleton(self) -> Skeleton:
        n = len(self.names)
        none = [-1, -1, -1]  # a joint without a CHANNELS line animates nothing
        offsets = np.array([self.offsets[j] for j in range(n)], dtype=np.float64).reshape(-1, 3)
        parents = np.array(self.parents, dtype=np.int64)
        tails = default_tail_offsets(parents, offsets)
        for joint, vec in self.end_sites.items():
            tails[joint] = vec if np.linalg.norm(vec) > 1e-3 else np.add(vec, [0.0, 0.1, 0.0])
        return Skeleton(
            joint_names=tuple(self.names),
            parents=parents,
            offsets=offsets,
            rest_rotations=np.broadcast_to(np.eye(3), (n, 3, 3)).copy(),
            rotation_orders=tuple(self.orders.get(j, "XYZ") for j in range(n)),
            rotation_channels=np.array([self.rot_cols.get(j, none) for j in range(n)], dtype=np.int64).reshape(-1, 3),
            position_channels=np.array([self.pos_cols.get(j, none) for j in range(n)], dtype=np.int64).reshape(-1, 3),
            channel_names=tuple(self.channel_names),
            tail_offsets=tails,
        )


def _motion_header(text: str, motion_at: int, where: str) -> tuple[int, float, int]:
    """(frames, frame time in s, where the values start) from the Frames and Frame Time lines."""
    header, pos = [], motion_at + len("MOTION")
    for _ in range(2):  # blank lines before them are skipped
        while pos < len(text) and text[pos] in " \t\r\n":
            pos += 1
        end = text.find("\n", pos)
        end = len(text) if end < 0 else end
        header.append(text[pos:end])
        pos = end + 1
    try:
        n_frames = int(header[0].split(":")[1])
        frame_time = float(header[1].split(":")[1])
    except (IndexError, ValueError) as exc:
        raise BVHError(f"{where}: bad Frames/Frame Time header") from exc
    if n_frames < 1:
        raise BVHError(f"{where}: the take has no frames (Frames: {n_frames})")
    low, high = FRAME_TIME_RANGE_S
    if not (np.isfinite(frame_time) and low <= frame_time <= high):
        raise BVHError(f"{where}: Frame Time {frame_time:g} s is no capture rate (expected {low:g} to {high:g} s)")
    return n_frames, frame_time, pos


def _motion_values(body: str, n_frames: int, n_channels: int, where: str) -> np.ndarray:
    """(frames, channels) values of the MOTION section."""
    try:  # C speed; numpy warns (and will raise) where it meets anything non-numeric
        with warnings.catch_warnings():
            warnings.simplefilter("error", DeprecationWarning)
            values = np.fromstring(body, dtype=np.float64, sep=" ")
    except (DeprecationWarning, ValueError):
        values = None
    if values is None or values.size != n_frames * n_channels:  # find out why, the slow way, for a precise message
        try:
            values = np.array(body.split(), dtype=np.float64)
        except ValueError as exc:
            raise BVHError(f"{where}: non-numeric value in MOTION") from exc
    if values.size != n_frames * n_channels:
        raise BVHError(
            f"{where}: MOTION holds {values.size} values, expected {n_frames} frames x {n_channels} channels"
        )
    return values.reshape(n_frames, n_channels)


def parse_bvh(text: str, source: str = "", drop_first_frame: bool = False) -> Motion:
    """Parse BVH text. ``drop_first_frame`` drops frame 0 (the CMU conversion's added T-pose)."""
    where = source or "BVH"  # what every message starts with
    motion_at = text.find("MOTION")  # offsets into the text, not copies of it: a long take's text is 100s of MB
    if motion_at < 0:
        raise BVHError(f"{where}: no MOTION section")
    tokens = text[:motion_at].split()
    if not tokens or tokens[0] != "HIERARCHY":
        raise BVHError(f"{where}: does not start with HIERARCHY")
    hierarchy = _Hierarchy(tokens, where).read()
    n_frames, frame_time, pos = _motion_header(text, motion_at, where)
    channels = _motion_values(text[pos:], n_frames, len(hierarchy.channel_names), where)
    skeleton = hierarchy.skeleton()
    _check_values(channels, hierarchy.channel_names, skeleton.offsets, where)
    if drop_first_frame:
        channels = channels[1:].copy()
    return Motion(skeleton, channels, frame_time, source)


def _check_values(channels: np.ndarray, labels: list[str], offsets: np.ndarray, source: str) -> None:
    """Refuse NaN, infinite and absurd channel values, naming the first such frame and channel."""
    rig_size = max(float(np.abs(offsets).sum()), 1.0)  # the sum of all offsets: longer than any chain
    position = np.array([label.lower().endswith("position") for label in labels], dtype=bool)
    limit = np.where(position, ABSURD_FACTOR * rig_size, ABSURD_FACTOR)  # units of the file; degrees
    with np.errstate(invalid="ignore"):
        bad = ~np.isfinite(channels) | (np.abs(channels) > limit)
    if bad.any():
        frame, column = (int(v) for v in np.argwhere(bad)[0])
        value = channels[frame, column]
        what = "NaN or infinite" if not np.isfinite(value) else f"absurd ({value:.3g}, the rig is {rig_size:.3g} long)"
        raise BVHError(
            f"{source}: MOTION holds {what} values: frame {frame + 1}, channel {_shown(labels[column], 60)}"
            f" ({int(bad.sum())} such values)"
        )


def read_bvh(path: str | os.PathLike, drop_first_frame: bool = False) -> Motion:
    """Read a .bvh or .bvh.gz file."""
    return parse_bvh(read_bvh_text(path), source=os.fspath(path), drop_first_frame=drop_first_frame)


def bvh_chunks(motion: Motion, precision: int = 6, rows_per_chunk: int = 2000):
    """The BVH text of a take, in pieces: the hierarchy, then the motion ``rows_per_chunk`` frames at a time."""
    skel = motion.skeleton
    children: dict[int, list[int]] = {}
    for j, p in enumerate(skel.parents):
        children.setdefault(int(p), []).append(j)
    labels = [label.rsplit(":", 1) for label in skel.channel_names]  # joint names may hold ":" (mixamorig:Hips)
    lines = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "  " * depth
        lines.append(f"{pad}{'ROOT' if skel.parents[j] < 0 else 'JOINT'} {skel.joint_names[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET " + " ".join(f"{v:.{precision}g}" for v in skel.offsets[j]))
        names = [name for joint, name in labels if joint == skel.joint_names[j]]
        if names:
            lines.append(f"{pad}  CHANNELS {len(names)} " + " ".join(names))
        kids = children.get(j, [])
        for k in kids:
            emit(k, depth + 1)
        if not kids:
            lines.append(f"{pad}  End Site")
            lines.append(f"{pad}  {{")
            lines.append(f"{pad}    OFFSET " + " ".join(f"{v:.{precision}g}" for v in skel.tail_offsets[j]))
            lines.append(f"{pad}  }}")
        lines.append(f"{pad}}}")

    for root in children.get(-1, []):
        emit(root, 0)
    lines += ["MOTION", f"Frames: {motion.n_frames}", f"Frame Time: {motion.frame_time_s:.8f}"]
    yield "\n".join(lines) + "\n"
    row_format = " ".join([f"%.{precision}f"] * motion.channels.shape[1])
    for start in range(0, motion.n_frames, rows_per_chunk):  # a chunk at a time: text of a long take is 100s of MB
        rows = motion.channels[start : start + rows_per_chunk].tolist()
        yield "\n".join(row_format % tuple(row) for row in rows) + "\n"


def format_bvh(motion: Motion, precision: int = 6) -> str:
    """BVH text of a take read by :func:`parse_bvh` (same hierarchy, channel order and end sites)."""
    return "".join(bvh_chunks(motion, precision))


def write_bvh(motion: Motion, path: str | os.PathLike) -> None:
    """Write a take as BVH (gzip when the name ends in .gz), through a temporary name and a rename."""
    path = os.fspath(path)
    temp = f"{path}.part"
    opener = gzip.open if path.endswith(".gz") else open
    try:
        with opener(temp, "wt", encoding="utf-8", newline="\n") as handle:
            for chunk in bvh_chunks(motion):
                handle.write(chunk)
        os.replace(temp, path)
    finally:
        if os.path.exists(temp):
            os.unlink(temp)
