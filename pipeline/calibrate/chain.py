"""The trained chain of calibrate: one LCCNet per miscalibration range, widest first, run from an initial guess.

The models come from ``model.pt`` files (:mod:`pipeline.learn.model_file`), which carry everything needed to run
them, so a chain can be loaded from files alone (``calibpipe calibrate --models DIR``) without the config that trained
it.

Conventions (:mod:`pipeline.core.geometry`): clouds are ``(n, 3)`` float32 in the camera optical frame under the current
guess; each model predicts a correction ``C`` (``p <- C @ p``), the cloud is moved and re-rendered for the next model
(:func:`pipeline.learn.evaluation.chain`), and the refined extrinsic is ``T = C_k @ ... @ C_1 @ T_initial``. The
depth images are rendered as the models were trained: the input size, interpolation, ``max_depth_m`` and depth encoding
of their ``model.pt`` ``input`` record (``linear`` for a file written before the encoding existed).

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

import cv2
import numpy as np
import torch

from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import AXES
from pipeline.data.precompute import resize_rgb
from pipeline.learn.evaluation import chain
from pipeline.learn.model_file import ModelFileError, TrainedModel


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
        self.depth_encoding = str(first["depth_encoding"])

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
                          self.max_depth_m, self.depth_encoding, batch_size, self.axis_masks)
        return np.einsum("nij,jk->nik", residuals[-1], T_initial)

    def describe(self) -> list[dict]:
        """The models as the report lists them."""
        return [{"stage": m.stage, "key": m.key, "path": str(m.path), "max_translation_m": m.max_translation_m,
                 "max_rotation_deg": m.max_rotation_deg, "validation": m.validation,
                 "applied_axes": [axis for axis, on in zip(AXES, mask) if on]}
                for m, mask in zip(self.models, self.axis_masks)]
