"""A smoke-trained model exports to ONNX and runs in onnxruntime as it did in torch."""

import json

import numpy as np
import onnx
import pytest
import torch

from eld_blender.core.jointset import MODEL_JOINTS
from eld_blender.core.pipeline import PipelineSettings
from eld_blender.inference import OUTPUT_NAME, ModelError, load_model, shipped_model_path
from model_export import export, train


def test_smoke_training_writes_a_rebuildable_checkpoint(smoke_checkpoint):
    checkpoint = torch.load(smoke_checkpoint, weights_only=False)
    assert checkpoint["model_args"]["arch"] == "eld" and checkpoint["config_name"] == "eld"
    assert set(checkpoint["subjects"]) == {"train", "val", "test"}
    assert not set(checkpoint["subjects"]["train"]) & set(checkpoint["subjects"]["test"])
    assert checkpoint["history"][0]["seconds"] > 0
    model, _ = export.load_checkpoint(str(smoke_checkpoint))
    assert model.cfg.mask_input and not model.training


def test_export_parity_and_metadata(smoke_checkpoint, tmp_path):
    path = tmp_path / "smoke.onnx"
    worst = export.export(str(smoke_checkpoint), str(path), name="smoke")
    assert worst < 1e-4
    proto = onnx.load(path)
    onnx.checker.check_model(proto)
    meta = {p.key: p.value for p in proto.metadata_props}
    assert json.loads(meta["eld.joint_names"]) == list(MODEL_JOINTS)
    assert meta["eld.window"] == "120" and meta["eld.name"] == "smoke"
    assert json.loads(meta["eld.subjects"])["test"] == ["02", "05"]
    assert int(meta["eld.steps"]) == 3 and float(meta["eld.final_val_loss"]) > 0  # the smoke run's 3 steps
    seconds = json.loads(meta["eld.epoch_seconds"])  # RESULTS.md's training-time table reads these
    assert len(seconds) == len(torch.load(smoke_checkpoint, weights_only=False)["history"]) and min(seconds) > 0
    losses = json.loads(meta["eld.val_losses"])  # ... and these, whether the run converged
    assert len(losses) == len(seconds) and losses[-1] == float(meta["eld.final_val_loss"])
    # the smoke run trains the default: gaps filled along the chain of parents, a knee never seen bent into place
    assert json.loads(meta["eld.pipeline"])["fill"] == "chain" and json.loads(meta["eld.pipeline"])["knee_prior"]
    # the add-on's loader reads it, and the dynamic batch axis takes any batch size
    denoiser = load_model(str(path))
    assert isinstance(denoiser.settings, PipelineSettings) and denoiser.settings.mask_input
    assert denoiser.settings.knee_prior
    assert denoiser.settings.rate_input and denoiser.settings.fps == 120.0  # the take's rate is an input
    for batch in (1, 5):
        out = denoiser.run_windows(np.zeros((batch, 120, 89), np.float32))
        assert out.shape == (batch, 120, 66)


def test_corrupt_model_file_gives_a_clear_error(tmp_path):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not an onnx model at all")
    with pytest.raises(ModelError, match="cannot load model"):
        load_model(str(bad))
    with pytest.raises(ModelError, match="not found"):
        load_model(str(tmp_path / "absent.onnx"))


def _model_from_the_shipped_one(tmp_path, name: str, tail) -> str:
    """The shipped eld with ``tail(graph, output)`` nodes after its output: same inputs and metadata."""
    from onnx import helper

    model = onnx.load(shipped_model_path("eld"))
    graph = model.graph
    old = graph.output[0]
    old.name = "raw"
    for node in graph.node:
        node.output[:] = ["raw" if o == OUTPUT_NAME else o for o in node.output]
    graph.node.extend(tail(helper, "raw", OUTPUT_NAME))
    graph.output[0].CopyFrom(helper.make_tensor_value_info(OUTPUT_NAME, onnx.TensorProto.FLOAT, None))
    path = tmp_path / f"{name}.onnx"
    onnx.save(model, path)
    return str(path)


