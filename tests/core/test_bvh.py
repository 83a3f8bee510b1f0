"""BVH reading on every real CMU take: structure, frame counts, compression, line endings, bad files."""

import gzip

import numpy as np
import pytest

from eld_blender.core.bvh import BVHError, parse_bvh, read_bvh, read_bvh_text


def test_every_cmu_take_reads_with_the_documented_skeleton(cmu_dir, cmu_manifest):
    files = sorted(p for p in cmu_dir.iterdir() if p.name.endswith((".bvh", ".bvh.gz")))
    assert len(files) == len(cmu_manifest) == 60
    first_names = None
    for path in files:
        motion = read_bvh(path)
        skel = motion.skeleton
        assert skel.n_joints == 43, path.name
        assert len(skel.channel_names) == 132, path.name
        assert motion.n_frames == int(cmu_manifest[path.name]["frames"]), path.name
        assert motion.fps == pytest.approx(120.0, rel=1e-5)
        first_names = first_names or skel.joint_names
        assert skel.joint_names == first_names
        assert np.isfinite(motion.channels).all()


def test_channel_order_and_rotation_orders_follow_the_file(cmu_dir):
    skel = read_bvh(cmu_dir / "02_01.bvh").skeleton
    assert skel.joint_names[0] == "hip" and skel.parents[0] == -1
    assert skel.channel_names[:6] == (
        "hip:Xposition",
        "hip:Yposition",
        "hip:Zposition",
        "hip:Zrotation",
        "hip:Yrotation",
        "hip:Xrotation",
    )
    # hip lists Z Y X (outermost first): X is applied first, Blender order XYZ; the rest Z X Y -> YXZ
    assert skel.rotation_orders[0] == "XYZ"
    assert set(skel.rotation_orders[1:]) == {"YXZ"}
    assert list(skel.position_channels[0]) == [0, 1, 2]
    assert list(skel.rotation_channels[0]) == [5, 4, 3]
    np.testing.assert_allclose(skel.offsets[skel.index("abdomen")], [0, 20.6881, -0.73152])
    # rFoot ends in an End Site: that is its tail
    np.testing.assert_allclose(skel.tail_offsets[skel.index("rFoot")], [-1.1221, -3.69964, 12.103])


def test_gzip_and_plain_give_identical_takes(cmu_dir, tmp_path):
    plain = read_bvh(cmu_dir / "02_01.bvh")
    packed = tmp_path / "02_01.bvh.gz"
    packed.write_bytes(gzip.compress((cmu_dir / "02_01.bvh").read_bytes()))
    again = read_bvh(packed)
    np.testing.assert_array_equal(plain.channels, again.channels)
    assert plain.skeleton.joint_names == again.skeleton.joint_names


def test_crlf_and_lf_line_endings_read_the_same(cmu_dir):
    text = read_bvh_text(cmu_dir / "135_martial-acrnn04.bvh.gz")
    raw = gzip.open(cmu_dir / "135_martial-acrnn04.bvh.gz", "rb").read()
    assert b"\r\n" in raw  # the martial takes really are CRLF
    lf = parse_bvh(text.replace("\r\n", "\n"))
    crlf = parse_bvh(raw.decode())
    np.testing.assert_array_equal(lf.channels, crlf.channels)
    assert lf.n_frames == crlf.n_frames > 1000


def test_dropping_the_added_t_pose_frame(cmu_dir):
    full = read_bvh(cmu_dir / "07_12.bvh")
    motion = read_bvh(cmu_dir / "07_12.bvh", drop_first_frame=True)
    assert motion.n_frames == full.n_frames - 1
    np.testing.assert_array_equal(motion.channels, full.channels[1:])
    # frame 0 is the near-zero rest pose: its rotations are far smaller than the captured frames'
    rot_cols = full.skeleton.rotation_channels[full.skeleton.rotation_channels >= 0]
    assert np.abs(full.channels[0, rot_cols]).mean() < 0.2 * np.abs(full.channels[1:, rot_cols]).mean()


