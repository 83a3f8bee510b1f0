"""The denoise options, defined once (pure Python).

The operator's properties and its redo panel (``props.denoise_options``), the batch's flags
(``batch.parser``) and the worker's arguments all come from :class:`DenoiseOptions`: adding an
option is one field here plus its use. Each field's metadata says how it is shown: its label and
tooltip, its choices or range, and its batch flag (``None``: not a batch flag).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from .jointmaps import PRESETS

SHIPPED_MODELS = ("eld", "eld_paper")
MODEL_ITEMS = (
    ("eld", "ELD", "The shipped default model (adaptive smoothing, heading, mask input)"),
    ("eld_paper", "ELD (paper)", "The paper's configuration, for comparison"),
    ("CUSTOM", "Custom File", "The model file set in the add-on preferences"),
)
RANGE_ITEMS = (
    ("ACTION", "Whole Action", "Every keyed frame of the action"),
    ("SCENE", "Scene Range", "The scene's start and end frames"),
    ("CUSTOM", "Custom", "The frames given below"),
)
JOINT_MAP_ITEMS = (
    (("AUTO", "Automatic", "The preset that matches the most bones"),)
    + tuple((name, preset.label, f"Bone names of {preset.label} rigs") for name, preset in PRESETS.items())
    + (("CUSTOM", "Custom", "The map stored on this armature"),)
)


class OptionError(ValueError):
    """An option's value is outside what it allows; the message names the option."""


def _option(default, label: str, description: str, *, flag=None, help=None, shown=True, **limits):  # noqa: A002
    """A field with how it is shown: ``flag`` is its batch flag (a bool's is the switch away from
    its default) with ``help`` (else the description), ``shown`` puts it in the panel and the redo
    panel; ``items`` (choices) or ``low``/``high`` (a range) limit it. ``turns_on`` names the switch
    that giving this value's flag also turns on (``--reduce-keys TOL_CM``); the panel shows the value
    under its switch, while the switch is on."""
    meta = dict(label=label, description=description, flag=flag, help=help or description, shown=shown, **limits)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class DenoiseOptions:
    model: str = _option(
        "eld", "Model", "The denoiser", flag="--model", help="eld (default), eld_paper, or a path to an .onnx model",
        items=MODEL_ITEMS,
    )  # fmt: skip
    strength: float = _option(
        1.0, "Strength", "Blend between the original (0) and the cleaned motion (1)", flag="--strength",
        help="0 keeps the original, 1 the cleaned motion", low=0.0, high=1.0, subtype="FACTOR",
    )  # fmt: skip
    frame_range: str = _option(
        "ACTION", "Frames", "Which frames to clean", flag="--frame-range",
        help="ACTION (default, every keyed frame) or START-END", items=RANGE_ITEMS,
    )  # fmt: skip
    frame_start: int = _option(1, "Start", "The first frame of a custom range")
    frame_end: int = _option(250, "End", "The last frame of a custom range")
    only_selected: bool = _option(
        False, "Selected Bones Only", "Write only the selected bones (the others keep their keys)"
    )
    fill_gaps: bool = _option(
        True, "Fill Gaps", "Missing keys, NaN keys, spikes and stretched bones go in as missing, for the model to fill",
        flag="--no-fill-gaps", help="refuse missing and NaN keys",
    )  # fmt: skip
    repair_faults: bool = _option(
        True, "Repair Faults", "What a body cannot do goes in as missing, for the model to fill: joints faster than "
        "25 m/s, bones spinning, left and right limbs swapped, a joint jumping off for a few frames",
        flag="--no-fault-repair", help="keep what a body cannot do (too fast, spinning, swapped, jumping) as it is",
    )  # fmt: skip
    enforce_bone_lengths: bool = _option(
        True, "Enforce Bone Lengths", "Put cleaned joints back at the rest pose's bone lengths",
        flag="--no-bone-lengths", help="do not enforce rest lengths",
    )  # fmt: skip
    keep_foot_contacts: bool = _option(
        True, "Keep Foot Contacts", "Hold planted feet where they rest, the legs solved to them (a take with no "
        "jitter to remove keeps its feet)", flag="--no-foot-contacts",
        help="do not hold planted feet",
    )  # fmt: skip
    keep_original: bool = _option(
        True, "Keep Original", "Keep a copy of the action as it was (fake user), to compare and revert"
    )
    joint_map: str = _option(
        "AUTO", "Joint Map", "Which model joint sits on which bone", flag="--joint-map",
        help=f"AUTO, {', '.join(list(PRESETS)[:-1])} or {list(PRESETS)[-1]}", items=JOINT_MAP_ITEMS,
    )  # fmt: skip
    reduce_keys: bool = _option(
        False, "Reduce Keys", "Key only the frames needed to keep every model joint within the key tolerance of the "
        "cleaned motion",
    )  # fmt: skip
    key_tolerance_cm: float = _option(
        0.1, "Key Tolerance (cm)", "How far Reduce Keys lets any model joint stray from the cleaned motion",
        flag="--reduce-keys", help="reduce keys: key only the frames needed to keep every model joint within "
        "TOL_CM cm of the cleaned motion (off by default; the panel's tolerance is 0.1)", low=0.001, high=10.0,
        turns_on="reduce_keys", metavar="TOL_CM",
    )  # fmt: skip
    # Not in the panel: the add-on preferences give these to the operator, the batch its own.
    custom_model_path: str = _option("", "Custom Model", "The .onnx file used when the model is CUSTOM", shown=False)
    threads: int = _option(
        0, "Threads", "CPU threads for the denoiser and the pose stages (0: every core)", shown=False
    )

    def __post_init__(self):
        for f in fields(self):
            value, meta = getattr(self, f.name), f.metadata
            if "low" in meta and not meta["low"] <= value <= meta["high"]:
                raise OptionError(f"{f.name.replace('_', ' ')} must be between {meta['low']} and {meta['high']}, "
                                  f"not {value}")  # fmt: skip
            if "items" in meta and value not in [item[0] for item in meta["items"]]:
                choices = ", ".join(item[0] for item in meta["items"])
                raise OptionError(f"{f.name.replace('_', ' ')} must be one of {choices}, not {value!r}")
        if self.model == "CUSTOM" and not self.custom_model_path:
            raise OptionError("no custom model file is set (the add-on preferences, or the batch's --model PATH)")
        if self.frame_range == "CUSTOM" and self.frame_start > self.frame_end:
            raise OptionError(f"the frame range {self.frame_start}-{self.frame_end} ends before it starts")

    @property
    def model_file(self) -> str:
        """The model to load: a shipped name, or the custom file's path."""
        return self.custom_model_path if self.model == "CUSTOM" else self.model

    @property
    def custom_range(self) -> tuple[int, int] | None:
        return (self.frame_start, self.frame_end) if self.frame_range == "CUSTOM" else None


def shown_fields():
    """The fields the panel and the redo panel show, in order."""
    return [f for f in fields(DenoiseOptions) if f.metadata["shown"]]


def flag_fields():
    """The fields with a batch flag, in order."""
    return [f for f in fields(DenoiseOptions) if f.metadata["flag"]]
