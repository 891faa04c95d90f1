"""Stage ``ingest``: a RELLIS-3D (or KITTI odometry) tree on disk -> the chunked Zarr frame store.

Reads the config sections ``dataset`` and ``ingest`` (all but ``ingest.jobs``, which does not change the output).
Upstream: ``synth`` when ``dataset.root`` is null (the synthetic world of this config); otherwise the key includes a
fingerprint of the source files (relative paths and sizes). Output: ``<workdir>/ingest/<key>/store.zarr`` (schema in
``pipeline/data/store.py``). Resumable: an interrupted ingest continues from the frames already written.

VERSION 2: store schema 2 (the source image bytes instead of decoded, zstd-compressed pixels).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import click

from pipeline.config import Config, to_plain
from pipeline.data.kitti_odometry import index_kitti_odometry
from pipeline.data.rellis3d import index_rellis3d
from pipeline.errors import InputError
from pipeline.data.ingest import write_store
from pipeline.workflow.runner import StageRun, StageSpec

VERSION = 2  # 2: store schema 2 (source image bytes, decoded on read)
STORE = "store.zarr"
UNKEYED = ("jobs",)  # ingest settings that do not change the store


def source_root(run_upstream: dict[str, Path], config: Config) -> Path:
    if config.dataset.root is None:
        return run_upstream["synth"] / "Rellis-3D"
    return Path(config.dataset.root)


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
    return {"root": str(root.resolve()), "files": len(files), "bytes": sum(s for _, s in files), "listing_sha256": listing}


def index_dataset(root: Path, config: Config):
    dataset, ingest = config.dataset, config.ingest
    if dataset.kind == "kitti_odometry":
        return index_kitti_odometry(root, dataset.sequences)
    return index_rellis3d(root, dataset.lidar, dataset.distortion, dataset.sequences, dataset.pair_tolerance_ms,
                          ingest.split_seed, skip_errors=ingest.on_error == "skip")


def _run(run: StageRun) -> dict:
    config = run.config
    index = index_dataset(source_root(run.upstream, config), config)
    for message in index.warnings:
        run.warn(message)
    result = write_store(run.out_dir / STORE, index, config.ingest.jobs, skip_errors=config.ingest.on_error == "skip")
    for message in index.skipped + result["skipped"]:
        run.warn(f"skipped: {message}")
    return {**result, "pairing": index.pairing, "split_source": index.split_source, "skipped": index.skipped + result["skipped"]}


def specs(config: Config) -> list[StageSpec]:
    ingest = {k: v for k, v in to_plain(config.ingest).items() if k not in UNKEYED}
    root = config.dataset.root
    return [
        StageSpec(
            name="ingest",
            folder="ingest",
            version=VERSION,
            config={"dataset": to_plain(config.dataset), "ingest": ingest},
            run=_run,
            upstream=("synth",) if root is None else (),
            inputs=(lambda: fingerprint(Path(root))) if root is not None else None,
            resumable=True,
            description="dataset on disk -> chunked Zarr store",
        )
    ]


def register(cli: click.Group) -> None:
    @cli.command("ingest")
    @click.option("--root", type=click.Path(file_okay=False), help="Dataset root (dataset.root); default: the synthetic world.")
    @click.option("--force", is_flag=True, help="Recompute even if cached.")
    @click.option("--dry-run", is_flag=True, help="Print what would run and why; change nothing.")
    @click.pass_obj
    def ingest_command(session, root, force, dry_run):
        """Ingest RELLIS-3D (or KITTI odometry) into a chunked Zarr store."""
        if root is not None:
            session.overrides += (f"dataset.root={Path(root).resolve()}",)
        outputs = session.run(["ingest"], force=force, dry_run=dry_run)
        if outputs:
            click.echo(f"ingest: {outputs['ingest'] / STORE}")
