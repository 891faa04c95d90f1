"""Reading a drive for calibration: the camera, the initial guess, the scan-image pairs and the frames to use.

Every scan is paired with the camera frame nearest in time within ``calibrate.pair_tolerance_ms``
(:func:`pipeline.data.pairing.pair_nearest`); pairs with fewer than ``calibrate.min_points_in_view`` LiDAR points
in the image under the initial guess are skipped; at most ``calibrate.max_frames`` are taken evenly over the drive;
a drive left with fewer than ``calibrate.min_frames`` is a :class:`CalibrationError`. Points at the LiDAR's origin
(no-return cells of organised clouds) are left out (:func:`returned_points`). Reading is two passes over the
cloud topic (count the points in view, then read the chosen scans and images), so a long drive never sits in memory.

Conventions (:mod:`pipeline.core.geometry`): ``T_initial`` is ``T_cam_lidar`` (LiDAR points into the camera optical
frame), clouds are ``(n, 3)`` in the LiDAR frame, images BGR ``(h, w, 3)`` uint8 at the camera's native size.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.calibrate.user_inputs import CalibrationError, DriveOptions
from pipeline.config import CalibrateConfig
from pipeline.core.camera import PinholeCamera
from pipeline.core.geometry import transform_points
from pipeline.data.pairing import Pairs, pair_nearest, select_evenly
from pipeline.io.calibration_files import read_initial_guess, read_intrinsics
from pipeline.io.mcap_reader import DriveError, DriveInventory, DriveReader, Stamp
from pipeline.io.tf_tree import lookup, normalise_frame


@dataclass
class DriveSelection:
    """What calibrate takes from a drive: the sensors, the initial guess and the frames it uses."""

    inventory: DriveInventory  # the drive's file, profile, duration and topics
    lidar_topic: str
    image_topic: str
    lidar_frame: str
    camera_frame: str
    camera: PinholeCamera  # the native camera
    camera_section: dict  # the report's "camera": width, height, K, D, model, source (and frame_id from CameraInfo)
    T_initial: np.ndarray  # (4, 4) T_cam_lidar of the initial guess
    initial_section: dict  # the report's "initial" besides the matrix: its source
    parent: str  # the camera's parent frame in /tf_static, where the result is published
    T_parent_lidar: np.ndarray  # (4, 4) parent <- LiDAR (identity when the parent is the LiDAR)
    pairs: Pairs  # every scan-image pair within the tolerance
    scan_stamps: list[Stamp]
    image_stamps: list[Stamp]
    in_view: np.ndarray  # (len(pairs),) int64 LiDAR points in the image under the initial guess, per pair
    candidates: np.ndarray  # indices into pairs with enough points in view
    chosen: np.ndarray  # indices into pairs selected evenly among the candidates
    used: list[int]  # indices into chosen whose image decoded
    images: list[np.ndarray]  # BGR image of each used pair
    clouds_xyz: list[np.ndarray]  # (n_i, 3) LiDAR-frame cloud of each used pair
    warnings: list[str]  # what reading and pairing found worth a look
    read_s: float  # seconds spent reading

    @property
    def too_few_points(self) -> int:
        return len(self.pairs) - len(self.candidates)

    @property
    def undecodable(self) -> int:
        return len(self.chosen) - len(self.used)

    def used_pairs(self) -> np.ndarray:
        """Indices into ``pairs`` of the used frames."""
        return self.chosen[self.used]

    def used_scan_times_ns(self) -> np.ndarray:
        """``(used,)`` int64 the time of each used frame's scan on the pairing's clock (header stamp or log time)."""
        stamps = [self.scan_stamps[int(k)] for k in self.pairs.scans[self.used_pairs()]]
        return np.array([s.stamp_ns if self.pairs.clock == "header.stamp" else s.log_time_ns for s in stamps],
                        dtype=np.int64)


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
    source = {"source": f"/tf_static ({lidar_frame} -> {camera_frame})",
              "tf_static_logged_ns": reader.last_static_log_time_ns()}
    return T, source, parent, lookup(edges, parent, lidar_frame)


def returned_points(xyz: np.ndarray) -> np.ndarray:
    """The points of a scan other than the sensor's origin ``(0, 0, 0)``: organised clouds (Ouster's driver, RELLIS-3D's
    ``.bin``) mark a beam without a return so, and under an extrinsic such a point lands a few centimetres in front of
    the camera, a false near silhouette."""
    return xyz[np.any(xyz != 0, axis=1)]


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
        raise CalibrationError(
            f"{path}: no scan on {lidar_topic} has a camera frame on {image_topic} within "
            f"{settings.pair_tolerance_ms:g} ms ({pairs.clock}; the nearest is {nearest / 1e6:.1f} ms "
            "away); raise calibrate.pair_tolerance_ms if the clocks are known to be offset"
        )
    return pairs, scans, images


def select_frames(drive: Path, settings: CalibrateConfig, options: DriveOptions) -> DriveSelection:
    """Read ``drive`` and choose the frames to calibrate on (see the module docstring)."""
    started = time.perf_counter()
    warnings: list[str] = []
    with DriveReader(drive) as reader:
        lidar_topic = reader.topic_for("cloud", options.lidar_topic)
        image_topic = reader.topic_for("image", options.image_topic)
        camera, camera_section = _camera(reader, options)
        pairs, scan_stamps, image_stamps = _pairs(reader, lidar_topic, image_topic, settings, warnings)
        lidar_frame = scan_stamps[0].frame_id
        camera_frame = camera_section.get("frame_id") or image_stamps[0].frame_id
        T_initial, initial_section, parent, T_parent_lidar = _initial(
            reader, options, camera_frame, lidar_frame, warnings
        )

        in_view = np.array([_points_in_view(camera, T_initial, returned_points(cloud.xyz))
                            for cloud in reader.clouds(lidar_topic, pairs.scans.tolist())], dtype=np.int64)
        candidates = np.flatnonzero(in_view >= settings.min_points_in_view)
        chosen = candidates[select_evenly(len(candidates), settings.max_frames)]
        clouds = list(reader.clouds(lidar_topic, pairs.scans[chosen].tolist()))
        wanted_images = sorted(set(pairs.images[chosen].tolist()))
        decoded = dict(zip(wanted_images, reader.images(image_topic, wanted_images)))
        warnings.extend(reader.warnings)
        inventory = reader.inventory

    used = [i for i, row in enumerate(chosen) if decoded[int(pairs.images[row])] is not None]
    selection = DriveSelection(
        inventory, lidar_topic, image_topic, lidar_frame, camera_frame, camera, camera_section, T_initial,
        initial_section, parent, T_parent_lidar, pairs, scan_stamps, image_stamps, in_view, candidates, chosen, used,
        images=[decoded[int(pairs.images[chosen[i]])].bgr for i in used],
        clouds_xyz=[returned_points(clouds[i].xyz) for i in used],
        warnings=warnings, read_s=time.perf_counter() - started)
    _check_usable(drive, selection, settings)
    return selection


def _check_usable(drive: Path, s: DriveSelection, settings: CalibrateConfig) -> None:
    for image in s.images[:1]:
        if image.shape[:2] != (s.camera.height, s.camera.width):
            raise CalibrationError(f"{drive}: images on {s.image_topic} are {image.shape[1]}x{image.shape[0]} but the "
                                   f"camera intrinsics are for {s.camera.width}x{s.camera.height}")
    if len(s.used) < settings.min_frames:
        raise CalibrationError(
            f"{drive}: only {len(s.used)} usable scan-image pairs, fewer than calibrate.min_frames = "
            f"{settings.min_frames} ({len(s.scan_stamps)} scans, {len(s.pairs)} paired within "
            f"{settings.pair_tolerance_ms:g} ms, {s.too_few_points} with fewer than {settings.min_points_in_view} "
            f"points in view, {s.undecodable} images that do not decode)"
        )
