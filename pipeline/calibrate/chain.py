"""The trained chain of calibrate: one LCCNet per miscalibration range, widest first, run from an initial guess.

A ``model.pt`` written by the train stage (:func:`pipeline.learn.training.model_file`) carries its weights, the range it
was trained on (``max_translation_m``, ``max_rotation_deg``), its cache key, its architecture (the ``model`` config
section) and its network input (height, width, depth interpolation, ``max_depth_m``), so a chain can be loaded from
files alone (``calibpipe calibrate --models DIR``) without the config that trained it.

Conventions (:mod:`pipeline.core.geometry`): clouds are ``(n, 3)`` float32 in the camera optical frame under the current
guess; each model predicts a correction ``C`` (``p <- C @ p``), the cloud is moved and re-rendered for the next model
(:func:`pipeline.learn.evaluation.chain`), and the refined extrinsic is ``T = C_k @ ... @ C_1 @ T_initial``.

Axes a model has not learned are held: ``model.pt`` records the final validation error of each axis (x, y, z in cm,
roll, pitch, yaw in degrees) beside the no-correction error of the same perturbations, and a model moves an axis
only where its error is at least ``min_axis_gain`` (``calibrate.min_axis_gain``) below that baseline
(:meth:`TrainedModel.applied_axes`). A network that left, say, the forward offset unlearned predicts noise there;
applying it would make the result worse than the guess it started from. Axes that no model of the chain moves keep
the initial guess (:attr:`ModelChain.held_axes`) and the report says so. RGB goes in as
the network sees it in training: the camera image converted BGR -> RGB and resized to the input size with
:func:`pipeline.data.precompute.resize_rgb`, in ``[0, 1]``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from pipeline.core.camera import PinholeCamera
from pipeline.config import config_from_dict
from pipeline.errors import ConfigError, InputError
from pipeline.learn.evaluation import AXES_R, AXES_T, chain
from pipeline.learn.model.lccnet import LCCNet
from pipeline.data.precompute import resize_rgb

__all__ = ["AXES", "ModelFileError", "TrainedModel", "ModelChain", "load_model", "find_model_files"]

MODEL_FILE = "model.pt"
AXES = AXES_T + AXES_R  # x, y, z, roll, pitch, yaw: the order of the six booleans of an axis mask


class ModelFileError(InputError):
    """A model file is missing, unreadable, or was not written by calibpipe's train stage."""


@dataclass
class TrainedModel:
    path: Path  # the model.pt it came from
    stage: str  # range name, e.g. "50cm_5deg"
    key: str  # cache key of the train stage that wrote it
    max_translation_m: float  # per-axis offset range it was trained on, metres
    max_rotation_deg: float  # per-axis angle range it was trained on, degrees
    input: dict  # {"height", "width", "interpolation", "max_depth_m"}
    validation: dict  # {"error": {axis: value}, "baseline": {axis: value}}, cm and degrees; {} if none was run
    network: LCCNet

    def applied_axes(self, min_axis_gain: float) -> np.ndarray:
        """Six booleans (:data:`AXES`): where the validation error is at least ``min_axis_gain`` (a fraction) below
        the no-correction baseline. An axis without figures is not applied."""
        error, baseline = self.validation.get("error", {}), self.validation.get("baseline", {})
        return np.array([axis in error and axis in baseline and error[axis] <= (1.0 - min_axis_gain) * baseline[axis]
                         for axis in AXES])


