"""The denoiser: an onnxruntime session over a shipped or user-chosen ELD model (no bpy here).

onnxruntime is imported lazily (only when a model is loaded), sessions are cached per model file
and thread count, and everything the pipeline needs (joint set, window, normalisation, fill mode)
is read from the model's own metadata.

Threads: each session runs single-threaded, and batches of windows go to it from several threads
at once. The recurrent layers split badly over cores inside one run (two threads: 1.25x one),
while two runs side by side come close to 2x.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from .core.blocks import frame_blocks
from .core.detect import correction_gate, jitter_cm, jitter_gate
from .core.feet import hold_feet
from .core.geometry import place_lost_knees, project_bone_lengths
from .core.jointset import MODEL_JOINTS
from .core.normalize import body_scale
from .core.options import SHIPPED_MODELS
from .core.pipeline import PipelineSettings, denoise_positions, fill_missing
from .core.rotations import finite_points

MODELS_DIR = os.path.join(os.path.dirname(__file__), "models")
INPUT_NAME, OUTPUT_NAME = "motion", "denoised"


class ModelError(RuntimeError):
    """The model file is missing, corrupt, or not an ELD model this add-on understands."""


def shipped_model_path(name: str) -> str:
    return os.path.join(MODELS_DIR, f"{name}.onnx")


@dataclass
class Denoiser:
    path: str
    name: str
    version: str
    settings: PipelineSettings
    metadata: dict[str, str] = field(repr=False)
    _session: object = field(repr=False)
    threads: int = 1  # batches of windows run side by side (0: one per core)

    def run_windows(self, windows: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """(batch, window, channels) -> (batch, window, 3 joints); a model that answers otherwise is refused."""
        out = self._session.run([OUTPUT_NAME], {INPUT_NAME: np.ascontiguousarray(windows, dtype=np.float32)})[0]
        expected = (len(windows), self.settings.window, 3 * len(self.settings.joint_names))
        if out.shape != expected:
            raise ModelError(f"{os.path.basename(self.path)} gave output of shape {out.shape}, not {expected}")
        if not np.isfinite(out).all():
            bad = int((~np.isfinite(out)).any(axis=(1, 2)).sum())
            raise ModelError(
                f"{os.path.basename(self.path)} gave NaN or infinite output in {bad} of {len(out)} windows"
            )
        return out

    def body_scale(self, rest_lengths_cm: npt.NDArray | None) -> float:
        if rest_lengths_cm is None or not self.settings.reference_bone_lengths_cm:
            return 1.0
        return body_scale(np.asarray(rest_lengths_cm), np.asarray(self.settings.reference_bone_lengths_cm))

    def jitter_share(
        self,
        joint_positions: npt.NDArray,  # (frames, 22, 3) cm, Y up, NaN where missing
        missing_mask: npt.NDArray[np.bool_],
        rest_lengths_cm: npt.NDArray | None = None,
        fps: float | None = None,
    ) -> tuple[float, float]:
        """(share of the model's correction the take's own jitter allows, its estimated jitter in cm
        of the reference body): 0 for a take with nothing to remove (see core.detect.jitter_gate)."""
        seen = np.where(np.asarray(missing_mask, dtype=bool)[..., None], np.nan, joint_positions)
        per_joint = jitter_cm(seen, 1.0 / self.body_scale(rest_lengths_cm))
        level = float(np.nanmedian(per_joint)) if np.isfinite(per_joint).any() else float("nan")
        return jitter_gate(per_joint, self.settings.fps if fps is None else fps), level

    def gated_denoise(
        self,
        joint_positions: npt.NDArray,  # (frames, 22, 3) cm, Y up, NaN where missing
        missing_mask: npt.NDArray[np.bool_],
        rest_lengths_cm: npt.NDArray | None = None,
        enforce_bone_lengths: bool = True,
        fps: float | None = None,
        keep_foot_contacts: bool = False,
    ) -> tuple[npt.NDArray[np.float64], float, float]:
        """(cleaned positions, the share of the model's correction taken, the take's jitter in cm).

        The share is what both the take's jitter and the correction's allow: a take with nothing to
        remove is left as it is without a model run, and a correction without jitter in it (the
        model reshaping motion it has already cleaned, as in a second pass) is not taken
        (core.detect.correction_gate). ``keep_foot_contacts`` holds planted feet (core.feet), by
        the same share: a take the gate leaves alone keeps its feet as they are."""
        share, level = self.jitter_share(joint_positions, missing_mask, rest_lengths_cm, fps)
        positions, guessed = self._prepared(joint_positions, missing_mask)
        if share <= 0.0 and not guessed.any():
            return positions.copy(), 0.0, level  # nothing to fill and nothing to remove: no model run
        raw = self._model_positions(positions, missing_mask, rest_lengths_cm, fps)
        cm_per_unit = 1.0 / self.body_scale(rest_lengths_cm)
        full = self._finish(raw, positions, guessed, 1.0, rest_lengths_cm, enforce_bone_lengths, fps)
        correction = np.where(guessed[..., None], np.nan, positions - full)
        share = min(share, correction_gate(jitter_cm(correction, cm_per_unit)))
        cleaned = full
        if share < 1.0:
            cleaned = self._finish(raw, positions, guessed, share, rest_lengths_cm, enforce_bone_lengths, fps)
        if keep_foot_contacts:
            cleaned = self.hold_feet(cleaned, share, rest_lengths_cm, fps, level)
        return cleaned, share, level

    def hold_feet(
        self, cleaned, share: float, rest_lengths_cm=None, fps: float | None = None, jitter_cm: float = float("nan")
    ) -> npt.NDArray:
        """Keep Foot Contacts on a cleanup that took ``share`` of the model's correction: planted
        feet held by that share (core.feet), the planted limits of a take with ``jitter_cm`` (its
        estimate before the cleanup); a take the gate left alone (share 0) keeps its feet."""
        if share <= 0.0:
            return cleaned
        cm_per_unit = 1.0 / self.body_scale(rest_lengths_cm)
        fps = self.settings.fps if fps is None else fps
        return hold_feet(cleaned, fps, cm_per_unit, weight=min(share, 1.0), jitter_cm=jitter_cm)

    def denoise(
        self,
        joint_positions: npt.NDArray,  # (frames, 22, 3) cm, Y up, NaN where missing
        missing_mask: npt.NDArray[np.bool_],
        rest_lengths_cm: npt.NDArray | None = None,  # (22,) the rig's rest bone lengths
        enforce_bone_lengths: bool = True,
        fps: float | None = None,  # the take's rate (None: the model's own)
        share: float = 1.0,  # how much of the model's correction the seen joints take
    ) -> npt.NDArray[np.float64]:
        """Cleaned positions: windowed inference, the seen joints moved ``share`` of the way to the
        model's result, then (optionally) rest bone lengths enforced, the missing joints (the
        model's guesses) taking the corrections from the seen ones."""
        positions, guessed = self._prepared(joint_positions, missing_mask)
        if share <= 0.0 and not guessed.any():
            return positions.copy()  # nothing to fill and nothing to remove: no model run
        raw = self._model_positions(positions, missing_mask, rest_lengths_cm, fps)
        return self._finish(raw, positions, guessed, share, rest_lengths_cm, enforce_bone_lengths, fps)

    @staticmethod
    def _prepared(joint_positions, missing_mask) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
        """(positions as float64, (frames, 22) the joints the model guesses: missing or not finite)."""
        positions = np.asarray(joint_positions, dtype=np.float64)
        return positions, np.asarray(missing_mask, dtype=bool) | ~finite_points(positions)

    def _model_positions(self, positions, missing_mask, rest_lengths_cm, fps) -> npt.NDArray[np.float64]:
        scale = self.body_scale(rest_lengths_cm)
        return denoise_positions(
            positions, missing_mask, self.run_windows, self.settings, scale, threads=self.threads, fps=fps
        )

    def _finish(self, cleaned, positions, guessed, share, rest_lengths_cm, enforce_bone_lengths, fps=None):
        """The seen joints moved ``share`` of the way to the model's ``cleaned``, the guessed ones kept
        joined to them (the offset the seen ones keep from the model carried across their frames),
        then rest bone lengths, and a knee lost between frames where it was seen turned as it was there
        (core.geometry.place_lost_knees)."""
        if share < 1.0:
            offset = fill_missing(positions - cleaned, guessed, "interpolate")  # at the seen frames: what is not taken
            guesses = cleaned + (1.0 - share) * np.where(np.isfinite(offset), offset, 0.0)
            cleaned = np.where(guessed[..., None], guesses, positions + share * (cleaned - positions))
        if not enforce_bone_lengths or rest_lengths_cm is None:
            return cleaned
        rest, projected = np.asarray(rest_lengths_cm), np.empty_like(cleaned)

        # in blocks, one after another: short loops over whole rows that a second thread only slows
        for block in frame_blocks(len(cleaned)):
            projected[block] = project_bone_lengths(cleaned[block], rest, free=guessed[block])
        return place_lost_knees(projected, guessed, rest, self.settings.fps if fps is None else fps)


