"""Calibrating logged drives: read an MCAP drive, pair scans with camera frames, run the trained chain on every selected
pair, aggregate robustly, score before and after, and write ``report.json`` with overlays beside it.

Conventions (:mod:`pipeline.core.geometry`): the estimate is ``T_cam_lidar`` (LiDAR points into the camera optical frame),
metres and radians inside, cm and degrees in the report. Per frame the chain refines the initial guess
(:meth:`pipeline.calibrate.chain.ModelChain.refine`); the per-frame results are combined by
:func:`pipeline.core.se3_stats.robust_mean_se3` (outlier frames rejected, per-axis spread of the inliers); the edge
alignment score of :mod:`pipeline.calibrate.edge_score` judges, frame by frame against the initial guess, the refinement and
its rotation alone and translation alone (:mod:`pipeline.calibrate.gate`), and **the initial guess is kept** (with a
warning in the report) unless one of them scores clearly higher (``calibrate.min_score_gain``,
``calibrate.min_score_t``): a refinement never silently ends worse than where it started.

Frame selection: every scan paired with a camera frame within ``calibrate.pair_tolerance_ms``
(:func:`pipeline.calibrate.pairing.pair_nearest`); pairs with fewer than ``calibrate.min_points_in_view`` LiDAR points in the
image under the initial guess are skipped; at most ``calibrate.max_frames`` are taken evenly over the drive; a drive
left with fewer than ``calibrate.min_frames`` is an error. Reading is two passes over the cloud topic (count the
points in view, then read the chosen scans and images), so a long drive never sits in memory.

Files written for a report path ``.../NAME.json``: ``NAME_overlay_K.png`` (LiDAR points coloured by depth over a camera
frame, initial guess left, result right; up to three frames from the start, middle and end of the drive), then
``NAME.json`` itself, last and atomically: a report that exists is complete.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import cv2
import numpy as np
import torch

from pipeline.calibrate.edge_score import edge_map
from pipeline.core.atomic_files import write_json_atomic
from pipeline.calibrate.report import SCHEMA_VERSION, correction_section, result_section, ros_snippets
from pipeline.core.camera import PinholeCamera
from pipeline.config import CalibrateConfig
from pipeline.io.mcap_reader import DriveError, DriveReader, Stamp
from pipeline.errors import InputError
from pipeline.core.geometry import invert_transform, transform_points
from pipeline.calibrate.user_inputs import read_initial_guess, read_intrinsics
from pipeline.calibrate.chain import ModelChain
from pipeline.learn.model_file import AXES
from pipeline.core.overlay import draw_depth_overlay, side_by_side
from pipeline.calibrate.pairing import Pairs, pair_nearest, select_evenly
from pipeline.calibrate.gate import decide
from pipeline.core.se3_stats import robust_mean_se3
from pipeline.io.tf_tree import lookup, normalise_frame

__all__ = ["CalibrationError", "DriveOptions", "calibrate_drive"]

log = logging.getLogger("calibpipe")
OVERLAY_FRAMES = 3
EDGE_SIGMA_DIVISOR = 160.0  # image-edge fall-off: width / 160 px (12 px at 1920), at least 3 px


class CalibrationError(InputError):
    """A drive that cannot be calibrated as asked (no pairs, too few frames, no initial guess, ...)."""


@dataclass(frozen=True)
class DriveOptions:
    lidar_topic: str | None = None  # --lidar-topic: the PointCloud2 topic when there are several
    image_topic: str | None = None  # --image-topic
    camera_info_topic: str | None = None  # --camera-info-topic
    initial: Path | None = None  # --initial FILE: the initial T_cam_lidar instead of /tf_static
    intrinsics: Path | None = None  # --intrinsics FILE: camera intrinsics instead of CameraInfo


def _camera(reader: DriveReader, options: DriveOptions) -> tuple[PinholeCamera, dict]:
    if options.intrinsics is not None:
        camera = read_intrinsics(options.intrinsics)
        source = {"source": f"--intrinsics {options.intrinsics}", "model": "plumb_bob"}
    else:
        try:
            topic = reader.topic_for("camera_info", options.camera_info_topic)
        except DriveError as exc:
            if options.camera_info_topic is not None:
                raise
            raise CalibrationError(f"{exc}; without CameraInfo pass the intrinsics with --intrinsics FILE") from None
        info = reader.camera_info(topic)
        camera = info.camera()
        source = {"source": topic, "model": info.model or "plumb_bob", "frame_id": info.frame_id}
    return camera, {"width": camera.width, "height": camera.height, "K": camera.K.tolist(), "D": camera.D.tolist(),
                    **source}


def _initial(reader: DriveReader, options: DriveOptions, camera_frame: str, lidar_frame: str,
             warnings: list[str]) -> tuple[np.ndarray, dict, str, np.ndarray]:
    """``T_cam_lidar`` of the initial guess, its report section, and where the result is published in the tree: the
    camera's parent frame in ``/tf_static`` and ``T_parent_lidar`` (the LiDAR itself and identity when the camera has
    no other parent, or the initial guess came from a file)."""
    if options.initial is not None:
        return read_initial_guess(options.initial), {"source": f"--initial {options.initial}"}, lidar_frame, np.eye(4)
    edges = reader.static_transforms()
    if not edges:
        raise CalibrationError(f"{reader.inventory.path}: no /tf_static transforms and no --initial FILE: "
                               "nothing gives an initial extrinsic")
    T = lookup(edges, camera_frame, lidar_frame, warnings)
    parents = {normalise_frame(child): normalise_frame(parent) for parent, child, _ in edges}
    parent = parents.get(normalise_frame(camera_frame), lidar_frame)
    return T, {"source": f"/tf_static ({lidar_frame} -> {camera_frame})"}, parent, lookup(edges, parent, lidar_frame)


def _finite(value: float) -> float | int | None:
    if isinstance(value, (int, np.integer)):
        return int(value)
    return float(value) if np.isfinite(value) else None


def _shown(score: float) -> str:
    return f"{score:.4f}" if np.isfinite(score) else "undefined: no LiDAR edge in view"


def _points_in_view(camera: PinholeCamera, T: np.ndarray, xyz: np.ndarray) -> int:
    uv, z = camera.project(transform_points(T, xyz.astype(np.float64)))
    return int(camera.in_view_mask(uv, z).sum())


def _pairs(reader: DriveReader, lidar_topic: str, image_topic: str, settings: CalibrateConfig,
           warnings: list[str]) -> tuple[Pairs, list[Stamp], list[Stamp]]:
    scans, images = reader.stamps(lidar_topic), reader.stamps(image_topic)
    path = reader.inventory.path
    for topic, stamps in ((lidar_topic, scans), (image_topic, images)):
        if not stamps:
            raise CalibrationError(f"{path}: topic {topic} has no messages")
    tolerance_ns = int(settings.pair_tolerance_ms * 1e6)
    pairs = pair_nearest(np.array([s.stamp_ns for s in scans]), np.array([s.log_time_ns for s in scans]),
                         np.array([s.stamp_ns for s in images]), np.array([s.log_time_ns for s in images]),
                         tolerance_ns, warnings)
    if len(pairs) == 0:
        scan_t = np.array([s.stamp_ns if pairs.clock == "header.stamp" else s.log_time_ns for s in scans])
        image_t = np.sort([s.stamp_ns if pairs.clock == "header.stamp" else s.log_time_ns for s in images])
        nearest = np.abs(image_t[np.clip(np.searchsorted(image_t, scan_t), 0, len(image_t) - 1)] - scan_t).min()
        raise CalibrationError(f"{path}: no scan on {lidar_topic} has a camera frame on {image_topic} within "
                               f"{settings.pair_tolerance_ms:g} ms ({pairs.clock}; the nearest is {nearest / 1e6:.1f} ms "
                               "away); raise calibrate.pair_tolerance_ms if the clocks are known to be offset")
    return pairs, scans, images


def _overlay(image: np.ndarray, xyz: np.ndarray, camera: PinholeCamera, T_initial: np.ndarray, T_result: np.ndarray,
             accepted: bool) -> np.ndarray:
    panels = []
    for T in (T_initial, T_result):
        uv, z = camera.project(transform_points(T, xyz.astype(np.float64)))
        panels.append(draw_depth_overlay(image, uv, z))
    return side_by_side(*panels, labels=("initial guess", "result" if accepted else "result = initial (rejected)"))


def calibrate_drive(drive: Path, report_path: Path, chain: ModelChain, settings: CalibrateConfig,
                    options: DriveOptions, device: torch.device) -> dict:
    """Calibrate one drive; writes the overlays and ``report_path``; returns the report."""
    started = time.perf_counter()
    warnings: list[str] = []
    with DriveReader(drive) as reader:
        inventory = reader.inventory
        lidar_topic = reader.topic_for("cloud", options.lidar_topic)
        image_topic = reader.topic_for("image", options.image_topic)
        camera, camera_section = _camera(reader, options)
        pairs, scan_stamps, image_stamps = _pairs(reader, lidar_topic, image_topic, settings, warnings)
        n_scans, n_images = len(scan_stamps), len(image_stamps)
        lidar_frame = scan_stamps[0].frame_id
        camera_frame = camera_section.get("frame_id") or image_stamps[0].frame_id
        T_initial, initial_section, parent, T_parent_lidar = _initial(reader, options, camera_frame, lidar_frame, warnings)

        in_view = np.array([_points_in_view(camera, T_initial, cloud.xyz)
                            for cloud in reader.clouds(lidar_topic, pairs.scans.tolist())], dtype=np.int64)
        candidates = np.flatnonzero(in_view >= settings.min_points_in_view)
        chosen = candidates[select_evenly(len(candidates), settings.max_frames)]
        clouds = list(reader.clouds(lidar_topic, pairs.scans[chosen].tolist()))
        wanted_images = sorted(set(pairs.images[chosen].tolist()))
        decoded = dict(zip(wanted_images, reader.images(image_topic, wanted_images)))
        read_done = time.perf_counter()
        warnings.extend(reader.warnings)

    used = [i for i, row in enumerate(chosen) if decoded[int(pairs.images[row])] is not None]
    undecodable = len(chosen) - len(used)
    images = [decoded[int(pairs.images[chosen[i]])].bgr for i in used]
    clouds_xyz = [clouds[i].xyz for i in used]
    for image in images[:1]:
        if image.shape[:2] != (camera.height, camera.width):
            raise CalibrationError(f"{drive}: images on {image_topic} are {image.shape[1]}x{image.shape[0]} but the "
                                   f"camera intrinsics are for {camera.width}x{camera.height}")
    too_few = len(pairs) - len(candidates)
    if len(used) < settings.min_frames:
        raise CalibrationError(
            f"{drive}: only {len(used)} usable scan-image pairs, fewer than calibrate.min_frames = {settings.min_frames} "
            f"({n_scans} scans, {len(pairs)} paired within {settings.pair_tolerance_ms:g} ms, {too_few} with fewer "
            f"than {settings.min_points_in_view} points in view, {undecodable} images that do not decode)")

    held = chain.held_axes
    if held:
        warnings.append(f"no model of the chain learned {', '.join(held)} on its validation set (calibrate.min_axis_gain "
                        f"= {settings.min_axis_gain:g}); {'they keep' if len(held) > 1 else 'it keeps'} the initial guess")
    per_frame = chain.refine(images, clouds_xyz, camera, T_initial, settings.batch_size)
    estimate = robust_mean_se3(per_frame, outlier_sigmas=settings.outlier_sigmas)
    estimate_done = time.perf_counter()

    sigma_px = max(3.0, camera.width / EDGE_SIGMA_DIVISOR)
    edges = [edge_map(image, sigma_px=sigma_px) for image in images]
    scored = list(zip(edges, clouds_xyz))
    gate = decide(scored, camera, T_initial, estimate.T, settings.min_score_gain, settings.min_score_t)
    accepted, T_result = gate.choice is not None, gate.T
    full = gate.candidates["full"]
    if not accepted:
        warnings.append(f"the refinement does not improve the edge alignment score clearly enough (initial "
                        f"{_shown(gate.before)}, refined {_shown(full['score'])}, paired t {full['t']:.1f}; "
                        f"calibrate.min_score_t is {settings.min_score_t:g}); keeping the initial guess")
    elif gate.choice != "full":
        part = (f"a {gate.choice[5:]} step along the refinement" if gate.choice.startswith("step_")
                else f"the {gate.choice.replace('_', ' ')} of the refinement")
        warnings.append(f"{part} improves the edge alignment score most (gain "
                        f"{gate.candidates[gate.choice]['gain']:+.4f}, whole refinement {full['gain']:+.4f}); kept that")
    proposed = correction_section(T_initial, estimate.T)
    widest = chain.widest
    if (max(np.abs(proposed["translation_cm"])) > widest.max_translation_m * 100.0
            or max(np.abs(proposed["rotation_deg"])) > widest.max_rotation_deg):
        warnings.append(f"the proposed correction exceeds the widest trained range ({widest.stage}): the initial guess "
                        "may be farther off than the models were trained for")
    score_done = time.perf_counter()

    overlays = []
    for k, i in enumerate(select_evenly(len(used), OVERLAY_FRAMES)):
        name = f"{report_path.stem}_overlay_{k}.png"
        cv2.imwrite(str(report_path.parent / name), _overlay(images[i], clouds_xyz[i], camera, T_initial, T_result,
                                                             accepted))
        overlays.append(name)

    offsets_ms = np.abs(pairs.offsets_ns[chosen[used]]) / 1e6 if used else np.zeros(0)
    report = {
        "schema_version": SCHEMA_VERSION,
        "calibpipe_version": metadata.version("calibpipe"),
        "drive": {"path": str(drive), "size_bytes": inventory.size_bytes, "profile": inventory.profile,
                  "duration_s": inventory.duration_s, "start_ns": inventory.start_ns, "end_ns": inventory.end_ns,
                  "truncated": inventory.truncated,
                  "topics": [{"topic": t.topic, "schema": t.schema, "encoding": t.message_encoding, "count": t.count}
                             for t in inventory.topics],
                  "lidar_topic": lidar_topic, "image_topic": image_topic, "lidar_frame": lidar_frame,
                  "camera_frame": camera_frame},
        "frames": {"scans": n_scans, "images": n_images, "pairs": len(pairs), "used": len(used),
                   "rejected": {"unpaired_scans": pairs.unpaired_scans, "too_few_points_in_view": int(too_few),
                                "not_selected": int(len(candidates) - len(chosen)),
                                "images_not_decoded": int(undecodable), "outliers": int((~estimate.inliers).sum())},
                   "pairing_clock": pairs.clock,
                   "time_offset_ms": {"median": float(np.median(offsets_ms)), "max": float(offsets_ms.max())},
                   "per_frame": [{"scan": int(pairs.scans[chosen[i]]), "image": int(pairs.images[chosen[i]]),
                                  "stamp_ns": int(scan_stamps[int(pairs.scans[chosen[i]])].stamp_ns),
                                  "points_in_view": int(in_view[chosen[i]]), "inlier": bool(estimate.inliers[j]),
                                  "correction": correction_section(T_initial, per_frame[j])}
                                 for j, i in enumerate(used)]},
        "camera": camera_section,
        "initial": {"T_cam_lidar": T_initial.tolist(), **initial_section},
        "result": {**result_section(T_result), "refined": gate.choice},
        "correction": correction_section(T_initial, T_result),
        "uncertainty": {"spread_translation_cm": [None if axis in held else _finite(v)
                                                  for axis, v in zip(AXES[:3], estimate.spread_translation_cm)],
                        "spread_rotation_deg": [None if axis in held else _finite(v)
                                                for axis, v in zip(AXES[3:], estimate.spread_rotation_deg)],
                        "held_axes": held, "inlier_fraction": estimate.inlier_fraction, "frames": len(used)},
        "quality": {"metric": "edge alignment (LiDAR depth edges on image edges; higher is better)",
                    "before": _finite(gate.before), "after": _finite(gate.after), "accepted": accepted,
                    "candidates": {name: {k: _finite(v) for k, v in c.items()} for name, c in gate.candidates.items()},
                    "proposed_correction": proposed},
        "models": chain.describe(),
        "ros": ros_snippets(T_parent_lidar @ invert_transform(T_result), parent, camera_frame),
        "overlays": overlays,
        "warnings": warnings,
        "runtime_s": {"read": round(read_done - started, 3), "estimate": round(estimate_done - read_done, 3),
                      "score": round(score_done - estimate_done, 3), "total": round(time.perf_counter() - started, 3)},
        "device": str(device),
    }
    write_json_atomic(report_path, report)
    return report
