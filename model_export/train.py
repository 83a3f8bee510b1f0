"""Train ELD (or the BRA and SmoothNet comparators) on the CMU takes, split by subject.

    python -m model_export.train --config eld --out checkpoints/eld.pt
    python -m model_export.train --config eld_paper --out checkpoints/eld_paper.pt
    python -m model_export.train --smoke --out /tmp/smoke.pt      # < 1 minute, for the tests
    python -m model_export.train --config bra --budget-s 3600 --resume   # an hour now, more later

A long run can be spread over sittings: after every epoch the run's whole state (weights, optimiser,
schedules, random streams, history) is saved beside ``--out`` as ``<out>.progress``; ``--budget-s``
stops after the first epoch that ends past it, and ``--resume`` goes on from there as if the run
had not stopped (the same weights as one run, on the same thread count). The state is kept when
the run is done, so that a run without a cosine schedule may be resumed with more ``--epochs`` than
it began with, when its loss has not flattened; remove it to train the same run anew.

Corruption is sampled on the fly (jitter over a range of SNR and sigma, gaps, occlusions, spikes),
so every epoch sees new noise on the same clean windows. The loss is the paper's eq. 4:
0.98 x position (mean squared error) + 0.02 x bone length (mean absolute error), in model space;
SmoothNet's own for ``smoothnet``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch

from eld_blender.core.jointset import MODEL_PARENTS
from eld_blender.core.pipeline import PipelineSettings

from .data import (
    SPLIT,
    Augment,
    epoch_windows,
    load_split,
    make_example,
    reference_bone_lengths,
    sample_window,
    training_corruption,
)
from .model import CONFIGS, ELDConfig, build, load_weights

# ----------------------------------------------------------------------------- defaults
DEFAULTS = dict(
    config="eld",  # a name in model.CONFIGS
    data_dir=os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "cmu"),
    out="checkpoints/eld.pt",
    epochs=0,  # 0: the config's own (TRAINING); paper: 30
    batch_size=96,  # paper: 96
    lr=1e-3,  # Adam
    hop=0,  # training windows start every `hop` frames (random phase each epoch); 0: the config's own
    window=0,  # frames per model window; 0: the config's own (smoothnet: chosen among 32, 64 and 128)
    seed=0,
    threads=2,
    smoke=False,
    ablate="",  # comma-separated ablations to apply (files in ablations/, see ABLATIONS_DIR)
    init="",  # a checkpoint of the same config to start from (fine-tuning); "" trains from scratch
    relative_floor_cm=2.0,  # the relative loss's floor (see RELATIVE_FLOOR); smaller weighs small jitter more
    budget_s=0.0,  # stop after the first epoch that ends this many seconds in, its progress kept (0: no limit)
    resume=False,  # go on from <out>.progress, the last finished epoch of this same run, if there is one
)
#: How a run is sat, which its checkpoint does not record (a run in sittings exports as one run) ...
SITTING_ONLY_ARGS = ("budget_s", "resume")
#: ... and all that may differ between its sittings (--resume): where it runs, not what it trains.
SITTING_ARGS = ("data_dir", "threads", *SITTING_ONLY_ARGS)
# Each improvement of `eld` over `eld_paper` can be undone to measure what it brings: one small
# config file per ablation beside this file (ablations/NAME.json: "model" fields of ELDConfig and
# "training" choices to replace), named with --ablate NAME[,NAME].
ABLATIONS_DIR = Path(__file__).with_name("ablations")


def ablations() -> list[str]:
    return sorted(p.stem for p in ABLATIONS_DIR.glob("*.json"))


def ablated(cfg: ELDConfig, choices: dict, name: str) -> tuple[ELDConfig, dict]:
    """The config and training choices with ``ablations/name.json`` applied."""
    change = json.loads((ABLATIONS_DIR / f"{name}.json").read_text())
    model = {k: tuple(v) if isinstance(v, list) else v for k, v in change.get("model", {}).items()}
    training = dict(change.get("training", {}))
    if "augment" in training:
        training["augment"] = Augment(**training["augment"])
    return replace(cfg, **model), dict(choices, **training)


# Per-config training choices beyond the model itself. The paper's settings (and the BRA comparator,
# trained like it) use none of our changes.
PAPER_TRAINING = dict(
    fill="zero",  # the paper's M ⊙ X: missing coordinates are 0
    heading=False,
    augment=Augment(),
    dropout=None,  # keep the config's 0.5
    epochs=30,  # paper: 30
    hop=4,  # windows every 4 frames: the paper's 30 epochs assume far more windows than every 30 frames give
    relative_loss=False,
    cosine=False,
    root_track=False,
    loss="paper",  # eq. 4 (POSITION_WEIGHT, BONE_WEIGHT); "smoothnet": SmoothNet's L1 terms (SMOOTHNET_ACCEL_WEIGHT)
    amsgrad=False,
    lr_decay=1.0,  # the learning rate times this after each epoch
    context=0,  # > window: each window cut from the middle of this many corrupted frames (see batches)
    knee_prior=False,  # a knee seen in no frame goes in at 0 (the paper's M ⊙ X), not bent the way the body faces
)
TRAINING = {
    "eld_paper": PAPER_TRAINING,
    "eld": dict(
        # gaps filled in each joint's offset from its parent (docs/RESULTS.md, "Gaps filled along the chain")
        fill="chain",
        heading=True,
        # a quarter of the windows up to 3x faster; captured at 22 to 250 fps, the model told the
        # rate (rate_input): docs/RESULTS.md, "Fast-motion augmentation" and "Frame rates"
        augment=Augment(mirror=True, bone_scale=0.1, speed=0.2, fast=3.0, fast_share=0.25, rates=(22.0, 250.0)),
        dropout=0.1,
        epochs=20,
        hop=10,
        relative_loss=True,
        cosine=True,
        root_track=True,
        loss="paper",
        amsgrad=False,
        lr_decay=1.0,
        context=0,
        # a knee seen in no frame goes in bent the way the body faces, not at 0 (docs/RESULTS.md, "A knee never seen")
        knee_prior=True,
    ),
    "bra": PAPER_TRAINING,
    # SmoothNet's own recipe: L1 + 0.1 x L1 of the acceleration, Adam (amsgrad), lr x 0.95 an epoch
    "smoothnet": dict(
        PAPER_TRAINING,
        fill="interpolate",  # no mask input: gaps filled linearly before it, as a user would
        root_track=True,  # the root's path is smoothed too, as every other coordinate
        epochs=20,
        hop=8,
        loss="smoothnet",
        amsgrad=True,
        lr_decay=0.95,
        context=120,  # a 64-frame window's gaps are filled from the 28 frames either side, as in a take
    ),
}
POSITION_WEIGHT, BONE_WEIGHT = 0.98, 0.02  # paper, eq. 4
SMOOTHNET_ACCEL_WEIGHT = 0.1  # SmoothNet: L1 on positions + 0.1 x L1 on second differences
VERSION = "0.1.0"
# -----------------------------------------------------------------------------


# Relative loss: each window's error is divided by its input's error (plus this floor, 2 cm
# in model units), so that clean-ish windows count as much as hopeless ones (SNR 1 dB is about 40 cm).
RELATIVE_FLOOR = (2.0 / 120.0) ** 2


def loss_terms(
    pred: torch.Tensor,
    target: torch.Tensor,
    parents: torch.Tensor,
    inputs: torch.Tensor | None = None,
    floor: float = RELATIVE_FLOOR,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Position MSE and bone-length MAE, both in model space. (batch, window, 3J) tensors.
    With ``inputs``, each window's terms are divided by that window's input position MSE."""
    b, t, _ = pred.shape
    p = pred.reshape(b, t, -1, 3)
    g = target.reshape(b, t, -1, 3)
    position = torch.mean((p - g) ** 2, dim=(1, 2, 3))
    # bones hang from the root at the origin (with root_track the root's channels hold its path)
    p = torch.cat([torch.zeros_like(p[:, :, :1]), p[:, :, 1:]], dim=2)
    g = torch.cat([torch.zeros_like(g[:, :, :1]), g[:, :, 1:]], dim=2)
    child = torch.arange(1, p.shape[2])
    parent = parents[1:]
    pred_len = torch.linalg.norm(p[:, :, child] - p[:, :, parent], dim=-1)
    true_len = torch.linalg.norm(g[:, :, child] - g[:, :, parent], dim=-1)
    bone = torch.mean(torch.abs(pred_len - true_len), dim=(1, 2))
    if inputs is not None:
        scale = torch.mean((inputs[..., : pred.shape[-1]] - target) ** 2, dim=(1, 2)) + floor
        position, bone = position / scale, bone / scale.sqrt()
    return position.mean(), bone.mean()