def _settings_from_metadata(meta: dict[str, str], path: str) -> PipelineSettings:
    try:
        values = json.loads(meta["eld.pipeline"])
        values["joint_names"] = tuple(values["joint_names"])
        values["parents"] = tuple(values["parents"])
        values["reference_bone_lengths_cm"] = tuple(values.get("reference_bone_lengths_cm", ()))
        settings = PipelineSettings(**values)
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelError(f"{os.path.basename(path)} is not an ELD model (metadata: {exc})") from exc
    if settings.joint_names != MODEL_JOINTS:
        raise ModelError(f"{os.path.basename(path)} uses another joint set than this add-on")
    return settings


@lru_cache(maxsize=8)
def _load(path: str, mtime: float, threads: int) -> Denoiser:
    try:
        import onnxruntime as ort
    except ImportError as exc:  # the extension carries its own wheels; this means a broken install
        raise ModelError(f"onnxruntime is not available: {exc}") from exc
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1  # the threads run whole batches side by side (see the top)
    options.inter_op_num_threads = 1
    # No arena: onnxruntime's CPU arena keeps the peak of every run's activations for the session's
    # life; without it each run gives its memory back (docs/RESULTS.md, "onnxruntime's CPU arena").
    options.enable_cpu_mem_arena = False
    try:
        session = ort.InferenceSession(path, sess_options=options, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types for corrupt files
        raise ModelError(f"cannot load model {os.path.basename(path)}: {exc}") from exc
    meta = dict(session.get_modelmeta().custom_metadata_map)
    settings = _settings_from_metadata(meta, path)
    inputs = session.get_inputs()
    if [i.name for i in inputs] != [INPUT_NAME] or inputs[0].shape[1:] != [
        settings.window,
        3 * len(settings.joint_names)
        + (len(settings.joint_names) if settings.mask_input else 0)
        + (1 if settings.rate_input else 0),
    ]:
        raise ModelError(f"{os.path.basename(path)} has unexpected inputs {[(i.name, i.shape) for i in inputs]}")
    denoiser = Denoiser(path, meta.get("eld.name", "?"), meta.get("eld.version", "?"), settings, meta, session, threads)
    try:  # checked once, on a still window: a model that answers in the wrong shape or with NaN is refused here
        denoiser.run_windows(np.zeros((1, *inputs[0].shape[1:]), dtype=np.float32))
    except ModelError:
        raise
    except Exception as exc:  # onnxruntime's own errors for a graph that cannot run
        raise ModelError(f"{os.path.basename(path)} does not run: {str(exc)[:200]}") from exc
    return denoiser


def model_file(path_or_name: str) -> str:
    """The .onnx file of a shipped model name (``eld``, ``eld_paper``) or of a path, absolute."""
    path = shipped_model_path(path_or_name) if path_or_name in SHIPPED_MODELS else path_or_name
    return os.path.abspath(os.path.expanduser(path))


def load_model(path_or_name: str, threads: int = 0) -> Denoiser:
    """Load (or reuse) a model: a shipped name (``eld``, ``eld_paper``) or a path to an .onnx file."""
    path = model_file(path_or_name)
    if not os.path.isfile(path):
        raise ModelError(f"model file not found: {path}")
    denoiser = _load(path, os.path.getmtime(path), int(threads))
    _loaded[path] = denoiser
    return denoiser


_loaded: dict[str, Denoiser] = {}


def loaded_model(path_or_name: str) -> Denoiser | None:
    """The model already loaded from this file (any thread count), or None: never loads one."""
    return _loaded.get(model_file(path_or_name))
