"""Training curves (``curves.png``) and the TensorBoard scalars of ``train.tensorboard``."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from pipeline.config import config_from_dict
from pipeline.errors import ConfigError
from pipeline.learn.plots import SIZE, curves_figure, plot_curves
from pipeline.learn.scalar_log import TENSORBOARD, log_epoch, open_scalar_log

HISTORY = [
    {"epoch": 1, "lr": 3e-4, "loss": 2.0, "loss_cloud": 0.5, "val_x_cm": 20.0, "val_y_cm": 18.0, "val_z_cm": 16.0,
     "val_roll_deg": 2.0, "val_pitch_deg": 1.5, "val_yaw_deg": 1.0, "val_mean_translation_cm": 18.0},
    {"epoch": 2, "lr": 3e-4, "loss": 1.0, "loss_cloud": math.nan, "val_x_cm": 10.0, "val_y_cm": 9.0,
     "val_roll_deg": 1.0, "val_pitch_deg": 0.5, "val_yaw_deg": 0.25, "val_mean_translation_cm": 9.5},
]  # epoch 2: loss_cloud NaN, val_z_cm missing
BASELINE = {"val_x_cm": 25.0, "val_y_cm": 24.0, "val_z_cm": 23.0, "val_roll_deg": 2.5, "val_pitch_deg": 2.25,
            "val_yaw_deg": 2.0}


def _lines(ax) -> dict[str, tuple[list, list]]:
    """Solid lines by legend label: (x data, y data)."""
    return {line.get_label(): (list(line.get_xdata()), list(line.get_ydata()))
            for line in ax.get_lines() if line.get_linestyle() == "-"}


def _dashed(ax) -> list[tuple[str, float]]:
    """Dashed lines as (colour, y value): horizontal lines hold the same y at both ends."""
    out = []
    for line in ax.get_lines():
        if line.get_linestyle() == "--":
            y = list(line.get_ydata())
            assert y[0] == y[-1]
            out.append((line.get_color(), y[0]))
    return out


def test_panels_hold_the_losses_on_a_log_axis_and_each_axis_beside_its_dashed_baseline() -> None:
    figure = curves_figure(HISTORY, BASELINE, "train.50cm_5deg")
    losses, offsets, angles = figure.axes
    assert figure.get_suptitle() == "train.50cm_5deg"
    assert losses.get_yscale() == "log" and offsets.get_yscale() == "linear"
    assert angles.get_xlabel() == "epoch"
    assert (offsets.get_ylabel(), angles.get_ylabel()) == ("validation error, cm", "validation error, degrees")
    loss_lines = _lines(losses)
    assert set(loss_lines) == {"loss", "loss_cloud"}  # lr, val_* and val_mean_* are not losses
    assert loss_lines["loss"] == ([1.0, 2.0], [2.0, 1.0])
    assert loss_lines["loss_cloud"][1][0] == 0.5 and math.isnan(loss_lines["loss_cloud"][1][1])
    offset_lines = _lines(offsets)
    assert list(offset_lines) == ["x", "y", "z"]
    assert offset_lines["x"] == ([1.0, 2.0], [20.0, 10.0])
    assert offset_lines["z"][1][0] == 16.0 and math.isnan(offset_lines["z"][1][1])  # missing -> a gap
    assert {k: v[1] for k, v in _lines(angles).items()} == {"roll": [2.0, 1.0], "pitch": [1.5, 0.5],
                                                           "yaw": [1.0, 0.25]}
    colours = {line.get_label(): line.get_color() for line in offsets.get_lines() + angles.get_lines()}
    assert _dashed(offsets) == [(colours["x"], 25.0), (colours["y"], 24.0), (colours["z"], 23.0)]
    assert _dashed(angles) == [(colours["roll"], 2.5), (colours["pitch"], 2.25), (colours["yaw"], 2.0)]
    assert _dashed(losses) == []


def test_one_epoch_without_scl_or_validation_draws_a_png_of_the_set_size(tmp_path: Path) -> None:
    path = tmp_path / "out" / "curves.png"
    plot_curves([{"epoch": 1, "loss": 0.75, "loss_calibration": math.nan}], {}, path, "train.s1")
    image = cv2.imread(str(path))
    assert image is not None and image.shape == (SIZE[1], SIZE[0], 3)
    assert [p.name for p in path.parent.iterdir()] == ["curves.png"]  # no temporary file left
    losses, offsets, angles = curves_figure([{"epoch": 1, "loss": 0.75}], {}, "").axes
    assert _lines(losses) == {"loss": ([1.0], [0.75])} and losses.get_xlim() == (0.5, 1.5)
    assert _lines(offsets) == {} and _lines(angles) == {}


def test_tensorboard_without_the_package_is_a_config_error_naming_the_option(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # the import fails as if it were not installed
    with pytest.raises(ConfigError) as error:
        open_scalar_log(tmp_path)
    message = str(error.value)
    assert "train.tensorboard" in message and "pip install 'calibpipe[tensorboard]'" in message
    assert "\n" not in message and not (tmp_path / TENSORBOARD).exists()


def test_tensorboard_event_file_holds_every_epoch_and_the_baseline(tmp_path: Path) -> None:
    accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    writer = open_scalar_log(tmp_path)
    for record in HISTORY:
        log_epoch(writer, record, {"val_x_cm": 25.0})
    writer.close()
    events = accumulator.EventAccumulator(str(tmp_path / TENSORBOARD))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert tags == {"lr", "loss", "loss_cloud", "val_x_cm", "val_y_cm", "val_z_cm", "val_roll_deg", "val_pitch_deg",
                    "val_yaw_deg", "val_mean_translation_cm", "no_correction/val_x_cm"}

    def series(tag: str) -> list[tuple[int, float]]:
        return [(e.step, e.value) for e in events.Scalars(tag)]

    assert series("loss") == [(1, 2.0), (2, 1.0)]
    assert series("val_z_cm") == [(1, 16.0)]
    assert series("val_yaw_deg") == [(1, 1.0), (2, 0.25)]
    assert series("no_correction/val_x_cm") == [(1, 25.0), (2, 25.0)]
    assert series("lr") == [(1, float(np.float32(3e-4))), (2, float(np.float32(3e-4)))]
    assert np.isnan(series("loss_cloud")[1][1])


def test_the_train_key_names_tensorboard_only_when_it_is_on() -> None:
    from stages.train import specs

    default = specs(config_from_dict({}))[0].config["train"]
    assert "tensorboard" not in default  # entries trained before the option stay cached
    assert specs(config_from_dict({"train": {"tensorboard": True}}))[0].config["train"] == {**default,
                                                                                          "tensorboard": True}