def smoothnet_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """SmoothNet's loss: L1 on positions plus SMOOTHNET_ACCEL_WEIGHT x L1 on the second differences in
    time. (batch, window, 3J) tensors in model space."""
    position = torch.mean(torch.abs(pred - target))
    accel = torch.mean(torch.abs(torch.diff(pred, n=2, dim=1) - torch.diff(target, n=2, dim=1)))
    return position + SMOOTHNET_ACCEL_WEIGHT * accel


def clip_frames(window: int, context: int) -> int:
    """Frames of the clip each training window is cut from: the window, or its ``context`` if longer."""
    return max(window, context)


def batches(takes, settings, reference, aug, rng, batch_size, hop, fixed_corruption_seed=None, context=0):
    """(inputs, targets) batches over the takes' windows. With ``context`` longer than the window,
    each window is the middle of ``context`` corrupted frames."""
    length = clip_frames(settings.window, context)
    first = (length - settings.window) // 2
    if first:  # windows a divisor of first apart (one of them at first): the same example, fewer windows made
        settings = replace(settings, hop=max(d for d in range(1, settings.window + 1) if first % d == 0))
    pairs = epoch_windows(takes, length, hop, rng)
    for i in range(0, len(pairs), batch_size):
        xs, ys = [], []
        for k, (take_index, start) in enumerate(pairs[i : i + batch_size]):
            local = rng if fixed_corruption_seed is None else np.random.default_rng(fixed_corruption_seed + i + k)
            clean, fps = sample_window(takes[take_index], start, length, aug, local)
            noisy, missing = training_corruption(clean, local)
            x, y = make_example(clean, noisy, missing, settings, reference, fps, first)
            xs.append(x)
            ys.append(y)
        yield torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ys))


