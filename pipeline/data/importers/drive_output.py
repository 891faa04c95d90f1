"""The drive an import writes: any :class:`~pipeline.data.importers.source.ImportSource` streamed into one ROS 2 MCAP.

Topics (the same for every format, so ``calibrate`` finds them by schema with no topic options):

==============================  ===================================  ============================================
topic                           type                                 content
==============================  ===================================  ============================================
``/tf_static``                  ``tf2_msgs/msg/TFMessage``           one transform, parent the LiDAR frame, child
                                                                     the camera's optical frame: ``T_lidar_cam``,
                                                                     the inverse of the source's ``T_cam_lidar``
                                                                     (absent where the source has no extrinsic)
``/lidar/points``               ``sensor_msgs/msg/PointCloud2``      every selected scan: x, y, z, intensity
                                                                     float32, ring uint16 where the source has it
``/camera/image/compressed``    ``sensor_msgs/msg/CompressedImage``  every selected image: the source file's png
                                                                     or jpeg bytes, unchanged
``/camera/camera_info``         ``sensor_msgs/msg/CameraInfo``       one per image, same stamp: plumb_bob ``K``,
                                                                     ``D``, ``r = I``, ``p = [K | 0]``
==============================  ===================================  ============================================

Frame ids are the source's (``SourceCalibration.lidar_frame`` / ``camera_frame``). Clocks: ``header.stamp`` is the
source's stamp of each scan and image (integer nanoseconds); the MCAP log time equals it (no recorder delay is
known). ``/tf_static`` is stamped and logged at the first message's stamp, before it. Messages go out in the source's
frame order, within a frame in stamp order.

Metadata: one record ``calibpipe.import`` with ``format``, ``source`` (the source's one-line description),
``frames`` (the ``--frames`` selection as ``START:STOP:STEP``), ``calibpipe_version`` and, with ``--vehicle ID``,
``vehicle`` (what ``calibrate.fleet.vehicle_from: metadata`` reads; the id is checked by
:func:`~pipeline.data.vehicles.checked_vehicle_id`).

Streaming: frames are read one at a time (:mod:`.prefetch` keeps two ahead) and written into zstd chunks of 1 MiB, so
memory does not grow with the number of frames. The file is written to a temporary sibling ``.<name>.tmp-<pid>`` and
renamed onto ``--out`` only when complete (:mod:`pipeline.core.atomic_files`): an import that fails or is interrupted
leaves nothing at ``--out`` (and an older file there, with ``--force``, as it was). An existing ``--out`` is refused
unless ``force``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib import metadata as _metadata
from pathlib import Path

from pipeline.core.atomic_files import replacing
from pipeline.core.geometry import invert_transform
from pipeline.core.progress import progress_bar
from pipeline.data.importers.prefetch import prefetched
from pipeline.data.importers.selection import FrameSelection
from pipeline.data.importers.source import EncodedImage, Frame, ImportSource, ImportUsageError, Scan
from pipeline.data.vehicles import VehicleIdError, checked_vehicle_id
from pipeline.io.mcap_writer import DriveWriter

__all__ = ["TF_TOPIC", "LIDAR_TOPIC", "IMAGE_TOPIC", "CAMERA_INFO_TOPIC", "METADATA_NAME", "ImportSummary",
           "check_output", "check_vehicle", "write_drive"]

TF_TOPIC = "/tf_static"
LIDAR_TOPIC = "/lidar/points"
IMAGE_TOPIC = "/camera/image/compressed"
CAMERA_INFO_TOPIC = "/camera/camera_info"
METADATA_NAME = "calibpipe.import"


@dataclass(frozen=True)
class ImportSummary:
    """What was written: ``path``, ``scans``, ``images``, first and last stamps (ns), file size in bytes."""

    path: Path
    scans: int
    images: int
    start_ns: int
    end_ns: int
    size_bytes: int


def _version() -> str:
    try:
        return _metadata.version("calibpipe")
    except _metadata.PackageNotFoundError:
        return "unknown"


def check_output(out: Path, force: bool) -> Path:
    """``out`` when an import may write it: refused (:class:`ImportUsageError`, exit 2) when it is a folder, when its
    folder does not exist, or when it exists and ``force`` is off."""
    out = Path(out)
    if out.is_dir():
        raise ImportUsageError(f"--out {out}: is a folder (expected the path of the .mcap file to write)")
    if not out.parent.is_dir():
        raise ImportUsageError(f"--out {out}: the folder {out.parent} does not exist")
    if (out.exists() or out.is_symlink()) and not force:
        raise ImportUsageError(f"--out {out}: exists (pass --force to replace it)")
    return out


def check_vehicle(vehicle: str | None) -> str | None:
    """``vehicle`` when it is a usable vehicle id (:func:`checked_vehicle_id`), else :class:`ImportUsageError`."""
    if vehicle is None:
        return None
    try:
        return checked_vehicle_id(vehicle, "--vehicle")
    except VehicleIdError as exc:
        raise ImportUsageError(str(exc)) from None


def _messages(frame: Frame) -> list[Scan | EncodedImage]:
    """The frame's scan and image in stamp order (the scan first on a tie)."""
    found = [m for m in (frame.scan, frame.image) if m is not None]
    return sorted(found, key=lambda m: (m.stamp_ns, isinstance(m, EncodedImage)))


def write_drive(source: ImportSource, out: Path, selection: FrameSelection | None = None, *,
                vehicle: str | None = None, force: bool = False) -> ImportSummary:
    """Stream the selected frames of ``source`` into the drive ``out`` (the module docstring)."""
    out = check_output(out, force)
    selection = FrameSelection() if selection is None else selection
    vehicle = check_vehicle(vehicle)
    positions = selection.positions(len(source))
    calibration = source.calibration
    info = {"format": source.format, "source": source.description, "frames": str(selection),
            "calibpipe_version": _version(), **({"vehicle": vehicle} if vehicle is not None else {})}
    scans = images = 0
    first_ns = last_ns = None
    with replacing(out) as tmp:
        with DriveWriter(tmp) as writer, progress_bar(len(positions), desc=f"import {source.format}") as bar:
            writer.write_metadata(METADATA_NAME, info)
            for frame in prefetched(source.frames(positions)):
                for message in _messages(frame):
                    stamp = int(message.stamp_ns)
                    if first_ns is None:
                        first_ns = stamp
                        if calibration.T_cam_lidar is not None:
                            T_lidar_cam = invert_transform(calibration.T_cam_lidar)
                            writer.write_tf_static([(calibration.lidar_frame, calibration.camera_frame, T_lidar_cam)],
                                                   stamp_ns=stamp, log_time_ns=stamp, topic=TF_TOPIC)
                    first_ns, last_ns = min(first_ns, stamp), stamp if last_ns is None else max(last_ns, stamp)
                    if isinstance(message, Scan):
                        writer.write_cloud(LIDAR_TOPIC, stamp, stamp, calibration.lidar_frame, message.points)
                        scans += 1
                    else:
                        writer.write_camera_info(CAMERA_INFO_TOPIC, stamp, stamp, calibration.camera_frame,
                                                 calibration.width, calibration.height, calibration.K, calibration.D)
                        writer.write_encoded_image(IMAGE_TOPIC, stamp, stamp, calibration.camera_frame, message.data,
                                                   message.format)
                        images += 1
                bar.update(1)
        if first_ns is None:
            raise ImportUsageError(f"--frames {selection}: the selected frames of {source.description} hold no scan "
                                   "and no image")
    return ImportSummary(out, scans, images, int(first_ns), int(last_ns), os.path.getsize(out))
