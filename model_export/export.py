"""Export a trained checkpoint to ONNX, with everything the add-on needs in the model's metadata.

    python -m model_export.export checkpoints/eld.pt eld_blender/models/eld.onnx

Rebuilds the model from ``model_args``, exports it in eval mode with a named input ``motion``
(batch, window, channels) and output ``denoised`` (batch, window, 3 x joints), the batch axis
dynamic, runs ``onnx.checker`` and an onnxruntime parity check at several batch sizes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import onnx
import onnxruntime as ort
import torch

from .model import ELDConfig, build, load_weights

INPUT_NAME, OUTPUT_NAME = "motion", "denoised"
PARITY_BATCHES = (1, 2, 37)
#: Inference windows start every 100 frames (20 frames of cross-fade between 120-frame windows):
#: as good as a smaller hop on the validation subjects for fewer windows (docs/RESULTS.md, "Inference
#: hop"). Training samples its windows independently of this.
INFERENCE_HOP = 100
PARITY_ATOL = 1e-4


def load_checkpoint(path: str) -> tuple[torch.nn.Module, dict]:
    checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    model = build(ELDConfig.from_dict(checkpoint["model_args"]))
    load_weights(model, checkpoint["state_dict"])
    model.eval()
    return model, checkpoint


def metadata(checkpoint: dict, model_name: str) -> dict[str, str]:
    pipeline = dict(checkpoint["pipeline"])
    if pipeline.get("blend", "crossfade") == "crossfade":  # SmoothNet keeps its windows at every frame
        pipeline["hop"] = min(INFERENCE_HOP, pipeline["window"])
        pipeline.pop("blend", None)  # the default: a model an add-on from before blend modes still loads
    if not pipeline.get("knee_prior", False):
        pipeline.pop("knee_prior", None)  # the default: a model an add-on from before the knee prior still loads
    history = checkpoint.get("history", [])
    best = checkpoint["training"].get("best_epoch")
    return {
        "eld.name": model_name,
        "eld.version": checkpoint["version"],
        "eld.config": json.dumps(checkpoint["model_args"]),
        "eld.config_name": checkpoint["config_name"],
        "eld.pipeline": json.dumps(pipeline),
        "eld.joint_names": json.dumps(list(pipeline["joint_names"])),
        "eld.parents": json.dumps(list(pipeline["parents"])),
        "eld.window": str(pipeline["window"]),
        "eld.hop": str(pipeline["hop"]),
        "eld.fps": str(pipeline["fps"]),
        "eld.coordinate_scale_cm": str(pipeline["coordinate_scale_cm"]),
        "eld.subjects": json.dumps(checkpoint["subjects"]),
        "eld.training": json.dumps({k: v for k, v in checkpoint["training"].items() if k != "data_dir"}),
        "eld.val_rmse_cm": str(next((h["val_rmse_cm"] for h in history if h["epoch"] == best), "")),
        "eld.epoch_seconds": json.dumps([round(float(h["seconds"]), 2) for h in history]),
        # optimiser steps and the last epoch's validation loss (checkpoints from before steps were kept: "")
        "eld.steps": str(sum(h["steps"] for h in history)) if all("steps" in h for h in history) else "",
        "eld.final_val_loss": str(history[-1]["val_loss"]) if history else "",
        "eld.val_losses": json.dumps([float(h["val_loss"]) for h in history]),  # whether it converged
    }


def export(checkpoint_path: str, out_path: str, name: str | None = None) -> float:
    """Export and check; returns the largest absolute difference between torch and onnxruntime."""
    model, checkpoint = load_checkpoint(checkpoint_path)
    cfg = model.cfg
    example = torch.zeros(2, cfg.window, cfg.n_inputs)
    os.makedirs(os.path.dirname(os.path.abspath(out_path)), exist_ok=True)
    temp = out_path + ".part"
    torch.onnx.export(
        model.for_inference(),
        (example,),
        temp,
        input_names=[INPUT_NAME],
        output_names=[OUTPUT_NAME],
        dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
        opset_version=17,
        dynamo=False,
    )
    proto = onnx.load(temp)
    for key, value in metadata(checkpoint, name or checkpoint["config_name"]).items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(proto)
    onnx.save(proto, temp)

    session = ort.InferenceSession(temp, providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(0)
    worst = 0.0
    for batch in PARITY_BATCHES:
        x = rng.uniform(-0.8, 0.8, size=(batch, cfg.window, cfg.n_inputs)).astype(np.float32)
        if cfg.mask_input:
            x[..., 3 * cfg.n_joints : 4 * cfg.n_joints] = rng.random((batch, cfg.window, cfg.n_joints)) < 0.1
        if cfg.rate_input:  # one rate per window, 24 to 240 fps
            x[..., -1] = rng.uniform(-1.0, np.log2(5.0), size=(batch, 1))
        with torch.no_grad():
            expected = model(torch.from_numpy(x)).numpy()
        got = session.run([OUTPUT_NAME], {INPUT_NAME: x})[0]
        np.testing.assert_allclose(got, expected, rtol=1e-3, atol=PARITY_ATOL)
        worst = max(worst, float(np.abs(got - expected).max()))
    os.replace(temp, out_path)
    print(f"exported {out_path}: onnxruntime parity max abs diff {worst:.2e} at batch sizes {PARITY_BATCHES}")
    return worst


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint")
    parser.add_argument("out")
    parser.add_argument("--name", default=None, help="model name in the metadata (default: the config name)")
    args = parser.parse_args(argv)
    export(args.checkpoint, args.out, args.name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
