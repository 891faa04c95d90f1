"""The dataset a config names, on disk: its reader (RELLIS-3D or KITTI odometry; logged MCAP drives are indexed by
:mod:`pipeline.calibrate.fleet_dataset`) and a fingerprint of its files.

The fingerprint (relative paths and sizes of every file under the root, digested) joins the ingest stage's cache key,
so a changed dataset is ingested again while a moved or re-read one is not.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from pipeline.config import DatasetConfig, IngestConfig
from pipeline.data.frames import DatasetIndex
from pipeline.data.kitti_odometry import index_kitti_odometry
from pipeline.data.rellis3d import index_rellis3d
from pipeline.errors import InputError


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


def index_dataset(root: Path, dataset: DatasetConfig, ingest: IngestConfig) -> DatasetIndex:
    """The frames of the dataset at ``root`` as ``dataset.kind`` reads them (``rellis3d``, ``kitti_odometry``; the
    ingest stage indexes ``mcap`` with :mod:`pipeline.calibrate.fleet_dataset`)."""
    if dataset.kind == "kitti_odometry":
        return index_kitti_odometry(root, dataset.sequences)
    return index_rellis3d(root, dataset.lidar, dataset.distortion, dataset.sequences, dataset.pair_tolerance_ms,
                          ingest.split_seed, skip_errors=ingest.on_error == "skip")