@pytest.mark.parametrize(
    "mangle, message",
    [
        (lambda t: t[: len(t) // 2], "values"),  # truncated take
        (lambda t: t.replace("MOTION", "MOTON"), "MOTION"),
        (lambda t: t.replace("HIERARCHY", "HIERARCH", 1), "HIERARCHY"),
        (lambda t: t.replace("0.00833333", "abc", 1), "Frame Time"),
        (lambda t: t.replace("}", "", 1), "braces"),
    ],
)
def test_corrupt_files_raise_a_clear_error(cmu_dir, mangle, message):
    text = (cmu_dir / "09_01.bvh").read_text()
    with pytest.raises(BVHError, match=message):
        parse_bvh(mangle(text))


def test_truncated_gzip_raises_bvh_error(cmu_dir, tmp_path):
    data = (cmu_dir / "09_02.bvh.gz").read_bytes()
    broken = tmp_path / "broken.bvh.gz"
    broken.write_bytes(data[: len(data) // 2])
    with pytest.raises(BVHError):
        read_bvh(broken)


def test_nan_values_are_rejected(cmu_dir):
    text = (cmu_dir / "09_01.bvh").read_text()
    lines = text.split("\n")
    motion_at = lines.index("MOTION")
    values = lines[motion_at + 3].split()
    values[7] = "nan"
    lines[motion_at + 3] = " ".join(values)
    with pytest.raises(BVHError, match="NaN"):
        parse_bvh("\n".join(lines))


STILL_STARTS = [
    "14_12.bvh.gz",
    "14_21.bvh.gz",
    "14_27.bvh.gz",
    "14_33.bvh.gz",
    "135_martial-acrnn03.bvh.gz",
    "135_martial-acrnn05.bvh.gz",
    "135_martial-acrnn07.bvh.gz",
    "135_martial-acrnn09.bvh.gz",
]


def _start_speeds(path, lead_in):
    from eld_blender.core.cmu import take_model_positions

    positions, fps = take_model_positions(path, lead_in_frames=lead_in)
    return np.linalg.norm(np.diff(positions[:14], axis=0), axis=-1).max(axis=1) * fps / 100  # m/s, fastest joint


def test_cmu_lead_in_blend_is_dropped(cmu_dir):
    from eld_blender.core.cmu import CMU_LEAD_IN_FRAMES, read_index

    assert CMU_LEAD_IN_FRAMES == 8
    for take in read_index(cmu_dir):
        assert _start_speeds(take.path, 1)[:4].max() > 8.0, take.path  # blend out of the T-pose
    for name in STILL_STARTS:  # takes that begin standing still: the blend lasts to frame 8
        speeds = _start_speeds(cmu_dir / name, 1)
        assert speeds[5:7].max() > 1.5, name
        assert _start_speeds(cmu_dir / name, CMU_LEAD_IN_FRAMES).max() < 0.6, name


@pytest.mark.parametrize("name", ["09_01.bvh", "135_martial-acrnn07.bvh.gz"])
def test_written_bvh_reads_back_identically(cmu_dir, tmp_path, name):
    from eld_blender.core.bvh import write_bvh
    from eld_blender.core.skeleton import motion_positions

    motion = read_bvh(cmu_dir / name)
    out = tmp_path / ("copy.bvh.gz" if name.endswith(".gz") else "copy.bvh")
    write_bvh(motion, out)
    again = read_bvh(out)
    assert again.skeleton.joint_names == motion.skeleton.joint_names
    assert again.skeleton.channel_names == motion.skeleton.channel_names
    np.testing.assert_allclose(again.skeleton.tail_offsets, motion.skeleton.tail_offsets, atol=1e-5)
    np.testing.assert_allclose(again.channels, motion.channels, atol=1e-6)
    assert np.abs(motion_positions(again) - motion_positions(motion)).max() < 1e-3
    assert not list(tmp_path.glob("*.part"))


SYNTHETIC = """HIERARCHY
ROOT a
{
  OFFSET 3 0 0
  CHANNELS 4 Yposition Zrotation Xrotation Yrotation
  JOINT b
  {
    OFFSET 0 10 0
    JOINT c
    {
      OFFSET 0 10 0
      CHANNELS 2 Xrotation Zrotation
      End Site
      {
        OFFSET 0 5 0
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.1
5 0 0 0 90 0
7 0 0 0 0 90
"""


def test_joints_without_channels_and_partial_channel_sets():
    from eld_blender.core.rotations import euler_to_matrix
    from eld_blender.core.skeleton import local_transforms, motion_positions

    motion = parse_bvh(SYNTHETIC)
    skel = motion.skeleton
    assert list(skel.rotation_channels[1]) == [-1, -1, -1]  # b has no CHANNELS line
    assert list(skel.rotation_channels[2]) == [4, -1, 5]  # c's own columns, not b's
    assert skel.rotation_orders[2][:2] == "ZX"  # "Xrotation Zrotation" means R = Rx @ Rz
    translations, rotations = local_transforms(motion)
    np.testing.assert_allclose(rotations[0, 2], euler_to_matrix(np.array([np.pi / 2, 0, 0]), "ZXY"), atol=1e-12)
    positions = motion_positions(motion)
    np.testing.assert_allclose(positions[:, 0], [[3, 5, 0], [3, 7, 0]], atol=1e-12)  # x stays at the offset
    np.testing.assert_allclose(positions[0, 2], [3, 25, 0], atol=1e-12)


@pytest.mark.parametrize("prefix", ["mixamorig:", "Armature|", "rig.DEF-", "a:b:"])
def test_joint_names_with_namespaces_and_punctuation_write_back_readable(cmu_dir, tmp_path, prefix):
    import dataclasses

    from eld_blender.core.bvh import write_bvh
    from eld_blender.core.skeleton import motion_positions

    motion = read_bvh(cmu_dir / "09_01.bvh")
    skeleton = motion.skeleton
    names = tuple(prefix + n for n in skeleton.joint_names)
    labels = tuple(prefix + label for label in skeleton.channel_names)  # "mixamorig:hip:Xrotation"
    renamed = dataclasses.replace(
        motion, skeleton=dataclasses.replace(skeleton, joint_names=names, channel_names=labels)
    )
    out = tmp_path / "renamed.bvh"
    write_bvh(renamed, out)
    text = out.read_text()
    assert text.count("CHANNELS") == sum(1 for j in range(len(names)) if skeleton.rotation_channels[j].max() >= 0)
    again = read_bvh(out)
    assert again.skeleton.joint_names == names and again.skeleton.channel_names == labels
    np.testing.assert_allclose(again.channels, motion.channels, atol=1e-6)
    assert np.abs(motion_positions(again) - motion_positions(motion)).max() < 1e-3


def _deep_chain(depth: int) -> str:
    opening = "".join(f"JOINT j{k}\n{{\nOFFSET 0 1 0\nCHANNELS 1 Xrotation\n" for k in range(depth))
    return (
        "HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n" + opening + "End Site\n{\nOFFSET 0 1 0\n}\n"
        + "}\n" * (depth + 1) + "MOTION\nFrames: 1\nFrame Time: 0.1\n" + " ".join(["0"] * (depth + 1)) + "\n"
    )  # fmt: skip


@pytest.mark.parametrize(
    "text, message",
    [
        (SYNTHETIC.replace("CHANNELS 4 Yposition", "CHANNELS 7 Xposition Zposition Xrotation Yposition")
         .replace("5 0 0 0 90 0", "5 0 0 0 90 0 1 2 3").replace("7 0 0 0 0 90", "7 0 0 0 0 90 1 2 3"),
         "has 7 channels"),
        (SYNTHETIC.replace("Xrotation Zrotation", "Xrotation Xrotation"), "repeats channel Xrotation"),
        (SYNTHETIC.replace("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrotation"), "unknown channel"),
        (SYNTHETIC.replace("Frame Time: 0.1", "Frame Time: nan"), "Frame Time nan s is no capture rate"),
        (SYNTHETIC.replace("Frame Time: 0.1", "Frame Time: inf"), "Frame Time inf s is no capture rate"),
        (SYNTHETIC.replace("Frame Time: 0.1", "Frame Time: 1e-300"), "Frame Time 1e-300 s is no capture rate"),
        (SYNTHETIC.replace("Frame Time: 0.1", "Frame Time: 0"), "no capture rate"),
        (SYNTHETIC.replace("Frames: 2", "Frames: 0").split("5 0 0")[0], r"the take has no frames \(Frames: 0\)"),
        (SYNTHETIC.replace("7 0 0 0 0 90", "1e308 0 0 0 0 90"), r"absurd \(1e\+308.*frame 2, channel 'a:Yposition'"),
        (SYNTHETIC.replace("7 0 0 0 0 90", "7 0 0 0 nan 90"), r"NaN or infinite values: frame 2, channel .c:Xrot"),
        (SYNTHETIC.replace("JOINT b", "JOINT b\n  SCALE 1 1 1"), "unexpected token 'SCALE' in HIERARCHY"),
        (_deep_chain(10_000), "nested deeper than 256"),
    ],
    ids=["7-channels", "repeated-channel", "unknown-channel", "frame-time-nan", "frame-time-inf", "frame-time-tiny",
         "frame-time-zero", "no-frames", "absurd-position", "nan-rotation", "unknown-token", "10000-deep"],
)  # fmt: skip
def test_hostile_files_are_refused_with_a_message_naming_what_is_wrong(text, message):
    with pytest.raises(BVHError, match=message) as caught:
        parse_bvh(text, source="take.bvh")
    assert str(caught.value).startswith("take.bvh: ") and len(str(caught.value)) < 300


def test_a_huge_token_is_not_quoted_whole():
    text = SYNTHETIC.replace("JOINT b", "JOINT b\n" + "x" * 1_000_000)
    with pytest.raises(BVHError, match="unexpected token 'xxx") as caught:
        parse_bvh(text, source="take.bvh")
    assert len(str(caught.value)) < 200


def test_a_chain_as_deep_as_the_limit_reads_and_writes(tmp_path):
    from eld_blender.core.bvh import MAX_DEPTH, write_bvh

    motion = parse_bvh(_deep_chain(MAX_DEPTH - 1))
    assert motion.skeleton.n_joints == MAX_DEPTH
    write_bvh(motion, tmp_path / "deep.bvh")
    assert read_bvh(tmp_path / "deep.bvh").skeleton.n_joints == MAX_DEPTH


@pytest.mark.parametrize(
    "encode",
    [
        lambda text: b"\xef\xbb\xbf" + text.encode("utf-8"),  # UTF-8 with a byte-order mark
        lambda text: text.encode("utf-16"),  # UTF-16 with its byte-order mark (as Windows tools write)
        lambda text: gzip.compress(text.encode("utf-8")),  # gzip named .bvh
        lambda text: text.replace("\n", "\r").encode("utf-8"),  # old Mac line ends
    ],
    ids=["utf8-bom", "utf16", "gzip-named-bvh", "cr"],
)
def test_encodings_and_compression_are_found_by_content(cmu_dir, tmp_path, encode):
    reference = read_bvh(cmu_dir / "09_01.bvh")
    path = tmp_path / "take.bvh"
    path.write_bytes(encode((cmu_dir / "09_01.bvh").read_text()))
    again = read_bvh(path)
    assert again.skeleton.joint_names == reference.skeleton.joint_names
    np.testing.assert_array_equal(again.channels, reference.channels)


def test_binary_or_unmarked_utf16_files_get_a_clear_message(cmu_dir, tmp_path):
    path = tmp_path / "take.bvh"
    path.write_bytes((cmu_dir / "09_01.bvh").read_text().encode("utf-16-le"))  # no byte-order mark
    with pytest.raises(BVHError, match="not a text file"):
        read_bvh(path)
    path.write_bytes(b"\x1f\x8b\x08\x00" + bytes(range(256)) * 4)  # gzip magic, corrupt stream
    with pytest.raises(BVHError, match="cannot read"):
        read_bvh(path)
