"""The calibration report: ``report.json`` pieces, and the ROS snippets for the result.

Conventions (:mod:`pipeline.core.geometry`): ``T_cam_lidar`` maps LiDAR points into the camera optical frame; the
correction from the initial guess to the result is ``Delta = T_result @ inv(T_initial)``, a transform of the camera
frame (``p <- Delta @ p`` moves the cloud projected with the initial guess onto the result), read as x, y, z in cm
and roll, pitch, yaw in degrees about the camera axes. ROS snippets publish ``T_parent_child`` for a named
parent/child pair: ``ros2 run tf2_ros static_transform_publisher`` (the flag form of ROS 2 Humble and later) and a
URDF fixed ``<joint>`` whose ``rpy`` is the same fixed-axis roll, pitch, yaw as calibpipe's (``R = Rz Ry Rx``).
The report schema is documented in docs/calibrate.md; ``SCHEMA_VERSION`` is bumped on any
change that removes or renames a field.
"""

from __future__ import annotations

from importlib import metadata
from pathlib import Path

import numpy as np

from pipeline.calibrate.chain import ModelChain
from pipeline.calibrate.estimate import ChainEstimate
from pipeline.calibrate.gate import GateDecision
from pipeline.calibrate.observability import Observability
from pipeline.calibrate.refine import Refinement, Search
from pipeline.calibrate.selection import DriveSelection
from pipeline.calibrate.views import DriveViews
from pipeline.core.geometry import (
    AXES,
    describe_transform,
    invert_transform,
    matrix_to_euler_xyz,
    matrix_to_quaternion_xyzw,
    rotation_angle,
)

__all__ = ["SCHEMA_VERSION", "result_section", "correction_section", "ros_snippets", "build_report"]

SCHEMA_VERSION = 3  # 3: the refinement section; no chain: per-frame corrections, spreads and models empty


def result_section(T_cam_lidar: np.ndarray) -> dict:
    """``T_cam_lidar`` (4x4), ``translation_m``, ``quaternion_xyzw``, ``rpy_deg`` and the inverse ``T_lidar_cam``."""
    reading = describe_transform(T_cam_lidar)
    return {"T_cam_lidar": reading["matrix"], "translation_m": reading["translation_m"],
            "quaternion_xyzw": reading["quaternion_xyzw"], "rpy_deg": reading["rpy_deg"],
            "T_lidar_cam": invert_transform(T_cam_lidar).tolist()}


def correction_section(T_initial: np.ndarray, T_result: np.ndarray) -> dict:
    """How far the result moved from the initial guess, in the camera frame (cm, degrees)."""
    delta = T_result @ invert_transform(T_initial)
    return {"translation_cm": (delta[:3, 3] * 100.0).tolist(),
            "rotation_deg": np.rad2deg(matrix_to_euler_xyz(delta[:3, :3])).tolist(),
            "translation_norm_cm": float(np.linalg.norm(delta[:3, 3]) * 100.0),
            "angle_deg": float(np.rad2deg(rotation_angle(delta[:3, :3])))}


def _number(value: float) -> str:
    return f"{value:.9f}".rstrip("0").rstrip(".") if value != 0 else "0"


def ros_snippets(T_parent_child: np.ndarray, parent: str, child: str,
                 T_parent_child_initial: np.ndarray | None = None) -> dict:
    """A ``static_transform_publisher`` command line and a URDF ``<joint>`` publishing ``T_parent_child``, and the
    matrices themselves (the result's and, when given, the initial guess's edge of the same pair)."""
    t = T_parent_child[:3, 3]
    q = matrix_to_quaternion_xyzw(T_parent_child[:3, :3])
    rpy = matrix_to_euler_xyz(T_parent_child[:3, :3])
    x, y, z = (_number(v) for v in t)
    command = (f"ros2 run tf2_ros static_transform_publisher --x {x} --y {y} --z {z} "
               f"--qx {_number(q[0])} --qy {_number(q[1])} --qz {_number(q[2])} --qw {_number(q[3])} "
               f"--frame-id {parent} --child-frame-id {child}")
    joint = (f'<joint name="{child}_joint" type="fixed">\n'
             f'  <parent link="{parent}"/>\n'
             f'  <child link="{child}"/>\n'
             f'  <origin xyz="{x} {y} {z}" rpy="{" ".join(_number(v) for v in rpy)}"/>\n'
             f'</joint>')
    snippets = {"parent_frame": parent, "child_frame": child, "static_transform_publisher": command,
                "urdf_joint": joint, "T_parent_child": np.asarray(T_parent_child, dtype=float).tolist()}
    if T_parent_child_initial is not None:
        snippets["T_parent_child_initial"] = np.asarray(T_parent_child_initial, dtype=float).tolist()
    return snippets