def _nan_output(helper, raw, out):  # every output value times NaN
    return [
        helper.make_node("Constant", [], ["nan"], value_float=float("nan")),
        helper.make_node("Mul", [raw, "nan"], [out]),
    ]


def test_a_model_with_the_wrong_output_shape_or_nan_output_is_refused_on_load(tmp_path):
    def wrong_shape(helper, raw, out):  # keeps 10 of the 66 coordinates
        return [
            helper.make_node("Constant", [], ["starts"], value_ints=[0]),
            helper.make_node("Constant", [], ["ends"], value_ints=[10]),
            helper.make_node("Constant", [], ["axes"], value_ints=[2]),
            helper.make_node("Slice", [raw, "starts", "ends", "axes"], [out]),
        ]

    with pytest.raises(ModelError, match=r"gave output of shape \(1, 120, 10\), not \(1, 120, 66\)"):
        load_model(_model_from_the_shipped_one(tmp_path, "shape", wrong_shape))
    with pytest.raises(ModelError, match="gave NaN or infinite output in 1 of 1 windows"):
        load_model(_model_from_the_shipped_one(tmp_path, "nan", _nan_output))
    assert load_model("eld").run_windows(np.zeros((3, 120, 89), np.float32)).shape == (3, 120, 66)


def test_the_batch_refuses_a_nan_model_as_bad_usage_before_any_file(tmp_path, cmu_dir, capsys):
    from eld_blender.batch import main

    model = _model_from_the_shipped_one(tmp_path, "nan", _nan_output)
    with pytest.raises(SystemExit) as exit_info:
        main([str(cmu_dir / "02_01.bvh"), "-o", str(tmp_path / "out"), "--model", model])
    assert exit_info.value.code == 2 and "gave NaN or infinite output" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_every_ablation_file_undoes_something_real_of_the_shipped_config():
    """Each ablations/NAME.json names fields that exist, changes the shipped eld, and still builds."""
    from model_export.model import CONFIGS, build
    from model_export.train import TRAINING, ablated, ablations

    names = ablations()
    assert {"no_bank", "causal", "no_mask", "zero_fill", "no_augment"} <= set(names)
    for name in names:
        cfg, choices = ablated(CONFIGS["eld"], TRAINING["eld"], name)
        assert set(choices) == set(TRAINING["eld"]), name  # no made-up training choice
        assert (cfg, choices) != (CONFIGS["eld"], TRAINING["eld"]), name
        build(cfg)


@pytest.mark.parametrize("config", ["eld_paper", "bra", "smoothnet"])
def test_every_config_smoke_trains_exports_and_cleans_a_take(config, cmu_dir, tmp_path):
    """The comparators train, export with parity and run through the add-on's loader on a real take;
    SmoothNet keeps its windows at every frame, averaged, its gaps filled linearly before it."""
    from eld_blender.core.cmu import take_model_positions

    checkpoint = tmp_path / f"{config}.pt"
    train.train(train.parse_args(["--smoke", "--config", config, "--data-dir", str(cmu_dir), "--out", str(checkpoint)]))
    path = tmp_path / f"{config}.onnx"
    assert export.export(str(checkpoint), str(path)) < 1e-4
    denoiser = load_model(str(path))
    assert (
        denoiser.name == config
        and denoiser.settings.window == torch.load(checkpoint, weights_only=False)["model_args"]["window"]
    )
    positions = take_model_positions(cmu_dir / "02_01.bvh")[0][:300]
    missing = np.zeros(positions.shape[:2], bool)
    missing[100:160, 19] = True
    out = denoiser.denoise(positions, missing, enforce_bone_lengths=False)
    assert out.shape == positions.shape and np.isfinite(out).all()
    settings = denoiser.settings
    meta = {p.key: p.value for p in onnx.load(path).metadata_props}
    assert "knee_prior" not in json.loads(meta["eld.pipeline"]) and not settings.knee_prior  # as models before it
    if config == "smoothnet":
        assert (settings.hop, settings.blend, settings.fill, settings.mask_input) == (1, "mean", "interpolate", False)
    else:
        assert (settings.hop, settings.blend, settings.fill) == (export.INFERENCE_HOP, "crossfade", "zero")


