"""``model.pt``: what the train stage writes for one range, and reading it back without the training config.

A model file is a ``torch.save`` dict (:func:`model_contents`): ``model`` (the state dict), ``stage`` (the range
name), ``key`` (the train stage's cache key), ``max_translation_m`` and ``max_rotation_deg`` (the per-axis range it was
trained on, metres and degrees), ``architecture`` (the ``model`` config section), ``input`` (``height``, ``width``,
``interpolation``, ``max_depth_m``, ``depth_encoding`` of the network input; a file written before
``depth_encoding`` existed was trained on ``linear`` depth and reads as such) and ``validation`` (``{"error": {axis:
value}, "baseline": {axis: value}}``, axes x, y, z in cm and roll, pitch, yaw in degrees, the final model beside no
correction of the same perturbations). :func:`load_model` rebuilds the network from the file alone (``calibpipe
calibrate --models DIR``); :func:`check_fits` refuses a file whose weights do not fit a config's network. Files are
written atomically.

Every torch file calibpipe reads (model files, training checkpoints, ``train.init_weights``, the model bytes a batch
worker receives) goes through :func:`read_torch_file`, which loads with ``weights_only=True``: tensors, plain Python
containers and numbers only, never an arbitrary pickled object (which could run code when loaded). So everything
written into these files is plain Python or tensors, never numpy scalars.
"""

from __future__ import annotations

import hashlib
import io
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.config import Config, StageRange, config_from_dict, to_plain
from pipeline.core.atomic_files import replacing
from pipeline.core.depth import DEPTH_ENCODINGS
from pipeline.core.geometry import AXES
from pipeline.errors import ConfigError, InputError
from pipeline.learn.model.lccnet import LCCNet

MODEL_FILE = "model.pt"


class ModelFileError(InputError):
    """A model file is missing, unreadable, or was not written by calibpipe's train stage."""


@dataclass
class TrainedModel:
    path: Path  # the model.pt it came from
    stage: str  # range name, e.g. "50cm_5deg"
    key: str  # cache key of the train stage that wrote it
    max_translation_m: float  # per-axis offset range it was trained on, metres
    max_rotation_deg: float  # per-axis angle range it was trained on, degrees
    input: dict  # {"height", "width", "interpolation", "max_depth_m", "depth_encoding"}
    validation: dict  # {"error": {axis: value}, "baseline": {axis: value}}, cm and degrees; {} if none was run
    network: LCCNet

    def applied_axes(self, min_axis_gain: float) -> np.ndarray:
        """Six booleans (:data:`AXES`): where the validation error is at least ``min_axis_gain`` (a fraction) below
        the no-correction baseline. An axis without figures is not applied."""
        error, baseline = self.validation.get("error", {}), self.validation.get("baseline", {})
        return np.array([axis in error and axis in baseline and error[axis] <= (1.0 - min_axis_gain) * baseline[axis]
                         for axis in AXES])


