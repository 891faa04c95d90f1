"""Stage ``train.<range>``: one LCCNet + MP + SCL network per miscalibration range (``stages`` in the config).

Each range is its own cache entry (``<workdir>/train/<key>/``) keyed by that range, ``model``, ``scl``, ``train``
(except ``train.threads``; with SCL off, ``scl`` is only ``enabled`` and ``train.scl_batch_size`` is left out, since
neither changes what is trained) and its upstream keys: ``precompute`` (and so everything before it), ``ingest`` (the native
cameras), and, with ``train.init_from_previous``, the previous (wider) range, whose weights it starts from. With
``train.init_weights`` the first range starts from that ``model.pt`` instead of fresh weights (fine-tuning, or a
curriculum across configs); the file's SHA-256 joins that range's key, and a file whose weights do not fit the
configured network is refused before anything runs. Each phase of ``train.pretrain`` is a stage ``train.<name>`` that
trains a network on offsets alone (no rotation; some axes only with ``translation_axes``), from the phase before, and
the first range starts from the last phase; no phase is part of the chain (README, "Status": without rotation the
sideways offset learns, with the height left out the forward one, and with ``model.decoder_context: lidar`` the first
range keeps them).
Outputs: ``model.pt`` (weights, range, key, architecture, network input), ``metrics.jsonl`` (one line per epoch), ``curves.png`` (the losses
per epoch) and ``checkpoint.pt`` (written
atomically every epoch; an interrupted training resumes from it, also when the range was initialised from another).
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import click
import torch

from pipeline.config import Config, StageRange, pretraining_ranges, to_plain
from pipeline.errors import StageError
from pipeline.learn.model.lccnet import LCCNet
from pipeline.calibrate.chain import ModelFileError, load_model
from pipeline.workflow.runner import StageRun, StageSpec
from pipeline.learn.training import MODEL, train_stage

VERSION = 3  # 2: model.pt carries its architecture and network input; 3: and its validation figures
SCL_PHASE_VERSION = VERSION + 1  # a pretraining phase with SCL on composes b^2 inputs, not b^3 (b copies of each);
# derived, so that a bump of VERSION retrains these phases too
log = logging.getLogger("calibpipe")


def stage_name(range_name: str) -> str:
    return f"train.{range_name}"


def device_for(config: Config) -> torch.device:
    wanted = config.train.device
    if wanted == "cuda" and not torch.cuda.is_available():
        raise StageError("train.device: cuda requested but no CUDA device is available")
    return torch.device("cuda" if wanted in ("cuda", "auto") and torch.cuda.is_available() else "cpu")


def init_weights_fingerprint(config: Config) -> dict:
    """The key material of ``train.init_weights``: its path and SHA-256, after checking that its weights fit the
    network this config builds (:class:`~pipeline.calibrate.chain.ModelFileError` naming the file otherwise)."""
    path = Path(config.train.init_weights)
    trained = load_model(path, torch.device("cpu"))
    expected = LCCNet.from_config(config, load_rgb_weights=False).state_dict()
    found = trained.network.state_dict()
    for name, tensor in expected.items():
        if name not in found or found[name].shape != tensor.shape:
            got = tuple(found[name].shape) if name in found else "missing"
            raise ModelFileError(f"train.init_weights: {path} does not fit this config's network ({name}: {got} in "
                                 f"the file, {tuple(tensor.shape)} here; check model.* and precompute.input_*)")
    return {"init_weights": str(path.resolve()), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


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


def _runner(stage: StageRange, previous: str | None, first: bool):
    def run(run: StageRun) -> dict:
        config = run.config
        if previous is not None:
            init = run.upstream[previous] / MODEL
        else:
            init = Path(config.train.init_weights) if first and config.train.init_weights else None
        return train_stage(
            run.out_dir, run.upstream["precompute"] / "inputs.zarr", run.upstream["ingest"] / "store.zarr", stage, config,
            init, run.key, device_for(config),
            log=lambda message: log.info("%s: %s", run.name, message),
        )

    return run


def specs(config: Config) -> list[StageSpec]:
    unused = {"threads"} if config.scl.enabled else {"threads", "scl_batch_size"}
    train = {k: v for k, v in to_plain(config.train).items() if k not in unused}
    scl = to_plain(config.scl) if config.scl.enabled else {"enabled": False}
    out, pretraining = [], pretraining_ranges(config)
    for i, (stage, previous) in enumerate(training_order(config)):
        first = i == 0
        out.append(StageSpec(
            name=stage_name(stage.name),
            folder="train",
            version=SCL_PHASE_VERSION if stage in pretraining and config.scl.enabled else VERSION,
            config={"stage": to_plain(stage), "model": to_plain(config.model), "scl": scl, "train": train},
            run=_runner(stage, previous, first),
            upstream=("ingest", "precompute") + ((previous,) if previous else ()),
            inputs=(lambda: init_weights_fingerprint(config)) if first and config.train.init_weights else None,
            resumable=True,
            distributed=True,
            description=(f"pretrain on offsets alone ({stage.name})" if stage in pretraining
                         else f"train the {stage.name} network"),
        ))
    return out


def register(cli: click.Group) -> None:
    @cli.command("train")
    @click.option("--stage", "names", multiple=True, metavar="NAME", help="Train this range (repeatable).")
    @click.option("--all-stages", is_flag=True, help="Train every range of the config, widest first.")
    @click.option("--force", is_flag=True, help="Retrain even if cached.")
    @click.option("--dry-run", is_flag=True, help="Print what would run and why; change nothing.")
    @click.pass_obj
    def train_command(session, names, all_stages, force, dry_run):
        """Train one network per miscalibration range (LCCNet + max-pooling + SCL)."""
        ranges = [s.name for s in session.config.stages]
        if not names and not all_stages:
            raise click.UsageError(f"choose --all-stages or --stage NAME (ranges: {', '.join(ranges)})")
        unknown = [n for n in names if n not in ranges]
        if unknown:
            raise click.UsageError(f"--stage {unknown[0]}: not a range of this config ({', '.join(ranges)})")
        targets = [stage_name(n) for n in (ranges if all_stages else names)]
        outputs = session.run(targets, force=force, dry_run=dry_run)
        for target in targets:
            if target in outputs:
                click.echo(f"{target}: {outputs[target] / MODEL}")
