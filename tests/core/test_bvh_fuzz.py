"""Seeded mutations of a real take: every one reads into a valid take or raises the reader's own
error with a message, never another exception (what a hostile or broken library file may do)."""

import gzip
import time

import numpy as np
import pytest

from eld_blender.core.bvh import FRAME_TIME_RANGE_S, BVHError, read_bvh

from ..conftest import BUNDLED

N_CASES = 400
JUNK = ["", "nan", "inf", "-", "{", "}", "1e999", "1e308", "-0", "ROOT", "JOINT", "End", "OFFSET", "CHANNELS",
        "MOTION", "Frames:", "x" * 5000, "\x00", "mixamorig:Hips", "Ω", "7", "-3", "0.0.0", "Xrotation"]  # fmt: skip


def _mutate(text: str, rng: np.random.Generator) -> bytes:
    lines = text.split("\n")
    kind = int(rng.integers(10))
    if kind == 0:  # truncated anywhere
        return text[: int(rng.integers(len(text)))].encode()
    if kind == 1:  # a line dropped or doubled
        i = int(rng.integers(len(lines)))
        lines[i : i + 1] = [] if rng.random() < 0.5 else [lines[i], lines[i]]
    elif kind in (2, 3):  # a token replaced by junk (in the hierarchy or anywhere)
        i = int(rng.integers(len(lines) if kind == 3 else lines.index("MOTION") + 3))
        tokens = lines[i].split() or [""]
        tokens[int(rng.integers(len(tokens)))] = JUNK[int(rng.integers(len(JUNK)))]
        lines[i] = " ".join(tokens)
    elif kind == 4:  # a count changed: Frames or a CHANNELS line
        i = next(k for k, line in enumerate(lines) if line.startswith("Frames:"))
        if rng.random() < 0.5:
            lines[i] = f"Frames: {int(rng.integers(-2, 400))}"
        else:
            j = int(rng.choice([k for k, line in enumerate(lines) if "CHANNELS" in line]))
            tokens = lines[j].split()
            tokens[1] = str(int(rng.integers(-1, 9)))
            lines[j] = "  " + " ".join(tokens)
    elif kind == 5:  # a joint renamed with characters BVH does not forbid
        j = int(rng.choice([k for k, line in enumerate(lines) if line.strip().startswith(("ROOT", "JOINT"))]))
        lines[j] = lines[j].split()[0] + " " + "".join(rng.choice(list("ab:|.-_Ω0"), size=int(rng.integers(1, 12))))
    elif kind == 6:  # random bytes dropped into the file
        data = bytearray("\n".join(lines).encode())
        at = int(rng.integers(len(data)))
        data[at:at] = bytes(rng.integers(0, 256, size=int(rng.integers(1, 64)), dtype=np.uint8))
        return bytes(data)
    elif kind == 7:  # another encoding or a compression
        encoded = [
            text.encode("utf-16"),
            text.encode("utf-16-le"),
            b"\xef\xbb\xbf" + text.encode(),
            gzip.compress(text.encode()),
        ]
        data = encoded[int(rng.integers(len(encoded)))]
        return data[: int(rng.integers(len(data) // 2, len(data) + 1))]
    elif kind == 8:  # a value in the motion made extreme
        i = int(rng.integers(lines.index("MOTION") + 3, len(lines) - 1))
        tokens = lines[i].split()
        tokens[int(rng.integers(len(tokens)))] = str(rng.choice(["1e300", "-1e12", "nan", "1e5", "0"]))
        lines[i] = " ".join(tokens)
    else:  # the Frame Time
        i = next(k for k, line in enumerate(lines) if line.startswith("Frame Time:"))
        lines[i] = f"Frame Time: {rng.choice(['0', '-0.1', '1e-300', 'nan', '100', '0.0333333', ''])}"
    return "\n".join(lines).encode()


def _assert_valid(motion) -> None:
    skeleton = motion.skeleton
    assert motion.n_frames >= 1 and motion.channels.shape == (motion.n_frames, len(skeleton.channel_names))
    assert np.isfinite(motion.channels).all()
    assert FRAME_TIME_RANGE_S[0] <= motion.frame_time_s <= FRAME_TIME_RANGE_S[1]
    assert all(p < j for j, p in enumerate(skeleton.parents)) and skeleton.parents[0] == -1
    assert len(set(skeleton.joint_names)) == skeleton.n_joints


def test_mutated_takes_read_valid_or_fail_with_the_readers_own_error(tmp_path):
    with gzip.open(BUNDLED / "09_06.bvh.gz", "rt") as handle:
        text = handle.read()
    rng = np.random.default_rng(20261215)
    started, outcomes = time.perf_counter(), {"read": 0, "refused": 0}
    path = tmp_path / "take.bvh"
    for case in range(N_CASES):
        path.write_bytes(_mutate(text, rng))
        try:
            motion = read_bvh(path)
        except BVHError as exc:
            message = str(exc)
            assert message.startswith(str(path)) and 10 < len(message) < 400, (case, message)
            outcomes["refused"] += 1
        except Exception as exc:  # noqa: BLE001  (the point: nothing but BVHError may come out)
            pytest.fail(f"case {case}: {type(exc).__name__}: {str(exc)[:300]}")
        else:
            _assert_valid(motion)
            outcomes["read"] += 1
    assert time.perf_counter() - started < 30
    assert outcomes["read"] > 20 and outcomes["refused"] > 80, outcomes  # the mutations test both sides


def test_the_structural_faults_the_fuzz_found_are_named(tmp_path):
    with gzip.open(BUNDLED / "09_06.bvh.gz", "rt") as handle:
        text = handle.read()
    first_offset = text.index("OFFSET")
    line = text[first_offset : text.index("\n", first_offset)]
    for broken, message in (
        (text.replace(line, line + "\n" + line, 1), "a joint's second one"),  # a doubled OFFSET line
        (text.replace(line, "", 1), "has no OFFSET"),
        (text.replace(line, "OFFSET 1 2 x", 1), r"malformed HIERARCHY .*could not convert string to float: 'x'"),
    ):
        with pytest.raises(BVHError, match=message):
            read_bvh(_write(tmp_path, broken))


def _write(tmp_path, text: str):
    path = tmp_path / "take.bvh"
    path.write_text(text)
    return path


@pytest.mark.parametrize("value", ["nan", "inf", "1e300"])
def test_an_offset_that_is_no_bone_is_refused(tmp_path, value):
    with gzip.open(BUNDLED / "09_06.bvh.gz", "rt") as handle:
        text = handle.read()
    end_site = text.index("End Site")
    at = text.index("OFFSET", end_site)
    line = text[at : text.index("\n", at)]
    for broken in (text.replace(line, f"OFFSET 0 {value} 0", 1), text.replace("OFFSET", f"OFFSET {value}", 1)):
        with pytest.raises(BVHError, match="is no bone|malformed"):
            read_bvh(_write(tmp_path, broken))