def training_loss(pred, x, y, parents, choices, floor) -> torch.Tensor:
    """The config's training loss of a batch's predictions ``pred`` for inputs ``x``, targets ``y``."""
    if choices["loss"] == "smoothnet":
        return smoothnet_loss(pred, y)
    position, bone = loss_terms(pred, y, parents, x if choices["relative_loss"] else None, floor)
    return POSITION_WEIGHT * position + BONE_WEIGHT * bone


def evaluate_loss(model, takes, settings, reference, hop, parents, choices) -> tuple[float, float]:
    """Validation loss (the config's own, without the relative weighting) and position RMSE in cm
    (reference body), with a fixed corruption seed (and fixed capture rates from the config's)."""
    model.eval()
    total, sq, count, windows = 0.0, 0.0, 0, 0
    rng = np.random.default_rng(1234)
    aug = Augment(rates=choices["augment"].rates)
    plain = dict(choices, relative_loss=False)
    with torch.no_grad():
        for x, y in batches(takes, settings, reference, aug, rng, 256, hop, 99, choices["context"]):
            pred = model(x)
            total += float(training_loss(pred, x, y, parents, plain, RELATIVE_FLOOR)) * len(x)
            sq += float(torch.sum((pred - y) ** 2))
            count += y.numel()
            windows += len(x)
    model.train()
    rmse_cm = float(np.sqrt(sq / count)) * settings.coordinate_scale_cm
    return total / max(1, windows), rmse_cm


def _configured(args: argparse.Namespace) -> tuple[ELDConfig, dict]:
    """The model config and training choices of ``--config``, with the ablations undone."""
    choices = TRAINING[args.config]
    cfg: ELDConfig = CONFIGS[args.config]
    if choices["dropout"] is not None:
        cfg = replace(cfg, dropout=choices["dropout"])
    if args.window:
        cfg = replace(cfg, window=args.window)
    for name in filter(None, args.ablate.split(",")):
        cfg, choices = ablated(cfg, choices, name)
    return cfg, choices