def read_torch_file(path: Path | str, data: bytes | None = None, what: str = "model file") -> Any:
    """The contents of a ``torch.save`` file (or of its bytes ``data``, ``path`` then only names it), loaded with
    ``weights_only=True`` on the CPU; :class:`ModelFileError` in one line naming the file when it is missing, is not a
    torch file, or holds anything beyond tensors and plain Python values (refused unread: unpickling such an object
    can run code). ``what`` names the kind of file in the messages."""
    try:
        return torch.load(io.BytesIO(data) if data is not None else path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise ModelFileError(f"{path}: no such {what}") from None
    except pickle.UnpicklingError as exc:
        if "unsupported global" in str(exc).lower():  # torch's words for a pickled object it did not build
            raise ModelFileError(f"{path}: refused: it holds Python objects beyond tensors and plain values, which "
                                 f"could run code when loaded (a calibpipe {what} holds none)") from None
        raise ModelFileError(f"{path}: not a calibpipe {what} (UnpicklingError)") from None
    except Exception as exc:  # torch raises several types for a file that is not a torch file
        raise ModelFileError(f"{path}: not a calibpipe {what} ({type(exc).__name__})") from None


def model_file_digest(path: Path) -> dict:
    """The key material of a model file a config starts from (``train.init_weights``): its resolved path and SHA-256,
    read as bytes (nothing is unpickled, so ``calibpipe status`` never loads a model)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ModelFileError(f"{path}: no such model file") from None
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot read the model file ({exc.strerror})") from None
    return {"init_weights": str(path.resolve()), "sha256": hashlib.sha256(data).hexdigest()}


def load_model(path: Path | str, device: torch.device, data: bytes | None = None) -> TrainedModel:
    """A trained network from ``model.pt`` (or from its bytes ``data``, ``path`` then only names it);
    :class:`ModelFileError` naming the file and what is missing."""
    state = read_torch_file(path, data)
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
    network_input = {"depth_encoding": "linear", **state["input"]}  # files from before the encoding: LCCNet's
    if network_input["depth_encoding"] not in DEPTH_ENCODINGS:
        raise ModelFileError(f"{path}: unknown depth encoding {network_input['depth_encoding']!r} (expected one of "
                             f"{', '.join(DEPTH_ENCODINGS)})")
    size = (int(network_input["height"]), int(network_input["width"]))
    network = LCCNet(architecture, size, feature_stride=architecture.feature_stride, load_rgb_weights=False)
    network.load_state_dict(state["model"])
    network.set_output_range(float(state["max_translation_m"]), float(state["max_rotation_deg"]))
    network.to(device).eval()
    return TrainedModel(Path(path), str(state["stage"]), str(state.get("key", "")), float(state["max_translation_m"]),
                        float(state["max_rotation_deg"]), network_input, dict(state["validation"]), network)


def find_model_files(folder: Path) -> list[Path]:
    """Every ``model.pt`` under ``folder`` (a train cache folder or a folder of copied model files, ``*.pt``)."""
    if not folder.is_dir():
        raise ModelFileError(f"--models {folder}: not a folder")
    files = sorted(folder.rglob(MODEL_FILE)) or sorted(folder.glob("*.pt"))
    if not files:
        raise ModelFileError(f"--models {folder}: no model.pt (or *.pt) files in it (--no-chain refines the initial "
                             "guess without models)")
    return files


def model_contents(model: LCCNet, stage: StageRange, stage_key: str, config: Config, validation: dict) -> dict:
    """What ``model.pt`` holds: the weights and everything needed to run them without the training config (the
    architecture, the network input and the range) and the final validation figures (:func:`validation_summary`),
    read back by :func:`load_model`."""
    p = config.precompute
    return {"model": model.state_dict(), "stage": stage.name, "key": stage_key, "validation": validation,
            "max_translation_m": stage.max_translation_m, "max_rotation_deg": stage.max_rotation_deg,
            "architecture": to_plain(config.model),
            "input": {"height": p.input_height, "width": p.input_width, "interpolation": p.interpolation,
                      "max_depth_m": p.max_depth_m, "depth_encoding": p.depth_encoding}}


def check_fits(path: Path, config: Config) -> None:
    """Refuse a model file a config starts from (``train.init_weights``) whose weights do not fit the network
    ``config`` builds (:class:`ModelFileError` naming the file and the first tensor that differs)."""
    path = Path(path)
    trained = load_model(path, torch.device("cpu"))
    expected = LCCNet.from_config(config, load_rgb_weights=False).state_dict()
    found = trained.network.state_dict()
    for name, tensor in expected.items():
        if name not in found or found[name].shape != tensor.shape:
            got = tuple(found[name].shape) if name in found else "missing"
            raise ModelFileError(f"train.init_weights: {path} does not fit this config's network ({name}: {got} in "
                                 f"the file, {tuple(tensor.shape)} here; check model.* and precompute.input_*)")


def save_torch_atomic(obj: dict, path: Path) -> None:
    """``torch.save`` through a temporary sibling (a model file or a checkpoint that exists is complete), numpy values
    written as plain Python ones (:func:`plain_values`) so that :func:`read_torch_file` can read the file back."""
    with replacing(path) as tmp:
        torch.save(plain_values(obj), tmp)


def plain_values(value: Any) -> Any:
    """``value`` with every numpy scalar and array inside dicts, lists and tuples turned into Python numbers and lists
    (which ``weights_only`` loading accepts); tensors and everything else unchanged."""
    if isinstance(value, dict):
        return {k: plain_values(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(plain_values(v) for v in value)
    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    return value
