"""Stage ``ingest``: a RELLIS-3D (or KITTI odometry) tree, or a folder of logged MCAP drives, -> the chunked Zarr store.

Reads the config sections ``dataset`` and ``ingest`` (all but ``ingest.jobs``, which does not change the output), and
for ``dataset.kind: mcap`` ``calibrate.fleet.vehicle_from`` (and ``metadata_key`` when it reads metadata: a drive's
vehicle picks its trusted extrinsic) and a digest of the contents of ``dataset.trusted``.
Upstream: ``synth`` when ``dataset.root`` is null (the synthetic world of this config); otherwise the key includes a
fingerprint of the source files (relative paths and sizes, :func:`pipeline.data.sources.fingerprint`). Output:
``<workdir>/ingest/<key>/store.zarr`` (schema in ``pipeline/data/store.py``). Resumable: an interrupted ingest
continues from the frames already written.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from pipeline.config import Config, keyed_plain, to_plain
from pipeline.data.ingest import write_store
from pipeline.data.sources import dataset_kind, fingerprint, index_dataset
from pipeline.workflow.runner import StageRun, StageSpec
from stages.synth import DATASET_DIR

VERSION = 3  # 2: store schema 2 (source image bytes, decoded on read); 3: every chunk checksummed (zstd, crc32c)
STORE = "store.zarr"
UNKEYED = ("jobs",)  # ingest settings that do not change the store


def source_root(upstream: dict[str, Path], config: Config) -> Path:
    """The dataset root: ``dataset.root``, or the synthetic world's RELLIS-3D tree when it is null."""
    return upstream["synth"] / DATASET_DIR if config.dataset.root is None else Path(config.dataset.root)


def run(stage: StageRun) -> dict:
    config = stage.config
    skip = config.ingest.on_error == "skip"
    root = source_root(stage.upstream, config)
    index = index_dataset(root, config)
    for message in index.warnings:
        stage.warn(message)
    result = write_store(stage.out_dir / STORE, index, config.ingest.jobs, skip_errors=skip)
    skipped = index.skipped + result["skipped"]
    for message in skipped:
        stage.warn(f"skipped: {message}")
    trusted = {"trusted": index.trusted} if index.trusted else {}  # mcap: the file each vehicle's truth came from
    return {**result, "pairing": index.pairing, "split_source": index.split_source, "skipped": skipped, **trusted}


def trusted_digest(path: Path) -> dict:
    """A digest of the contents of ``dataset.trusted`` (a file, or every file below a folder, with its relative path):
    an edited extrinsic is a new store."""
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path] if path.is_file() else []
    digest = hashlib.sha256()
    for file in files:
        digest.update(f"{file.relative_to(path) if path.is_dir() else file.name}\n".encode())
        digest.update(file.read_bytes())
    return {"path": str(path.resolve()), "files": len(files), "sha256": digest.hexdigest()}


def _inputs(config: Config) -> dict:
    """Fingerprints of the dataset root and, when given, of the trusted extrinsics."""
    found = fingerprint(Path(config.dataset.root))
    if config.dataset.trusted is not None:
        found["trusted"] = trusted_digest(Path(config.dataset.trusted))
    return found


def specs(config: Config) -> list[StageSpec]:
    ingest = {k: v for k, v in to_plain(config.ingest).items() if k not in UNKEYED}
    root = config.dataset.root
    key = {"dataset": keyed_plain(config.dataset), "ingest": ingest,
           **dataset_kind(config.dataset.kind).key_material(config)}
    return [StageSpec(
        name="ingest",
        folder="ingest",
        version=VERSION,
        config=key,
        run=run,
        upstream=("synth",) if root is None else (),
        inputs=(lambda: _inputs(config)) if root is not None else None,
        outputs=(STORE,),
        resumable=True,
        description="dataset on disk -> chunked Zarr store",
    )]
