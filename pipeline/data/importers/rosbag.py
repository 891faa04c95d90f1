"""A ROS 1 bag or a ROS 2 bag folder as an import source (``calibpipe import rosbag BAG``), read through
:func:`pipeline.io.rosbag_source.open_bag` (``rosbags``, the ``import`` extra).

- Topics: the one PointCloud2, Image/CompressedImage and CameraInfo topic of the bag, or those named by
  ``lidar_topic``, ``image_topic``, ``camera_info_topic`` (``--lidar-topic`` ...) where it has several; driver
  packets (``VelodyneScan`` ...) alone are refused (:mod:`pipeline.io.rosbag_source`).
- Frames: one per message of the LiDAR topic and of the image topic, in the bag's record-time order, each holding that
  scan or that image alone. The drive keeps every message unpaired, and ``calibrate`` pairs scans with images by
  header stamp as it does for a recorded drive. ``--frames`` counts these messages, both topics together (``0:400``
  is the first 400 messages; ``::10`` every tenth of them, scans and images alike).
- Stamps: ``header.stamp`` as the bag holds it (integer nanoseconds); a message whose header stamp is zero (unset)
  is written at its record time, with a warning. The drive's log times equal the stamps (the common writer's rule),
  so the bag's recorder delay is not kept.
- Scans: the finite points, x, y, z, the ``intensity`` field as float32 (zeros without one), ``ring`` where the cloud
  has it (beam numbers from 0).
- Images: a CompressedImage's jpeg or png bytes unchanged; a raw Image (``bgr8``, ``rgb8``, ``mono8``) as a lossless
  PNG. Every image must have the CameraInfo's size.
- Camera: the first CameraInfo message, checked here as ``calibrate`` checks a drive's: plumb_bob (fewer than 5
  coefficients zero-padded; an empty model with 0 or 5 of them) and nothing else, a calibrated pinhole ``K``, a
  positive image size.
- Extrinsic ``T_cam_lidar`` (LiDAR points into the camera optical frame): ``initial`` (``--initial FILE``, the forms of
  ``calibrate --initial``) where given, winning over the bag's with a warning saying so; else the bag's static chain
  (``/tf_static``, or unchanging ``/tf`` edges; :meth:`~pipeline.io.rosbag_source.BagSource.extrinsic`); a bag with
  neither is refused, naming ``--initial``.
- Frame ids: the bag's, leading ``/`` dropped (ROS 2's tf2 refuses it): the frames the tf look-up joined, else the
  first scan's ``frame_id`` and the CameraInfo's (or the first image's); an empty one becomes :data:`LIDAR_FRAME` or
  :data:`CAMERA_FRAME`, with a warning.

``warnings`` holds the bag's notes and these, one line each (the command prints them). The bag is read twice: once
when the source is made (topics, CameraInfo, transforms, a first scan and image; closed again), and once, streaming,
by :meth:`RosbagSource.frames`, which opens its own readers in the thread that iterates it and closes them when the
iteration ends; so the source holds no open file between the two and needs no closing.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from pipeline.core.camera import PinholeCamera, plumb_bob_coefficients
from pipeline.data.importers.source import EncodedImage, Frame, Scan, SourceCalibration, scan_points
from pipeline.errors import InputError
from pipeline.io.calibration_files import read_initial_guess
from pipeline.io.image_headers import image_size_of
from pipeline.io.rosbag_source import BagCameraInfo, BagSource, open_bag
from pipeline.io.rosbag_source import EncodedImage as BagImage
from pipeline.io.rosbag_source import Scan as BagScan
from pipeline.io.tf_tree import normalise_frame

__all__ = ["LIDAR_FRAME", "CAMERA_FRAME", "RosbagSource"]

LIDAR_FRAME = "lidar"  #: the LiDAR frame id where the bag's clouds have none
CAMERA_FRAME = "camera_optical"  #: the camera frame id where the bag's CameraInfo and images have none


def _camera(path: str, info: BagCameraInfo) -> np.ndarray:
    """The 5 plumb_bob coefficients of the CameraInfo, after checking it is a camera ``calibrate`` reads."""
    what = f"{path}: camera info on {info.topic}"
    try:
        D = plumb_bob_coefficients(info.distortion_model, info.D)
    except ValueError as exc:
        raise InputError(f"{what}: {exc}") from None
    if info.width <= 0 or info.height <= 0:
        raise InputError(f"{what}: gives a {info.width} x {info.height} image (expected the camera's image size)")
    if not info.K.any():
        raise InputError(f"{what}: K is all zero (the camera is not calibrated)")
    try:
        PinholeCamera(info.K, D, info.width, info.height)
    except ValueError as exc:
        raise InputError(f"{what}: not a pinhole camera ({exc})") from None
    return D


class RosbagSource:
    """A bag's LiDAR and image topics (the module docstring)."""

    format = "rosbag"

    def __init__(self, bag: Path, lidar_topic: str | None = None, image_topic: str | None = None,
                 camera_info_topic: str | None = None, initial: Path | None = None) -> None:
        self._path = os.fspath(bag)
        self.warnings: list[str] = []
        T_initial = None if initial is None else read_initial_guess(initial)
        with open_bag(bag, lidar_topic, image_topic, camera_info_topic) as source:
            self._topics = (source.lidar_topic, source.image_topic, source.camera_info_topic)
            counts = {t.topic: t.count for t in source.topics}
            self._count = counts[source.lidar_topic] + counts[source.image_topic]
            info = source.camera_info()
            D = _camera(self._path, info)
            lidar_frame, camera_frame, T_cam_lidar = self._extrinsic(source, info, T_initial, initial)
        self._size = (info.width, info.height)
        self._zero_stamps: set[str] = set()
        self.description = f"rosbag {Path(os.path.abspath(bag)).name} ({source.lidar_topic}, {source.image_topic})"
        try:
            self.calibration = SourceCalibration(lidar_frame, camera_frame, info.width, info.height, info.K, D,
                                                 T_cam_lidar)
        except ValueError as exc:
            where = f"--initial {initial}" if T_initial is not None else f"{self._path}: the static transforms"
            raise InputError(f"{where}: {exc}") from None

    def _extrinsic(self, source: BagSource, info: BagCameraInfo, T_initial: np.ndarray | None,
                   initial: Path | None) -> tuple[str, str, np.ndarray]:
        """``(lidar frame, camera frame, T_cam_lidar)``; the bag's notes go into :attr:`warnings`."""
        before = len(source.warnings)
        found = source.extrinsic()
        why_none = source.warnings[before:] if found is None else []
        self.warnings += [note for note in source.warnings if note not in why_none]
        if found is None and T_initial is None:
            reason = why_none[-1] if why_none else f"{self._path}: no LiDAR-camera extrinsic in the bag"
            raise InputError(reason if "--initial" in reason else f"{reason}; give --initial FILE")
        if found is not None and T_initial is not None:
            frames = f"{normalise_frame(found.lidar_frame)} -> {normalise_frame(found.camera_frame)}"
            self.warnings.append(f"--initial {initial}: used instead of the bag's extrinsic ({frames} on "
                                 f"{', '.join(found.topics)})")
        if found is not None:
            lidar, camera = found.lidar_frame, found.camera_frame
        else:
            first_scan = next(source.scans(), None)
            lidar = "" if first_scan is None else first_scan.frame_id
            camera = info.frame_id
            if not normalise_frame(camera):
                first_image = next(source.images(), None)
                camera = "" if first_image is None else first_image.frame_id
        lidar = self._frame_id(lidar, LIDAR_FRAME, "clouds")
        camera = self._frame_id(camera, CAMERA_FRAME, "CameraInfo and images")
        if lidar == camera:
            raise InputError(f"{self._path}: the clouds and the camera are both in frame {lidar!r} (expected two "
                             "frames, joined by the extrinsic)")
        return lidar, camera, (T_initial if T_initial is not None else found.T_camera_lidar)

    def _frame_id(self, frame: str, default: str, what: str) -> str:
        frame = normalise_frame(frame)
        if not frame:
            self.warnings.append(f"{self._path}: the {what} give no frame_id; the drive names it {default!r}")
            return default
        return frame

    def __len__(self) -> int:
        return self._count

    def frames(self, positions: range) -> Iterator[Frame]:
        if not positions:
            return
        lidar_topic, image_topic, camera_info_topic = self._topics
        with open_bag(self._path, lidar_topic, image_topic, camera_info_topic) as source:
            records = source.records()
            try:
                for position, record in enumerate(records):
                    if position > positions[-1]:
                        break
                    if position in positions:
                        yield self._frame(position, record)
            finally:
                with contextlib.suppress(Exception):  # a reader left mid-bag (the writer stopped) that fails to close
                    records.close()

    def _stamp(self, record: BagScan | BagImage, topic: str) -> int:
        if record.stamp_ns > 0:
            return record.stamp_ns
        if topic not in self._zero_stamps:
            self._zero_stamps.add(topic)
            self.warnings.append(f"{self._path}: topic {topic} has messages with a zero (unset) header stamp; they are "
                                 "written at their record time")
        return record.log_time_ns

    def _frame(self, position: int, record: BagScan | BagImage) -> Frame:
        lidar_topic, image_topic, camera_info_topic = self._topics
        if isinstance(record, BagScan):
            ring = record.ring
            if ring is not None and ring.size and int(ring.min()) < 0:
                raise InputError(f"{self._path}: scan {record.index} of topic {lidar_topic}: field 'ring' holds "
                                 f"{int(ring.min())} (expected beam numbers from 0)")
            xyzi = np.column_stack([record.xyz, record.intensity])
            points = scan_points(xyzi, None if ring is None else ring.astype(np.uint16))
            return Frame(position, scan=Scan(self._stamp(record, lidar_topic), points))
        size = image_size_of(record.data)
        if size != self._size:
            found = "no readable size" if size is None else f"{size[0]} x {size[1]} pixels"
            raise InputError(f"{self._path}: image {record.index} of topic {image_topic} has {found}, expected "
                             f"{self._size[0]} x {self._size[1]} as the CameraInfo on {camera_info_topic} gives")
        return Frame(position, image=EncodedImage(self._stamp(record, image_topic), record.data, record.format))
