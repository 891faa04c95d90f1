"""Stage ``train.<range>``: one LCCNet + MP + SCL network per miscalibration range (``stages`` in the config).

Each range is its own cache entry (``<workdir>/train/<key>/``) keyed by that range, ``model``, ``scl``, ``train``
(except ``train.threads``; with SCL off, ``scl`` is only ``enabled`` and ``train.scl_batch_size`` is left out, since
neither changes what is trained) and its upstream keys: ``precompute`` (and so everything before it), ``ingest`` (the
native cameras), and, with ``train.init_from_previous``, the previous (wider) range, whose weights it starts from.
With ``train.init_weights`` the first range starts from that ``model.pt`` instead of fresh weights (fine-tuning, or a
curriculum across configs); the file's SHA-256 joins that range's key (read as bytes: ``calibpipe status`` never loads
a model), and a file whose weights do not fit the configured network is refused before that range trains. Each phase
of ``train.pretrain`` is a stage ``train.<name>`` that trains a network on offsets alone (no rotation; some axes only
with ``translation_axes``), from the phase before, and the first range starts from the last phase; no phase is part of
the chain (docs/results.md: without rotation the sideways offset learns, with the height left out the forward one, and
with ``model.decoder_context: lidar`` the first range keeps them). Outputs: ``model.pt`` (weights, range, key,
architecture, network input), ``metrics.jsonl`` (one line per epoch), ``curves.png`` (the losses and the per-axis
validation errors per epoch), with ``train.tensorboard`` the same scalars in ``tensorboard/``, and ``checkpoint.pt``
(written atomically every epoch; an interrupted training resumes from it, also when the range was initialised from
another).
"""

from __future__ import annotations

import logging
from pathlib import Path

from pipeline.config import Config, StageRange, keyed_plain, pretraining_ranges
from pipeline.core.device import device_for
from pipeline.data.inputs import INPUTS
from pipeline.learn.model_file import MODEL_FILE, check_fits, model_file_digest
from pipeline.learn.training import METRICS, train_stage
from pipeline.workflow.runner import StageRun, StageSpec
from stages.ingest import STORE

# options that join the key only away from LCCNet's values, so models trained before they existed stay cached
VERSION = 3  # 2: model.pt carries its architecture and network input; 3: and its validation figures
SCL_PHASE_VERSION = VERSION + 1  # a pretraining phase with SCL on composes b^2 inputs, not b^3 (b copies of each);
# derived, so that a bump of VERSION retrains these phases too
log = logging.getLogger("calibpipe")


def stage_name(range_name: str) -> str:
    return f"train.{range_name}"


def training_order(config: Config) -> list[tuple[StageRange, str | None]]:
    """Every trained range in training order (the pretraining phases first, then the chain's ``stages``), each
    with the train stage whose ``model.pt`` it starts from: the phase before for a phase and for the first range, the
    previous range with ``train.init_from_previous``, else ``None`` (fresh weights, or ``train.init_weights`` for the
    very first)."""
    pretraining = pretraining_ranges(config)
    order, previous = [], None
    for stage in pretraining + config.stages:
        order.append((stage, previous))
        starts_next = config.train.init_from_previous or stage in pretraining
        previous = stage_name(stage.name) if starts_next else None
    return order


def _runner(stage_range: StageRange, previous: str | None, first: bool):
    def run(stage: StageRun) -> dict:
        config = stage.config
        if previous is not None:
            init = stage.upstream[previous] / MODEL_FILE
        else:
            init = Path(config.train.init_weights) if first and config.train.init_weights else None
            if init is not None:
                check_fits(init, config)
        return train_stage(stage.out_dir, stage.upstream["precompute"] / INPUTS, stage.upstream["ingest"] / STORE,
                           stage_range, config, init, stage.key, device_for(config.train.device, "train.device"),
                           log=lambda message: log.info("%s: %s", stage.name, message))

    return run


def specs(config: Config) -> list[StageSpec]:
    unused = {"threads", "overlap_rendering"}  # how fast, never what is trained
    if not config.scl.enabled:
        unused |= {"scl_batch_size", "scl_groups"}
    train = {k: v for k, v in keyed_plain(config.train).items() if k not in unused}
    scl = keyed_plain(config.scl) if config.scl.enabled else {"enabled": False}
    model = keyed_plain(config.model)
    out, pretraining = [], pretraining_ranges(config)
    for i, (stage, previous) in enumerate(training_order(config)):
        first = i == 0
        out.append(StageSpec(
            name=stage_name(stage.name),
            folder="train",
            version=SCL_PHASE_VERSION if stage in pretraining and config.scl.enabled else VERSION,
            config={"stage": keyed_plain(stage), "model": model, "scl": scl, "train": train,
                    "evaluate": {"batch_size": config.evaluate.batch_size}},  # the validation's batches
            run=_runner(stage, previous, first),
            upstream=("ingest", "precompute") + ((previous,) if previous else ()),
            inputs=(lambda: model_file_digest(Path(config.train.init_weights)))
            if first and config.train.init_weights else None,
            outputs=(MODEL_FILE, METRICS),  # the checkpoint and the curves may go: the model stays a hit
            resumable=True,
            distributed=True,
            description=(f"pretrain on offsets alone ({stage.name})" if stage in pretraining
                         else f"train the {stage.name} network"),
        ))
    return out
