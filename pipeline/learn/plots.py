"""Training curves as a PNG, drawn with OpenCV (no plotting library): one polyline per metric against the epoch,
each curve scaled to its own range (min and max printed in the legend), so losses of different sizes share a plot."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

COLOURS = [(200, 60, 30), (30, 140, 30), (30, 30, 200), (160, 30, 160), (20, 140, 200), (90, 90, 90),
           (0, 200, 200), (120, 60, 0), (0, 90, 160), (200, 0, 120), (60, 160, 120), (0, 0, 0)]  # BGR, all distinct


def plot_curves(
    history: list[dict], keys: list[str], path: Path, title: str = "", size: tuple[int, int] = (720, 420)
) -> None:
    """Write ``path`` (PNG): ``history`` is a list of per-epoch records with an ``epoch`` field and the ``keys``."""
    width, height = size
    left, right, top = 60, 20, 40
    image = np.full((height + 18 * len(keys), width, 3), 255, np.uint8)
    plot_w, plot_h = width - left - right, height - top - 40
    cv2.rectangle(image, (left, top), (left + plot_w, top + plot_h), (0, 0, 0), 1)
    cv2.putText(image, title, (left, 25), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    epochs = np.array([r["epoch"] for r in history], dtype=np.float64)
    span = max(epochs.max() - epochs.min(), 1.0) if len(epochs) else 1.0
    for k, key in enumerate(keys):
        values = np.array([r.get(key, np.nan) for r in history], dtype=np.float64)
        finite = np.isfinite(values)
        if not finite.any():
            continue
        lo, hi = float(values[finite].min()), float(values[finite].max())
        scale = (hi - lo) or 1.0
        xs = left + (epochs[finite] - epochs.min()) / span * plot_w
        ys = top + plot_h - (values[finite] - lo) / scale * plot_h
        colour = COLOURS[k % len(COLOURS)]
        cv2.polylines(image, [np.stack([xs, ys], 1).round().astype(np.int32)], False, colour, 2, cv2.LINE_AA)
        label = f"{key}: {values[finite][0]:.4g} -> {values[finite][-1]:.4g} (range {lo:.4g}..{hi:.4g})"
        cv2.putText(
            image, label, (left, top + plot_h + 30 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv2.LINE_AA
        )
    cv2.putText(image, "epoch", (left + plot_w - 45, top + plot_h + 15), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image):
        raise OSError(f"{path}: could not write the plot")
