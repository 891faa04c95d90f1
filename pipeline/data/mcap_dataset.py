"""A fleet's own logged drives (``dataset.kind: mcap``) into a :class:`~pipeline.data.frames.DatasetIndex`.

``dataset.root`` is a folder of ROS 2 MCAP drives (every ``*.mcap`` below it, sorted); each drive is one sequence,
named by its path below the root. A drive's camera comes from its ``CameraInfo`` and its scan-image pairs are made as
calibrate makes them (:func:`pipeline.data.pairing.pair_nearest` on header stamps, ``dataset.pair_tolerance_ms``). Its
extrinsic, the truth a model is trained towards, is *trusted*: ``dataset.trusted`` is either one file for every drive
or a folder holding one file per vehicle, ``VEHICLE.yaml`` (``.yml``, ``.json``), the vehicle id read as the batch
reads it (``calibrate.fleet``, :func:`pipeline.data.vehicles.vehicle_of`); the id must be a plain file name
(:func:`~pipeline.data.vehicles.checked_vehicle_id`), one file per vehicle, inside the folder (no link out of it). A
file is anything ``calibrate --initial`` reads (a 4x4 ``T_cam_lidar``, its inverse, translation + quaternion), or a
calibpipe ``report.json`` whose result was accepted (``quality.accepted``; one that was not is refused). A drive with
several topics of a kind reads the one ``dataset.lidar_topic`` (``image_topic``, ``camera_info_topic``) names. Drives
are split train / val / test by a seeded shuffle of the drives (``ingest.split_seed``), so no drive is in two splits
when there are 3 or more; with fewer, each drive is cut into contiguous train, val and test blocks
(:func:`pipeline.data.rellis3d.fallback_splits`).

Conventions: ``T_cam_lidar`` maps LiDAR points into the camera optical frame. Ingest reads each frame from its drive
(:mod:`pipeline.data.mcap_frames`); the pairing and the vehicle ids are the data layer's, shared with calibrate.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from pipeline.config import DatasetConfig, FleetConfig
from pipeline.data.frames import DatasetIndex, FrameRef, McapFrame, SequenceCalibration
from pipeline.data.pairing import pair_nearest
from pipeline.data.rellis3d import fallback_splits
from pipeline.data.vehicles import checked_vehicle_id, vehicle_of
from pipeline.errors import InputError
from pipeline.io.calibration_files import read_initial_guess
from pipeline.io.mcap_reader import DriveError, DriveReader

__all__ = ["index_mcap_drives", "trusted_extrinsic", "trusted_file"]

TRUSTED_SUFFIXES = (".yaml", ".yml", ".json")


def trusted_file(trusted: Path, vehicle: str | None, drive: Path) -> Path:
    """The file of ``dataset.trusted`` that holds ``drive``'s extrinsic: ``trusted`` itself when it is a file, else
    its one ``VEHICLE.yaml`` (``.yml``, ``.json``). The id must be a plain file name
    (:func:`~pipeline.data.vehicles.checked_vehicle_id`), exactly one such file must exist, and it must lie inside
    the folder (a link out of it is refused)."""
    if not trusted.is_dir():
        return trusted
    vehicle = checked_vehicle_id(vehicle, str(drive))
    found = [path for path in (trusted / f"{vehicle}{suffix}" for suffix in TRUSTED_SUFFIXES) if path.is_file()]
    if not found:
        raise InputError(f"dataset.trusted: {trusted} holds no {vehicle}.yaml, .yml or .json for {drive} "
                         f"(vehicle {vehicle!r})")
    if len(found) > 1:
        raise InputError(f"dataset.trusted: {trusted} holds {' and '.join(p.name for p in found)} for vehicle "
                         f"{vehicle!r}: keep one")
    if not found[0].resolve().is_relative_to(trusted.resolve()):
        raise InputError(f"dataset.trusted: {found[0]} links to a file outside {trusted}: refused (copy the file in)")
    return found[0]


def trusted_extrinsic(path: Path) -> np.ndarray:
    """``T_cam_lidar`` from a trusted file (:func:`trusted_file`): anything ``--initial`` reads, a report (JSON or
    YAML) only when its result was accepted."""
    return read_initial_guess(path, where=f"dataset.trusted: {path}", accepted_only=True)


def _drive_frames(drive: Path, root: Path, dataset: DatasetConfig, trusted: Path, fleet: FleetConfig,
                  warnings: list[str]) -> tuple[SequenceCalibration, list[FrameRef], str | None, Path]:
    name = str(drive.relative_to(root).with_suffix(""))
    with DriveReader(drive) as reader:
        lidar_topic = reader.topic_for("cloud", dataset.lidar_topic, option="dataset.lidar_topic")
        image_topic = reader.topic_for("image", dataset.image_topic, option="dataset.image_topic")
        vehicle = vehicle_of(drive, lidar_topic, fleet)
        if vehicle is None and trusted.is_dir():
            raise InputError(f"{drive}: no vehicle id (calibrate.fleet.vehicle_from: {fleet.vehicle_from}), so no "
                             f"file of dataset.trusted {trusted} can be picked for it")
        source = trusted_file(trusted, vehicle, drive)
        T = trusted_extrinsic(source)
        info = reader.camera_info(reader.topic_for("camera_info", dataset.camera_info_topic,
                                                   option="dataset.camera_info_topic"))
        scans, images = reader.stamps(lidar_topic), reader.stamps(image_topic)
        pairs = pair_nearest(np.array([s.stamp_ns for s in scans]), np.array([s.log_time_ns for s in scans]),
                             np.array([s.stamp_ns for s in images]), np.array([s.log_time_ns for s in images]),
                             int(dataset.pair_tolerance_ms * 1e6), warnings)
    calibration = SequenceCalibration(name, info.K, info.D, (info.width, info.height), T)
    frames = [FrameRef(name, drive, drive, int(images[j].stamp_ns), int(scans[i].stamp_ns), (),
                       mcap=McapFrame(lidar_topic, image_topic, int(i), int(j)))
              for i, j in zip(pairs.scans, pairs.images)]
    if not frames:
        warnings.append(f"{drive}: no scan-image pair within {dataset.pair_tolerance_ms:g} ms: left out")
    return calibration, frames, vehicle, source


def index_mcap_drives(root: Path, dataset: DatasetConfig, fleet: FleetConfig, split_seed: int) -> DatasetIndex:
    """Every drive below ``root`` with its trusted extrinsic, paired frames and split (see the module docstring)."""
    if dataset.trusted is None:
        raise InputError("dataset.trusted: dataset.kind mcap needs the trusted extrinsic of its drives (a file, or a "
                         "folder of VEHICLE.yaml files)")
    trusted = Path(dataset.trusted)
    if not trusted.exists():
        raise InputError(f"dataset.trusted: {trusted} does not exist")
    drives = sorted(Path(root).rglob("*.mcap"))
    if not drives:
        raise InputError(f"dataset.root: {root} holds no .mcap drives")
    warnings: list[str] = []
    sequences, by_name, used = [], {}, {}
    for drive in drives:
        try:
            calibration, frames, vehicle, source = _drive_frames(drive, Path(root), dataset, trusted, fleet, warnings)
        except DriveError as exc:
            raise InputError(str(exc)) from None
        if frames:
            sequences.append(calibration)
            by_name[calibration.name] = frames
            used.setdefault((vehicle, source), []).append(calibration.name)
    membership, split_source = fallback_splits(list(by_name), {n: [(0, k) for k in range(len(f))]
                                                               for n, f in by_name.items()}, split_seed)
    frames = [FrameRef(f.sequence, f.image_path, f.scan_path, f.image_stamp_ns, f.scan_stamp_ns,
                       (membership[(name, k)],), mcap=f.mcap)
              for name, drive_frames in by_name.items() for k, f in enumerate(drive_frames)]
    return DatasetIndex("mcap", "drive", Path(root), sequences, frames, "timestamp",
                        split_source.replace("sequence", "drive"), warnings=warnings,
                        trusted=[_trusted_record(vehicle, source, names) for (vehicle, source), names in used.items()])


def _trusted_record(vehicle: str | None, source: Path, drives: list[str]) -> dict:
    """What the ingest manifest records of a trusted file: which vehicle's drives read it, and its contents' digest
    at the time (an edit shows)."""
    digest = hashlib.sha256(source.read_bytes()).hexdigest()
    return {"vehicle": vehicle, "file": str(source.resolve()), "sha256": digest, "drives": len(drives)}