def _data(args: argparse.Namespace, cfg: ELDConfig, choices: dict):
    """(train takes, validation takes, reference bone lengths, the pipeline settings)."""
    t0 = time.time()
    train_takes = load_split(args.data_dir, SPLIT["train"], limit=2 if args.smoke else None)
    val_takes = load_split(args.data_dir, SPLIT["val"], limit=1 if args.smoke else None)
    reference = reference_bone_lengths(train_takes)
    settings = PipelineSettings(
        window=cfg.window,
        fill=choices["fill"],
        mask_input=cfg.mask_input,
        heading=choices["heading"],
        root_track=choices["root_track"],
        rate_input=cfg.rate_input,
        # SmoothNet's windows start at every frame and are averaged; the others cross-fade (export.INFERENCE_HOP)
        hop=1 if cfg.arch == "smoothnet" else min(PipelineSettings.hop, cfg.window),
        blend="mean" if cfg.arch == "smoothnet" else "crossfade",
        knee_prior=choices["knee_prior"],
        reference_bone_lengths_cm=tuple(float(v) for v in reference),
    )
    frames = sum(len(t.positions) for t in train_takes)
    print(
        f"config {args.config}: {len(train_takes)} train takes ({frames} frames), {len(val_takes)} val takes; "
        f"data loaded in {time.time() - t0:.1f} s",
        flush=True,
    )
    return train_takes, val_takes, reference, settings


def _model(args: argparse.Namespace, cfg: ELDConfig):
    model = build(cfg)
    if args.init:
        start_from = torch.load(args.init, map_location="cpu", weights_only=False)
        if start_from["model_args"] != cfg.to_dict():
            raise SystemExit(f"{args.init} is not a {args.config} model with these settings")
        load_weights(model, start_from["state_dict"])
        print(f"starting from {args.init}", flush=True)
    print(f"parameters: {sum(p.numel() for p in model.parameters()):,}", flush=True)
    return model


def _epoch(model, optimizer, scheduler, epoch_batches, parents, choices, floor, smoke: bool) -> list[float]:
    """One pass over the training windows; the losses of its steps."""
    losses = []
    for step, (x, y) in enumerate(epoch_batches):
        if smoke and step >= 3:
            break
        loss = training_loss(model(x), x, y, parents, choices, floor)
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        if scheduler is not None:
            scheduler.step()
        losses.append(float(loss.detach()))
    return losses