def load_model(path: Path, device: torch.device) -> TrainedModel:
    """A trained network from ``model.pt``; :class:`ModelFileError` naming the file and what is missing."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except FileNotFoundError:
        raise ModelFileError(f"{path}: no such model file") from None
    except Exception as exc:  # torch raises several types for a file that is not a checkpoint
        raise ModelFileError(f"{path}: not a calibpipe model file ({type(exc).__name__})") from None
    missing = [k for k in ("model", "stage", "max_translation_m", "max_rotation_deg", "architecture", "input",
                           "validation")
               if not isinstance(state, dict) or k not in state]
    if missing:
        raise ModelFileError(f"{path}: not a calibpipe model file of this version (missing {', '.join(missing)}; "
                             "retrain with calibpipe train)")
    try:
        architecture = config_from_dict({"model": state["architecture"]}).model
    except ConfigError as exc:
        raise ModelFileError(f"{path}: bad architecture ({exc})") from None
    size = (int(state["input"]["height"]), int(state["input"]["width"]))
    network = LCCNet(architecture, size, feature_stride=architecture.feature_stride, load_rgb_weights=False)
    network.load_state_dict(state["model"])
    network.to(device).eval()
    return TrainedModel(Path(path), str(state["stage"]), str(state.get("key", "")), float(state["max_translation_m"]),
                        float(state["max_rotation_deg"]), dict(state["input"]), dict(state["validation"]), network)


def find_model_files(folder: Path) -> list[Path]:
    """Every ``model.pt`` under ``folder`` (a train cache folder or a folder of copied model files, ``*.pt``)."""
    if not folder.is_dir():
        raise ModelFileError(f"--models {folder}: not a folder")
    files = sorted(folder.rglob(MODEL_FILE)) or sorted(folder.glob("*.pt"))
    if not files:
        raise ModelFileError(f"--models {folder}: no model.pt (or *.pt) files in it")
    return files


class ModelChain:
    """Trained models ordered widest range first; all must share one network input. Each model moves only its
    :meth:`~TrainedModel.applied_axes` at ``min_axis_gain``. With ``start_stage`` the chain starts at that range's
    model and the wider ones are left out (an initial guess known to be closer than the widest range). An
    offsets-pretraining network (``train.pretrain``,
    trained without rotation, ``max_rotation_deg == 0``, to initialise the first range) is left out: it sits beside
    the ranges in a train cache folder given as ``--models``, but it is no calibration stage."""

    def __init__(self, models: list[TrainedModel], min_axis_gain: float, start_stage: str | None = None) -> None:
        models = [m for m in models if m.max_rotation_deg > 0]
        if not models:
            raise ModelFileError("no trained models to run")
        self.models = sorted(models, key=lambda m: (-m.max_rotation_deg, -m.max_translation_m))
        if start_stage is not None:
            names = [m.stage for m in self.models]
            if start_stage not in names:
                raise ModelFileError(f"calibrate.start_stage: no model of the range {start_stage!r} "
                                     f"(the models are of: {', '.join(names)})")
            self.models = self.models[names.index(start_stage):]
        self.min_axis_gain = float(min_axis_gain)
        self.axis_masks = [m.applied_axes(self.min_axis_gain) for m in self.models]
        first = self.models[0].input
        for m in self.models[1:]:
            if m.input != first:
                raise ModelFileError(f"{m.path}: network input {m.input} differs from {self.models[0].path}'s {first}; "
                                     "a chain must share one input")
        self.input_size = (int(first["height"]), int(first["width"]))
        self.interpolation = str(first["interpolation"])
        self.max_depth_m = float(first["max_depth_m"])

    @property
    def widest(self) -> TrainedModel:
        return self.models[0]

    @property
    def held_axes(self) -> list[str]:
        """The axes (:data:`AXES`) that no model of the chain moves: they keep the initial guess."""
        return [axis for axis, moved in zip(AXES, np.any(self.axis_masks, axis=0)) if not moved]

    def network_rgb(self, images_bgr: list[np.ndarray]) -> torch.Tensor:
        """``(n, 3, h, w)`` float32 in [0, 1]: the images as the networks were trained on them."""
        h, w = self.input_size
        rgb = [resize_rgb(cv2.cvtColor(image, cv2.COLOR_BGR2RGB), w, h) for image in images_bgr]
        if not rgb:
            return torch.zeros((0, 3, h, w))
        return torch.from_numpy(np.stack(rgb)).permute(0, 3, 1, 2).float().div_(255.0)

    def refine(self, images_bgr: list[np.ndarray], clouds_lidar: list[np.ndarray], camera: PinholeCamera,
               T_initial: np.ndarray, batch_size: int) -> np.ndarray:
        """``(n, 4, 4)`` refined ``T_cam_lidar`` per frame, each from ``T_initial`` through the whole chain."""
        clouds = [((T_initial[:3, :3] @ c.T.astype(np.float64)).T + T_initial[:3, 3]).astype(np.float32)
                  for c in clouds_lidar]
        n = len(clouds)
        residuals = chain([m.network for m in self.models], self.network_rgb(images_bgr), clouds,
                          np.tile(np.eye(4), (n, 1, 1)), [camera] * n, self.input_size, self.interpolation,
                          self.max_depth_m, batch_size, self.axis_masks)
        return np.einsum("nij,jk->nik", residuals[-1], T_initial)

    def describe(self) -> list[dict]:
        """The models as the report lists them."""
        return [{"stage": m.stage, "key": m.key, "path": str(m.path), "max_translation_m": m.max_translation_m,
                 "max_rotation_deg": m.max_rotation_deg, "validation": m.validation,
                 "applied_axes": [axis for axis, on in zip(AXES, mask) if on]}
                for m, mask in zip(self.models, self.axis_masks)]
