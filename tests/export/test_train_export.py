"""A smoke-trained model exports to ONNX and runs in onnxruntime as it did in torch."""

import json

import numpy as np
import onnx
import pytest
import torch

from eld_blender.core.jointset import MODEL_JOINTS
from eld_blender.core.pipeline import PipelineSettings
from eld_blender.inference import ModelError, load_model
from model_export import export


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
    seconds = json.loads(meta["eld.epoch_seconds"])  # RESULTS.md's training-time table reads these
    assert len(seconds) == len(torch.load(smoke_checkpoint, weights_only=False)["history"]) and min(seconds) > 0
    # the smoke run trains the default: gaps filled along the chain of parents
    assert json.loads(meta["eld.pipeline"])["fill"] == "chain"
    # the add-on's loader reads it, and the dynamic batch axis takes any batch size
    denoiser = load_model(str(path))
    assert isinstance(denoiser.settings, PipelineSettings) and denoiser.settings.mask_input
    for batch in (1, 5):
        out = denoiser.run_windows(np.zeros((batch, 120, 88), np.float32))
        assert out.shape == (batch, 120, 66)


def test_corrupt_model_file_gives_a_clear_error(tmp_path):
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not an onnx model at all")
    with pytest.raises(ModelError, match="cannot load model"):
        load_model(str(bad))
    with pytest.raises(ModelError, match="not found"):
        load_model(str(tmp_path / "absent.onnx"))
