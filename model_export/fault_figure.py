"""The picture of a real solver fault repaired: 05_16's right leg before and after the add-on's cleanup.

    python -m model_export.fault_figure [--data ../shared/data/cmu] [--out docs/faults_05_16.png]

The take goes through the batch's own path (core.cleanup.clean_take on the BVH's bones, Repair Faults
on, the default): the right knee's and ankle's speed, and the ankle's height, before and after,
the repaired frames shaded.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from eld_blender.core.bvh import read_bvh
from eld_blender.core.cleanup import clean_take, fault_runs
from eld_blender.core.cmu import CMU_LEAD_IN_FRAMES
from eld_blender.core.detect import FAULT_SPEED_MPS
from eld_blender.core.jointset import CMU_BVH_JOINT_MAP, MODEL_JOINTS
from eld_blender.core.skeleton import local_transforms
from eld_blender.inference import load_model

TAKE = "05_16.bvh.gz"


def draw(data_dir: Path, out: Path) -> dict:
    motion = read_bvh(data_dir / TAKE).frames(CMU_LEAD_IN_FRAMES)
    translations, rotations = local_transforms(motion)
    resolved = CMU_BVH_JOINT_MAP.resolve(motion.skeleton.joint_names)
    result = clean_take(motion.skeleton, rotations, translations, resolved, load_model("eld"), fps=motion.fps)
    before, after = result.original_positions, result.cleaned_positions  # cm (the BVH's units)
    speed = {name: np.linalg.norm(np.diff(p, axis=0), axis=-1) * motion.fps / 100.0 for name, p in
             (("before", before), ("after", after))}  # fmt: skip
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    knee, ankle = MODEL_JOINTS.index("rShin"), MODEL_JOINTS.index("rFoot")
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6.5), constrained_layout=True)
    for first, last in fault_runs(result.missing[:, [knee, ankle]].any(axis=1)):
        for ax in (top, bottom):
            ax.axvspan(first, last, color="tab:orange", alpha=0.15, lw=0)
    for joint, label in ((knee, "knee"), (ankle, "ankle")):
        top.plot(speed["before"][:, joint], lw=0.8, label=f"right {label}, as captured")
        top.plot(speed["after"][:, joint], lw=1.2, label=f"right {label}, cleaned")
    top.axhline(FAULT_SPEED_MPS, color="black", ls="--", lw=0.8, label=f"{FAULT_SPEED_MPS:g} m/s")
    top.set(title=f"{TAKE}: the solver spins the right leg (repaired frames shaded)", ylabel="speed (m/s)")
    top.legend(ncol=3, fontsize=8)
    for positions, label in ((before, "as captured"), (after, "cleaned")):
        bottom.plot(positions[:, ankle, 1], lw=1.0, label=f"right ankle height, {label}")
    bottom.set(xlabel="frame (120 fps, from the first captured frame)", ylabel="height (cm)")
    bottom.legend(fontsize=8)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return {"top_speed_before_mps": float(speed["before"].max()), "top_speed_after_mps": float(speed["after"].max()),
            **{k: result.summary[k] for k in ("faults_found", "fault_frames_repaired")}}  # fmt: skip


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"))
    parser.add_argument("--out", default="docs/faults_05_16.png")
    args = parser.parse_args(argv)
    print(draw(Path(args.data), Path(args.out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
