"""Export tier: a smoke-trained model (under a minute), shared by the tests of this folder."""

import pytest

from model_export import export, train


@pytest.fixture(scope="session")
def smoke_checkpoint(tmp_path_factory, cmu_dir):
    out = tmp_path_factory.mktemp("smoke") / "smoke.pt"
    args = train.parse_args(["--smoke", "--config", "eld", "--data-dir", str(cmu_dir), "--out", str(out)])
    train.train(args)
    return out


@pytest.fixture(scope="session")
def smoke_onnx(smoke_checkpoint, tmp_path_factory):
    path = tmp_path_factory.mktemp("onnx") / "smoke.onnx"
    export.export(str(smoke_checkpoint), str(path), name="smoke")
    return path
