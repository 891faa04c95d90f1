"""Stage ``evaluate``: the paper's metrics on the fixed test perturbations, each stage alone and the chain.

Reads ``evaluate``; upstream: ``ingest``, ``precompute`` and every ``train.<range>``. Writes ``metrics.json``
(:func:`pipeline.learn.evaluation.evaluate_models`: single-stage, each model on its own range; chain, all models in
order from the widest range's perturbations, the residual after each; every entry beside the no-correction baseline
of the same perturbations) and ``table.md`` shaped like the paper's tables (:mod:`pipeline.learn.tables`).
"""

from __future__ import annotations

import json

import torch

from pipeline.config import Config, to_plain
from pipeline.data import store
from pipeline.data.inputs import INPUTS, NetworkInputs
from pipeline.learn.evaluation import evaluate_models
from pipeline.learn.model_file import MODEL_FILE, load_model
from pipeline.learn.tables import render_tables
from pipeline.workflow.runner import StageRun, StageSpec
from stages.ingest import STORE
from stages.train import stage_name

VERSION = 3  # 2: metrics.json names the widest range (the chain's perturbations); 3: evaluate.min_points honoured


def run(stage: StageRun) -> dict:
    config = stage.config
    models = [load_model(stage.upstream[stage_name(s.name)] / MODEL_FILE, torch.device("cpu")).network
              for s in config.stages]
    metrics = evaluate_models(NetworkInputs(stage.upstream["precompute"] / INPUTS),
                              store.open_store(stage.upstream["ingest"] / STORE), config.stages, models,
                              config.precompute, config.evaluate.batch_size, config.evaluate.min_points)
    (stage.out_dir / "metrics.json").write_text(json.dumps(metrics, indent=1))
    (stage.out_dir / "table.md").write_text(render_tables(metrics))
    final, baseline = metrics["chain"][f"after_{config.stages[-1].name}"], metrics["chain"]["baseline"]
    return {
        "chain_mean_translation_cm": final["mean_translation_cm"],
        "chain_mean_rotation_deg": final["mean_rotation_deg"],
        "baseline_mean_translation_cm": baseline["mean_translation_cm"],
        "baseline_mean_rotation_deg": baseline["mean_rotation_deg"],
    }


def specs(config: Config) -> list[StageSpec]:
    return [StageSpec(
        name="evaluate",
        folder="evaluate",
        version=VERSION,
        config={"evaluate": to_plain(config.evaluate)},
        run=run,
        upstream=("ingest", "precompute", *(stage_name(s.name) for s in config.stages)),
        description="metrics and tables, single-stage and chained",
    )]
