"""The dataset kinds ingest reads (``dataset.kind``), in one registry, and a fingerprint of a dataset's files.

A :class:`DatasetKind` names how to index a dataset root into a :class:`~pipeline.data.frames.DatasetIndex`
(:func:`~pipeline.data.rellis3d.index_rellis3d`, :func:`~pipeline.data.kitti_odometry.index_kitti_odometry`,
:func:`~pipeline.data.mcap_dataset.index_mcap_drives`) and what else its frames depend on besides the ``dataset``
and ``ingest`` sections (the ingest key's extra material): for ``mcap``, which vehicle id picks a drive's trusted
extrinsic. :data:`DATASET_KINDS` holds every kind; its names are the values ``dataset.kind`` allows (a test checks the
two agree). A new kind is one reader module and one entry here.

The fingerprint (relative paths and sizes of every file under the root, digested) joins the ingest stage's cache key,
so a changed dataset is ingested again while a moved or re-read one is not.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from pipeline.config import Config
from pipeline.data.frames import DatasetIndex
from pipeline.data.kitti_odometry import index_kitti_odometry
from pipeline.data.mcap_dataset import index_mcap_drives
from pipeline.data.rellis3d import index_rellis3d
from pipeline.errors import InputError

__all__ = ["DATASET_KINDS", "DatasetKind", "dataset_kind", "fingerprint", "index_dataset"]


@dataclass(frozen=True)
class DatasetKind:
    """One value of ``dataset.kind``: how its root is indexed and what else keys its store."""

    name: str  # the dataset.kind value
    index: Callable[[Path, Config], DatasetIndex]  # (dataset root, config) -> the frames to ingest
    key_material: Callable[[Config], dict] = lambda config: {}  # the ingest key's entries beyond dataset and ingest


def _rellis3d(root: Path, config: Config) -> DatasetIndex:
    dataset, ingest = config.dataset, config.ingest
    return index_rellis3d(root, dataset.lidar, dataset.distortion, dataset.sequences, dataset.pair_tolerance_ms,
                          ingest.split_seed, skip_errors=ingest.on_error == "skip")


def _kitti_odometry(root: Path, config: Config) -> DatasetIndex:
    return index_kitti_odometry(root, config.dataset.sequences)


def _mcap(root: Path, config: Config) -> DatasetIndex:
    return index_mcap_drives(root, config.dataset, config.calibrate.fleet, config.ingest.split_seed)


def _mcap_key(config: Config) -> dict:
    """A drive's vehicle id picks its trusted extrinsic: how the id is read joins the key."""
    fleet = config.calibrate.fleet
    return {"calibrate": {"fleet": {"vehicle_from": fleet.vehicle_from,
                                    **({"metadata_key": fleet.metadata_key} if fleet.vehicle_from == "metadata"
                                       else {})}}}


DATASET_KINDS = {kind.name: kind for kind in (
    DatasetKind("rellis3d", _rellis3d),
    DatasetKind("kitti_odometry", _kitti_odometry, lambda config: {"extrinsic": "exact"}),  # stores made before the
    # exact rectified offset of T_cam2_velo ([I | K^-1 P2[:, 3]] Tr, issue 28) are ingested again
    DatasetKind("mcap", _mcap, _mcap_key),
)}


def dataset_kind(name: str) -> DatasetKind:
    """The registered kind ``name`` (``dataset.kind``); the config's check allows no other."""
    return DATASET_KINDS[name]


def index_dataset(root: Path, config: Config) -> DatasetIndex:
    """The frames of the dataset at ``root`` as ``dataset.kind`` reads them."""
    return dataset_kind(config.dataset.kind).index(root, config)


def fingerprint(root: Path) -> dict:
    """A digest of the relative paths and sizes of every file under the source root."""
    if not root.is_dir():
        raise InputError(f"dataset.root: {root} does not exist or is not a folder")
    files = []
    for folder, _, names in sorted(os.walk(root)):
        for name in sorted(names):
            path = Path(folder) / name
            files.append([str(path.relative_to(root)), path.stat().st_size])
    listing = hashlib.sha256(json.dumps(files).encode()).hexdigest()
    return {
        "root": str(root.resolve()),
        "files": len(files),
        "bytes": sum(s for _, s in files),
        "listing_sha256": listing,
    }