def _finite(value: float) -> float | int | None:
    if isinstance(value, (int, np.integer)):
        return int(value)
    return float(value) if np.isfinite(value) else None


def _stds(values: np.ndarray) -> dict:
    """Per-axis standard deviations (metres, radians) in cm and degrees; null where unbounded."""
    return {"translation_cm": [_finite(v * 100.0) for v in values[:3]],
            "rotation_deg": [_finite(float(np.rad2deg(v))) for v in values[3:]]}


def _levels(search: Search) -> list[dict]:
    return [{"sigma_px": round(level.sigma_px, 3), "objective_before": _finite(level.before),
             "objective_after": _finite(level.after), "evaluations": level.evaluations} for level in search.levels]


def refinement_section(r: Refinement | None) -> dict | None:
    """The report's ``refinement``: where it started, the axes searched, its levels, folds and evaluations, and the
    uncertainty of its result (null when the refinement is off)."""
    if r is None:
        return None
    return {
        "start": r.start,
        "searched_axes": [axis for axis, on in zip(AXES, r.observed) if on],
        "held_axes": r.held,
        "levels": _levels(r.full),
        "folds": [{"held_out_units": fold.test, "levels": _levels(fold.search), "evaluations": fold.search.evaluations,
                   "correction": correction_section(r.T_start, fold.T)} for fold in r.folds],
        "evaluations": r.evaluations,
        "observability": {**_stds(r.at_optimum.std), "score_noise": _finite(r.at_optimum.sigma)},
        "std_at_result": _stds(r.at_result.std),
        "fold_spread": _stds(r.fold_spread()),
        "seconds": round(r.seconds, 3),
    }


