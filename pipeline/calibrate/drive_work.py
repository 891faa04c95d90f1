"""One drive's whole calibration, the unit both the single-drive command and every batch task run.

:func:`calibrate_one` loads the chain's model files (by path, or by value as :class:`ModelBytes` where a worker
receives them; none: the refinement alone, ``--no-chain``), calibrates the drive into ``report_path`` with its overlays
beside it (:func:`~pipeline.calibrate.drive.calibrate_drive`) and, with ``tf_path``, writes the corrected tf edge as a
small MCAP (:mod:`.tf_result`) after the report. Conventions are those of the report (:mod:`.report`): ``T_cam_lidar``
maps LiDAR points into the camera optical frame, metres. The batch (:mod:`.batch`) runs it in a temporary folder per
task through :mod:`.executors`, which sit above this module: batch -> executors -> drive work.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from pipeline.calibrate.chain import ModelChain
from pipeline.calibrate.drive import calibrate_drive
from pipeline.calibrate.tf_result import write_tf_result
from pipeline.calibrate.user_inputs import DriveOptions
from pipeline.config import CalibrateConfig
from pipeline.core.device import device_for
from pipeline.learn.model_file import TrainedModel, load_model

__all__ = ["ModelBytes", "calibrate_one"]


@dataclass(frozen=True)
class ModelBytes:
    """One ``model.pt`` by value: its file name (for messages) and contents."""

    name: str
    data: bytes


def calibrate_one(drive: Path, report_path: Path, model_files: list[Path | ModelBytes], settings: CalibrateConfig,
                  options: DriveOptions, tf_path: Path | None = None, tf_with_initial: bool = False) -> dict:
    """Calibrate one drive into ``report_path`` (and ``tf_path``); the report, raising
    :class:`~pipeline.errors.CalibpipeError` for a user error."""
    if settings.threads:
        torch.set_num_threads(settings.threads)
    device = device_for(settings.device, "calibrate.device")
    chain = (ModelChain([_load(model, device) for model in model_files], settings.min_axis_gain,
                        settings.start_stage) if model_files else None)
    report_path.parent.mkdir(parents=True, exist_ok=True)
    report = calibrate_drive(drive, report_path, chain, settings, options, device)
    if tf_path is not None:
        write_tf_result(report, tf_path, tf_with_initial)
    return report


def _load(model: Path | ModelBytes, device: torch.device) -> TrainedModel:
    if isinstance(model, ModelBytes):
        return load_model(model.name, device, model.data)
    return load_model(model, device)