def train(args: argparse.Namespace) -> dict | None:
    """Train ``--config`` on the training subjects; the checkpoint keeps the best validation epoch.
    None where ``--budget-s`` stopped the run before its last epoch (``--resume`` goes on with it)."""
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)
    t0 = time.time()
    cfg, choices = _configured(args)
    train_takes, val_takes, reference, settings = _data(args, cfg, choices)
    model = _model(args, cfg)
    floor = (args.relative_floor_cm / settings.coordinate_scale_cm) ** 2
    optimizer = torch.optim.Adam(model.parameters(), lr=args.lr, amsgrad=choices["amsgrad"])
    parents = torch.as_tensor(MODEL_PARENTS)
    epochs = args.epochs or (1 if args.smoke else choices["epochs"])
    hop = args.hop or choices["hop"]
    batch_size = 8 if args.smoke else args.batch_size
    length = clip_frames(settings.window, choices["context"])
    steps_per_epoch = len(epoch_windows(train_takes, length, hop, np.random.default_rng(0))) // batch_size
    scheduler = (
        torch.optim.lr_scheduler.CosineAnnealingLR(optimizer, T_max=max(1, epochs * steps_per_epoch))
        if choices["cosine"]
        else None
    )
    decay = choices["lr_decay"]  # per epoch (SmoothNet); the others keep theirs
    epoch_scheduler = torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=decay) if decay != 1.0 else None
    history, best, first_epoch = [], None, 1
    progress = args.out + ".progress"
    if args.resume and os.path.exists(progress):
        state = torch.load(progress, map_location="cpu", weights_only=False)
        now = _run(args)
        before = state["run"].get("epochs") or (1 if args.smoke else choices["epochs"])  # 0: the config's own
        changed = sorted(
            k for k in state["run"].keys() | now.keys() if k != "epochs" and state["run"].get(k) != now.get(k)
        ) + (["epochs"] if epochs != before else [])
        # a run whose loss has not flattened goes on for more epochs: its rates do not depend on how many
        longer = changed == ["epochs"] and epochs > before and scheduler is None
        if changed and not longer:
            why = " (a cosine schedule is fixed by its epochs)" if changed == ["epochs"] and scheduler else ""
            raise SystemExit(
                f"{progress} is another run's (it differs in {changed}{why}): remove it, or resume that run"
            )
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        for schedule, key in ((scheduler, "scheduler"), (epoch_scheduler, "epoch_scheduler")):
            if schedule is not None:
                schedule.load_state_dict(state[key])
        rng.bit_generator.state = state["numpy_rng"]
        torch.set_rng_state(state["torch_rng"])
        history, best, first_epoch = state["history"], state["best"], state["epoch"] + 1
        print(f"resuming {progress} after epoch {state['epoch']} of {epochs}", flush=True)
    for epoch in range(first_epoch, epochs + 1):
        start = time.time()
        epoch_batches = batches(
            train_takes, settings, reference, choices["augment"], rng, batch_size, hop, context=choices["context"]
        )
        losses = _epoch(model, optimizer, scheduler, epoch_batches, parents, choices, floor, args.smoke)
        if epoch_scheduler is not None:
            epoch_scheduler.step()
        seconds = time.time() - start
        val_loss, val_rmse = evaluate_loss(model, val_takes, settings, reference, 120, parents, choices)
        history.append(
            dict(
                epoch=epoch,
                steps=len(losses),
                train_loss=float(np.mean(losses)),
                val_loss=val_loss,
                val_rmse_cm=val_rmse,
                seconds=seconds,
            )
        )
        print(
            f"epoch {epoch:3d}  train {np.mean(losses):.5f}  val {val_loss:.5f}  val RMSE {val_rmse:.2f} cm  "
            f"{seconds:.1f} s/epoch",
            flush=True,
        )
        if best is None or val_rmse < best["val_rmse_cm"]:
            best = dict(history[-1], state_dict={k: v.detach().clone() for k, v in model.state_dict().items()})
        _save_progress(progress, args, epoch, model, optimizer, scheduler, epoch_scheduler, rng, history, best)
        if epoch < epochs:
            if args.budget_s and time.time() - t0 >= args.budget_s:
                print(f"stopped after epoch {epoch} of {epochs} ({time.time() - t0:.0f} s): go on with --resume",
                      flush=True)  # fmt: skip
                return None
    checkpoint = {
        "model_args": cfg.to_dict(),
        "config_name": args.config,
        "state_dict": best["state_dict"],
        "pipeline": asdict(settings),
        "subjects": {k: list(v) for k, v in SPLIT.items()},
        "training": dict(
            {k: v for k, v in vars(args).items() if k not in SITTING_ONLY_ARGS},
            augment=asdict(choices["augment"]),
            best_epoch=best["epoch"],
        ),
        "history": history,
        "version": VERSION,
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    torch.save(checkpoint, args.out)
    if os.path.exists(progress + ".tmp"):  # the state itself is kept: a run may be lengthened (see the top)
        os.remove(progress + ".tmp")
    print(
        f"saved {args.out} (best epoch {best['epoch']}, val RMSE {best['val_rmse_cm']:.2f} cm, "
        f"{np.mean([h['seconds'] for h in history]):.1f} s/epoch, total {time.time() - t0:.0f} s)",
        flush=True,
    )
    return checkpoint


def _run(args: argparse.Namespace) -> dict:
    """The arguments that make a run what it is (not SITTING_ARGS), its checkpoint's path absolute."""
    run = {k: v for k, v in vars(args).items() if k not in SITTING_ARGS}
    return dict(run, out=os.path.abspath(args.out))


def _save_progress(path, args, epoch, model, optimizer, scheduler, epoch_scheduler, rng, history, best) -> None:
    """The run's whole state after ``epoch``, written whole or not at all (a stop mid-write keeps the last)."""
    state = dict(
        run=_run(args),
        epoch=epoch,
        model=model.state_dict(),
        optimizer=optimizer.state_dict(),
        scheduler=scheduler.state_dict() if scheduler is not None else None,
        epoch_scheduler=epoch_scheduler.state_dict() if epoch_scheduler is not None else None,
        numpy_rng=rng.bit_generator.state,
        torch_rng=torch.get_rng_state(),
        history=history,
        best=best,
    )
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    torch.save(state, path + ".tmp")
    os.replace(path + ".tmp", path)


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for key, value in DEFAULTS.items():
        if isinstance(value, bool):
            parser.add_argument(f"--{key.replace('_', '-')}", action="store_true", default=value)
        else:
            parser.add_argument(f"--{key.replace('_', '-')}", type=type(value), default=value)
    args = parser.parse_args(argv)
    if args.config not in CONFIGS:
        parser.error(f"--config must be one of {sorted(CONFIGS)}")
    if args.budget_s < 0:
        parser.error("--budget-s must be 0 (no limit) or more")
    unknown = set(filter(None, args.ablate.split(","))) - set(ablations())
    if unknown:
        parser.error(f"unknown ablation {sorted(unknown)}; known: {ablations()}")
    return args


if __name__ == "__main__":
    train(parse_args())
