"""How the batch shares the cores: --jobs N is N files at once on one core each; the default is
one file per core, and a file gets several cores only when there are fewer files than cores."""

import pytest

from eld_blender.batch import denoise_options_from, main, parser, plan_jobs


@pytest.mark.parametrize(
    ("requested", "files", "cores", "expected"),
    [
        (1, 20, 2, (1, 1)),  # --jobs 1: one file at a time, one core (a quiet background run)
        (2, 20, 2, (2, 1)),
        (3, 20, 2, (3, 1)),  # asked for more than the cores: as asked ...
        (1000, 20, 2, (4, 1)),  # ... up to two per core
        (8, 3, 8, (3, 1)),  # never more processes than files
        (0, 20, 2, (2, 1)),  # default: one file per core
        (0, 1, 2, (1, 2)),  # one file: it gets both cores
        (0, 3, 8, (3, 2)),  # fewer files than cores: the cores are shared out
        (0, 5, 1, (1, 1)),
    ],
)
def test_jobs_and_threads_per_file(requested, files, cores, expected):
    assert plan_jobs(requested, files, cores) == expected


def test_negative_jobs_is_bad_usage(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path), "-o", str(tmp_path / "out"), "--jobs", "-1"])
    assert exit_info.value.code == 2
    assert "--jobs must be 0" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--joint-map", "rigify_typo"], "unknown --joint-map 'rigify_typo'"),
        (["--model", "absent.onnx"], "model file not found"),
        (["--reduce-keys", "20"], "key tolerance cm must be between 0.001 and 10.0, not 20.0"),
    ],
)
def test_bad_options_are_usage_errors_before_any_file(tmp_path, capsys, flags, message):
    take = tmp_path / "take.bvh"
    take.write_text("")  # never read: an empty take would fail as a file (exit 1), not as usage
    with pytest.raises(SystemExit) as exit_info:
        main([str(take), "-o", str(tmp_path / "out"), *flags])
    assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_an_output_that_is_a_file_is_a_usage_error(tmp_path, capsys):
    (tmp_path / "take.bvh").write_text("")
    (tmp_path / "out").write_text("a file")
    with pytest.raises(SystemExit) as exit_info:
        main([str(tmp_path / "take.bvh"), "-o", str(tmp_path / "out")])
    assert exit_info.value.code == 2 and "is a file, not a folder" in capsys.readouterr().err


def test_a_take_too_big_for_the_free_memory_is_refused_before_it_is_read(cmu_dir, tmp_path, monkeypatch):
    from pathlib import Path

    from eld_blender import batch

    take = cmu_dir / "02_01.bvh"  # 449 kB: about 4 MB to clean
    monkeypatch.setattr(batch, "_available_memory_bytes", lambda: 1_000_000)
    record = batch.process_file(take, tmp_path / "out.bvh", batch.Options())
    assert record["status"] == "failed" and "MemoryError" in record["error"]
    assert "would need about 4 MB to clean and 1 MB are free" in record["error"]
    assert not (tmp_path / "out.bvh").exists()
    monkeypatch.setattr(batch, "_available_memory_bytes", lambda: 8_000_000)
    assert batch.process_file(take, tmp_path / "out.bvh", batch.Options())["status"] == "ok"
    assert Path(tmp_path / "out.bvh").is_file()


def test_reduce_keys_is_off_unless_its_tolerance_is_given():
    plain = denoise_options_from(parser().parse_args(["take.fbx", "-o", "out"]))
    assert plain.reduce_keys is False and plain.key_tolerance_cm == 0.1
    reduced = denoise_options_from(parser().parse_args(["take.fbx", "-o", "out", "--reduce-keys", "0.25"]))
    assert reduced.reduce_keys is True and reduced.key_tolerance_cm == 0.25


def test_keep_foot_contacts_is_on_unless_no_foot_contacts_is_given():
    plain = denoise_options_from(parser().parse_args(["take.fbx", "-o", "out"]))
    assert plain.keep_foot_contacts is True
    off = denoise_options_from(parser().parse_args(["take.fbx", "-o", "out", "--no-foot-contacts"]))
    assert off.keep_foot_contacts is False and off.enforce_bone_lengths is True