def build_report(drive: Path, s: DriveSelection, views: DriveViews, chain: ModelChain | None,
                 chain_estimate: ChainEstimate | None, gate: GateDecision,
                 seen: tuple[Observability, np.ndarray] | None, refinement: Refinement | None, overlays: list[str],
                 warnings: list[str], runtime_s: dict, device: str) -> dict:
    """``report.json`` of one drive (schema in docs/calibrate.md) from what each step of the calibration found
    (``chain`` and ``chain_estimate`` None: calibrated with ``--no-chain``)."""
    inventory = s.inventory
    estimate = chain_estimate.mean if chain_estimate is not None else None
    unobserved = [axis for axis, on in zip(AXES, seen[1]) if not on] if seen is not None else []
    if refinement is not None:  # it searches the axes no model learned; it holds the unconstrained and unsearched
        held = [axis for axis in AXES if axis in refinement.held]
    else:
        chain_held = chain.held_axes if chain is not None else []
        held = chain_held + [axis for axis in unobserved if axis not in chain_held]
    T_result, used = gate.T, s.used_pairs()
    if refinement is not None:  # the result's uncertainty: curvature and folds (Refinement.std)
        result_std = _stds(refinement.std())
        spreads = (result_std["translation_cm"], result_std["rotation_deg"])
    elif estimate is not None:
        spreads = (estimate.spread_translation_cm, estimate.spread_rotation_deg)
    else:
        spreads = ([None] * 3, [None] * 3)
    offsets_ms = np.abs(s.pairs.offsets_ns[used]) / 1e6 if len(used) else np.zeros(0)
    return {
        "schema_version": SCHEMA_VERSION,
        "calibpipe_version": metadata.version("calibpipe"),
        "drive": {
            "path": str(drive),
            "size_bytes": inventory.size_bytes,
            "profile": inventory.profile,
            "duration_s": inventory.duration_s,
            "start_ns": inventory.start_ns,
            "end_ns": inventory.end_ns,
            "truncated": inventory.truncated,
            "topics": [
                {"topic": t.topic, "schema": t.schema, "encoding": t.message_encoding, "count": t.count}
                for t in inventory.topics
            ],
            "lidar_topic": s.lidar_topic,
            "image_topic": s.image_topic,
            "lidar_frame": s.lidar_frame,
            "camera_frame": s.camera_frame,
        },
        "frames": {
            "scans": len(s.scan_stamps),
            "images": len(s.image_stamps),
            "pairs": len(s.pairs),
            "used": len(s.used),
            "rejected": {
                "unpaired_scans": s.pairs.unpaired_scans,
                "too_few_points_in_view": int(s.too_few_points),
                "not_selected": int(len(s.candidates) - len(s.chosen)),
                "images_not_decoded": int(s.undecodable),
                "outliers": int((~estimate.inliers).sum()) if estimate else 0,
            },
            "pairing_clock": s.pairs.clock,
            "views": views.section(),
            "time_offset_ms": {"median": float(np.median(offsets_ms)), "max": float(offsets_ms.max())},
            "per_frame": [
                {
                    "scan": int(s.pairs.scans[row]),
                    "image": int(s.pairs.images[row]),
                    "stamp_ns": int(s.scan_stamps[int(s.pairs.scans[row])].stamp_ns),
                    "points_in_view": int(s.in_view[row]),
                    "inlier": bool(estimate.inliers[j]) if estimate else True,
                    "correction": correction_section(s.T_initial, chain_estimate.per_frame[j]) if estimate else None,
                }
                for j, row in enumerate(used)
            ],
        },
        "camera": s.camera_section,
        "initial": {"T_cam_lidar": s.T_initial.tolist(), **s.initial_section},
        "result": {**result_section(T_result), "refined": gate.choice},
        "correction": correction_section(s.T_initial, T_result),
        "uncertainty": {
            "spread_translation_cm": [
                None if axis in held or v is None else _finite(v) for axis, v in zip(AXES[:3], spreads[0])
            ],
            "spread_rotation_deg": [
                None if axis in held or v is None else _finite(v) for axis, v in zip(AXES[3:], spreads[1])
            ],
            "held_axes": held,
            "inlier_fraction": estimate.inlier_fraction if estimate else 1.0,
            "frames": len(s.used),
            "observability": None if seen is None else {
                **{f"std_{unit}": values for unit, values in _stds(seen[0].std).items()},
                "unobserved_axes": unobserved,
                "score_noise": _finite(seen[0].sigma),
                "evaluations": seen[0].evaluations,
            },
        },
        "quality": {
            "metric": "edge alignment (LiDAR depth edges on image edges; higher is better)",
            "before": _finite(gate.before),
            "after": _finite(gate.after),
            "accepted": gate.choice is not None,
            "candidates": {name: {k: _finite(v) for k, v in c.items()} for name, c in gate.candidates.items()},
            "validation": {k: _finite(v) if isinstance(v, float) else v for k, v in gate.validation.items()},
            "proposed_correction": correction_section(s.T_initial, estimate.T if estimate else s.T_initial),
        },
        "refinement": refinement_section(refinement),
        "models": chain.describe() if chain is not None else [],
        "ros": ros_snippets(s.T_parent_lidar @ invert_transform(T_result), s.parent, s.camera_frame,
                            s.T_parent_lidar @ invert_transform(s.T_initial)),
        "overlays": overlays,
        "warnings": warnings,
        "runtime_s": runtime_s,
        "device": device,
    }