def test_smoothnet_loss_is_l1_on_positions_plus_a_tenth_of_l1_on_accelerations():
    from model_export.train import smoothnet_loss

    target = torch.zeros(1, 5, 3)
    pred = target.clone()
    pred[0, 2, 0] = 1.0  # one coordinate off by 1 in one frame: its second differences 1, -2, 1
    expected = 1.0 / 15 + 0.1 * (1 + 2 + 1) / 9
    assert float(smoothnet_loss(pred, target)) == pytest.approx(expected)


def test_a_run_stopped_by_its_budget_goes_on_with_resume_to_the_same_weights(cmu_dir, tmp_path, capsys):
    """--budget-s stops after an epoch and keeps the run's state beside --out; --resume refuses a
    different run's state, and goes on with its own to the very weights and losses of one unbroken
    run (the optimiser, schedules and random streams carried over), keeping the state after it."""
    base = ["--smoke", "--config", "eld", "--data-dir", str(cmu_dir), "--epochs", "2", "--threads", "1"]
    whole = train.train(train.parse_args([*base, "--out", str(tmp_path / "whole.pt")]))
    out, progress = tmp_path / "split.pt", tmp_path / "split.pt.progress"
    assert train.train(train.parse_args([*base, "--out", str(out), "--budget-s", "0.001"])) is None
    assert progress.exists() and not out.exists()
    with pytest.raises(SystemExit, match=r"differs in \['lr'\]"):
        train.train(train.parse_args([*base, "--out", str(out), "--resume", "--lr", "0.01"]))
    capsys.readouterr()
    split = train.train(train.parse_args([*base, "--out", str(out), "--resume", "--threads", "1"]))
    sitting = capsys.readouterr().out
    assert "after epoch 1 of 2" in sitting and "epoch   1 " not in sitting and "epoch   2 " in sitting, sitting
    assert out.exists() and progress.exists()  # kept: the run may be lengthened
    assert split["training"] == whole["training"] | {"out": str(out)}  # exported as one run is
    assert [h["epoch"] for h in split["history"]] == [1, 2]
    assert [h["val_loss"] for h in split["history"]] == [h["val_loss"] for h in whole["history"]]
    for name, weights in whole["state_dict"].items():
        assert torch.equal(split["state_dict"][name], weights), name


def test_a_run_without_a_cosine_schedule_goes_on_for_more_epochs(cmu_dir, tmp_path, capsys):
    """A run whose loss has not flattened by its last epoch is resumed, done, with more epochs
    (eld_paper's constant rate), to the weights of one unbroken run that long; ``--epochs 0`` is the
    config's own number. A cosine schedule, fixed by the run's length, refuses."""
    for config, refused in (("eld", True), ("eld_paper", False)):
        base = ["--smoke", "--config", config, "--data-dir", str(cmu_dir), "--threads", "1"]
        out = tmp_path / f"{config}.pt"
        train.train(train.parse_args([*base, "--epochs", "2", "--out", str(out)]))
        longer = train.parse_args([*base, "--epochs", "3", "--out", str(out), "--resume"])
        if refused:
            with pytest.raises(SystemExit, match=r"differs in \['epochs'\] \(a cosine schedule"):
                train.train(longer)
            continue
        capsys.readouterr()
        run = train.train(longer)
        assert "after epoch 2 of 3" in capsys.readouterr().out
        assert [h["epoch"] for h in run["history"]] == [1, 2, 3] and run["training"]["epochs"] == 3
        whole = train.train(train.parse_args([*base, "--epochs", "3", "--out", str(tmp_path / "whole.pt")]))
        assert [h["val_loss"] for h in run["history"]] == [h["val_loss"] for h in whole["history"]]
        for name, weights in whole["state_dict"].items():
            assert torch.equal(run["state_dict"][name], weights), name
        same = train.parse_args([*base, "--epochs", "0", "--out", str(tmp_path / "own.pt"), "--resume"])
        train.train(train.parse_args([*base, "--epochs", "1", "--out", str(tmp_path / "own.pt")]))  # the smoke's own
        assert [h["epoch"] for h in train.train(same)["history"]] == [1]  # done: no epoch more, none refused
