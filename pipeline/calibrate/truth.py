"""Scoring calibration reports against a known truth (the synthetic drives' ``*.truth.json``).

Errors are ``E = T_estimate @ inv(T_true)`` read per axis: x, y, z of its translation in cm and its XYZ Euler angles
(roll, pitch, yaw about the camera axes) in degrees, as :mod:`pipeline.core.geometry` defines them. A report's spread
covers its error when the error on every axis the chain moved is at most 3 times its spread (held axes claim no spread).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from pipeline.core.geometry import AXES, invert_transform, matrix_to_euler_xyz


def axis_errors(T_estimate: np.ndarray, T_true: np.ndarray) -> dict:
    """``{"translation_cm": [x, y, z], "rotation_deg": [roll, pitch, yaw]}`` of ``T_estimate`` against ``T_true``."""
    E = T_estimate @ invert_transform(T_true)
    return {
        "translation_cm": (E[:3, 3] * 100).tolist(),
        "rotation_deg": np.rad2deg(matrix_to_euler_xyz(E[:3, :3])).tolist(),
    }


def truth_row(report_path: Path, truth_path: Path) -> dict:
    """One drive's ``truth.json`` row: the initial and final errors, acceptance, held axes, and spread coverage."""
    report = json.loads(report_path.read_text())
    truth = json.loads(truth_path.read_text())
    T_true = np.array(truth["T_cam_lidar"]["matrix"])
    initial = axis_errors(np.array(report["initial"]["T_cam_lidar"]), T_true)
    final = axis_errors(np.array(report["result"]["T_cam_lidar"]), T_true)
    u = report["uncertainty"]
    errors = np.abs(np.concatenate([final["translation_cm"], final["rotation_deg"]]))
    spreads = u["spread_translation_cm"] + u["spread_rotation_deg"]  # null on a held axis (and where undefined)
    covered = all(spread is not None and error <= 3 * spread
                  for axis, error, spread in zip(AXES, errors, spreads) if axis not in u["held_axes"])
    return {
        "drive": truth["drive"],
        "initial_error": initial,
        "final_error": final,
        "accepted": report["quality"]["accepted"],
        "held_axes": u["held_axes"],
        "spread_covers_final_error_3sigma": covered,
        "initial_mean_abs": [
            float(np.mean(np.abs(initial["translation_cm"]))),
            float(np.mean(np.abs(initial["rotation_deg"]))),
        ],
        "final_mean_abs": [
            float(np.mean(np.abs(final["translation_cm"]))),
            float(np.mean(np.abs(final["rotation_deg"]))),
        ],
    }


def truth_metrics(rows: list[dict], accepted: int) -> dict:
    """The means over drives of :func:`truth_row` rows (mean absolute error over the three axes, initial and final)."""
    initial = np.mean([r["initial_mean_abs"] for r in rows], axis=0)
    final = np.mean([r["final_mean_abs"] for r in rows], axis=0)
    return {"drives": len(rows), "accepted": accepted,
            "initial_mean_translation_cm": float(initial[0]), "initial_mean_rotation_deg": float(initial[1]),
            "final_mean_translation_cm": float(final[0]), "final_mean_rotation_deg": float(final[1])}
