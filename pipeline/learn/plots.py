"""Training curves (``curves.png``) drawn with matplotlib's Agg canvas (no display, no pyplot state).

Three panels against the epoch (1-based, as ``metrics.jsonl`` numbers it): the training losses (every ``loss*`` key)
on a log y-axis; the validation error per offset axis in cm (``val_<axis>_cm``); the same for the angles in degrees
(``val_<axis>_deg``). Each validation axis has its no-correction baseline (the mean absolute fixed validation
perturbation) as a dashed line in the curve's colour. A key missing from a record, or a NaN, leaves a gap; the
``val_mean_*`` averages are not drawn (they are the panels' means). matplotlib is imported when a plot is drawn, so
importing this module (and ``calibpipe --help``) does not load it.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import TYPE_CHECKING

from pipeline.core.atomic_files import replacing

if TYPE_CHECKING:
    from matplotlib.figure import Figure

SIZE = (720, 900)  # pixels of curves.png, width x height
DPI = 100
PANELS = (("loss", "", "training loss"), ("val_", "_cm", "validation error, cm"),
          ("val_", "_deg", "validation error, degrees"))  # (key prefix, key suffix, y label)


def _panel_keys(history: list[dict], baseline: dict[str, float], prefix: str, suffix: str) -> list[str]:
    """The keys of one panel in the order they first appear in ``history``, then in ``baseline``."""
    keys = dict.fromkeys(k for record in history for k in record)
    keys.update(dict.fromkeys(baseline))
    return [k for k in keys if k.startswith(prefix) and k.endswith(suffix) and not k.startswith("val_mean_")]


def _value(record: dict, key: str) -> float:
    value = record.get(key)
    return float(value) if isinstance(value, (int, float)) else math.nan


def curves_figure(history: list[dict], baseline: dict[str, float], title: str) -> Figure:
    """The figure of :func:`plot_curves` (``SIZE`` pixels at ``DPI``), for tests to read its axes and lines."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    figure = Figure(figsize=(SIZE[0] / DPI, SIZE[1] / DPI), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(len(PANELS), 1, sharex=True)
    epochs = [_value(record, "epoch") for record in history]
    for ax, (prefix, suffix, ylabel) in zip(axes, PANELS):
        for key in _panel_keys(history, baseline, prefix, suffix):
            label = key.removeprefix("val_").removesuffix(suffix) if prefix == "val_" else key
            (line,) = ax.plot(epochs, [_value(record, key) for record in history], marker="o", markersize=3,
                              label=label)
            if math.isfinite(baseline.get(key, math.nan)):
                ax.axhline(baseline[key], color=line.get_color(), linestyle="--", linewidth=1)
        if prefix == "loss":
            ax.set_yscale("log")
        else:
            ax.set_ylim(bottom=0)
            ax.set_title("dashed: no correction", fontsize="small", loc="right")
        ax.set_ylabel(ylabel)
        ax.grid(True, which="major", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="small", ncol=3 if prefix == "val_" else 1)
        else:
            ax.text(0.5, 0.5, "no data", transform=ax.transAxes, ha="center", va="center")
    finite = [e for e in epochs if math.isfinite(e)]
    if finite:  # half an epoch either side, so that a single epoch is not a degenerate range
        axes[-1].set_xlim(min(finite) - 0.5, max(finite) + 0.5)
    axes[-1].set_xlabel("epoch")
    axes[-1].xaxis.set_major_locator(MaxNLocator(integer=True, min_n_ticks=1))
    figure.suptitle(title)
    return figure


def plot_curves(history: list[dict], baseline: dict[str, float], path: Path, title: str = "") -> None:
    """Write ``path`` (PNG, atomically): ``history`` is ``metrics.jsonl``'s records (an ``epoch`` field, ``loss*``
    and ``val_*`` keys), ``baseline`` the no-correction validation error per ``val_<axis>_cm|deg`` key."""
    buffer = io.BytesIO()
    curves_figure(history, baseline, title).savefig(buffer, format="png")
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp:
        tmp.write_bytes(buffer.getvalue())
