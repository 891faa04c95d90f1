"""Stage ``precompute``: the frame store -> network inputs, subsampled clouds and fixed evaluation perturbations.

Reads ``precompute`` and the trained ranges (``stages`` and the offsets pretraining of ``train.pretrain_*``, for
culling and the evaluation perturbations; not their ``epochs``: a longer training must not invalidate the inputs, and
with them every trained stage downstream). Upstream: ``ingest``. Output ``<workdir>/precompute/<key>/inputs.zarr``
(layout in :mod:`pipeline.data.inputs`) and ``lccnet/<split>_RT_<stage>.csv`` beside it.
"""

from __future__ import annotations

from pipeline.config import Config, keyed_plain, trained_ranges
from pipeline.data.inputs import INPUTS, LCCNET, write_inputs
from pipeline.workflow.runner import StageRun, StageSpec
from stages.ingest import STORE

VERSION = 2  # 2: every chunk of inputs.zarr carries zstd's content checksum (a damaged chunk is an error)


def run(stage: StageRun) -> dict:
    config = stage.config
    return write_inputs(stage.out_dir / INPUTS, stage.upstream["ingest"] / STORE, config.precompute,
                        list(trained_ranges(config)))


def stage_ranges(config: Config) -> list[dict]:
    """What the precompute reads of each trained range: its name and ranges, in order."""
    return [{"name": s.name, "max_translation_m": s.max_translation_m, "max_rotation_deg": s.max_rotation_deg,
             "translation_axes": list(s.translation_axes)} for s in trained_ranges(config)]


def specs(config: Config) -> list[StageSpec]:
    return [StageSpec(
        name="precompute",
        folder="precompute",
        version=VERSION,
        config={"precompute": keyed_plain(config.precompute), "stages": stage_ranges(config)},
        reads=("train",),  # trained_ranges reads train.pretrain; the key holds the ranges it makes (stage_ranges)
        run=run,
        upstream=("ingest",),
        outputs=(INPUTS, LCCNET),
        description="network inputs, subsampled clouds, fixed evaluation perturbations",
    )]
