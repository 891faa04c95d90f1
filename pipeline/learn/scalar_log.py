"""TensorBoard scalars of a training (``train.tensorboard``): event files under ``<train entry>/tensorboard/``.

Every numeric field of an epoch's ``metrics.jsonl`` record (``lr``, ``seconds``, ``loss*``, ``val_*``) is a scalar
tagged with its key at step ``epoch`` (1-based), and the no-correction validation error of each axis is logged beside
it as ``no_correction/val_<axis>_cm|deg`` (the same per epoch, so TensorBoard draws it as a flat reference). A resumed
training writes a new event file for the epochs after the checkpoint. ``tensorboard`` is an optional dependency
(``pip install 'calibpipe[tensorboard]'``), imported only when the option is on.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.errors import ConfigError

if TYPE_CHECKING:
    from torch.utils.tensorboard import SummaryWriter

TENSORBOARD = "tensorboard"  # the folder, inside the stage's output folder


def open_scalar_log(out_dir: Path) -> SummaryWriter:
    """A writer into ``out_dir / TENSORBOARD``; a ConfigError when the tensorboard package is missing."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise ConfigError("train.tensorboard: the tensorboard package is not installed; "
                          "pip install 'calibpipe[tensorboard]' (or set train.tensorboard: false)") from None
    return SummaryWriter(log_dir=str(out_dir / TENSORBOARD))


def log_epoch(writer: SummaryWriter, record: dict, baseline: dict[str, float]) -> None:
    """Log one ``metrics.jsonl`` record at step ``record["epoch"]`` and the ``baseline`` (no-correction error per
    ``val_*`` key) beside it, then flush, so that the event file holds every finished epoch."""
    step = record["epoch"]
    for key, value in record.items():
        if key != "epoch" and isinstance(value, (int, float)) and not isinstance(value, bool):
            writer.add_scalar(key, value, step)
    for key, value in baseline.items():
        writer.add_scalar(f"no_correction/{key}", value, step)
    writer.flush()
