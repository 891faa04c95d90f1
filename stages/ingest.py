"""Stage ``ingest``: a RELLIS-3D (or KITTI odometry) tree on disk -> the chunked Zarr frame store.

Reads the config sections ``dataset`` and ``ingest`` (all but ``ingest.jobs``, which does not change the output).
Upstream: ``synth`` when ``dataset.root`` is null (the synthetic world of this config); otherwise the key includes a
fingerprint of the source files (relative paths and sizes, :func:`pipeline.data.sources.fingerprint`). Output:
``<workdir>/ingest/<key>/store.zarr`` (schema in ``pipeline/data/store.py``). Resumable: an interrupted ingest
continues from the frames already written.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.config import Config, to_plain
from pipeline.data.ingest import write_store
from pipeline.data.sources import fingerprint, index_dataset
from pipeline.workflow.runner import StageRun, StageSpec
from stages.synth import DATASET_DIR

VERSION = 2  # 2: store schema 2 (source image bytes, decoded on read)
STORE = "store.zarr"
UNKEYED = ("jobs",)  # ingest settings that do not change the store


def source_root(upstream: dict[str, Path], config: Config) -> Path:
    """The dataset root: ``dataset.root``, or the synthetic world's RELLIS-3D tree when it is null."""
    return upstream["synth"] / DATASET_DIR if config.dataset.root is None else Path(config.dataset.root)


def run(stage: StageRun) -> dict:
    config = stage.config
    skip = config.ingest.on_error == "skip"
    index = index_dataset(source_root(stage.upstream, config), config.dataset, config.ingest)
    for message in index.warnings:
        stage.warn(message)
    result = write_store(stage.out_dir / STORE, index, config.ingest.jobs, skip_errors=skip)
    skipped = index.skipped + result["skipped"]
    for message in skipped:
        stage.warn(f"skipped: {message}")
    return {**result, "pairing": index.pairing, "split_source": index.split_source, "skipped": skipped}


def specs(config: Config) -> list[StageSpec]:
    ingest = {k: v for k, v in to_plain(config.ingest).items() if k not in UNKEYED}
    root = config.dataset.root
    return [StageSpec(
        name="ingest",
        folder="ingest",
        version=VERSION,
        config={"dataset": to_plain(config.dataset), "ingest": ingest},
        run=run,
        upstream=("synth",) if root is None else (),
        inputs=(lambda: fingerprint(Path(root))) if root is not None else None,
        resumable=True,
        description="dataset on disk -> chunked Zarr store",
    )]
