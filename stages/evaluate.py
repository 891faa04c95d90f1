"""Stage ``evaluate``: the paper's metrics on the fixed test perturbations, each stage alone and the chain.

Reads ``evaluate``; upstream: ``ingest``, ``precompute`` and every ``train.<range>``. Writes ``metrics.json``
(single-stage: each model on its own range; chain: all models in order from the widest range's perturbations, the
residual after each model; every entry beside the no-correction baseline of the same perturbations) and ``table.md``
shaped like the paper's tables (mean absolute x, y, z in cm and roll, pitch, yaw in degrees, and their averages).
"""

from __future__ import annotations

import json

import click
import numpy as np
import torch
import zarr

from pipeline.learn import evaluation as ev
from pipeline.data import precompute as pc
from pipeline.data import store
from pipeline.config import Config, to_plain
from pipeline.learn.model.lccnet import LCCNet
from pipeline.workflow.runner import StageRun, StageSpec
from pipeline.learn.training import MODEL
from stages.train import stage_name

VERSION = 2  # 2: metrics.json names the widest range (the chain's perturbations)


def _load_model(path, config: Config) -> LCCNet:
    model = LCCNet.from_config(config, load_rgb_weights=False)
    model.load_state_dict(torch.load(path, weights_only=False)["model"])
    return model


def table_row(label: str, s: dict) -> str:
    """One row of the paper-shaped table: mean absolute x, y, z, their mean, roll, pitch, yaw, their mean."""
    t, r = s["translation_cm"], s["rotation_deg"]
    cells = [t[a]["mean"] for a in ev.AXES_T] + [s["mean_translation_cm"]] + [r[a]["mean"] for a in ev.AXES_R] + [s["mean_rotation_deg"]]
    return f"| {label} | " + " | ".join("—" if c is None else f"{c:.2f}" for c in cells) + " |"


HEADER = ("| | x (cm) | y (cm) | z (cm) | mean (cm) | roll (°) | pitch (°) | yaw (°) | mean (°) |\n"
          "|---|---|---|---|---|---|---|---|---|")


def _run(run: StageRun) -> dict:
    config = run.config
    p = config.precompute
    inputs = zarr.open_group(str(run.upstream["precompute"] / "inputs.zarr"), mode="r")
    source = store.open_store(run.upstream["ingest"] / "store.zarr")
    rows = inputs["splits/test"][:]
    rgb = torch.from_numpy(np.stack([inputs["rgb"][int(r)] for r in rows])).permute(0, 3, 1, 2).float().div(255.0)
    offsets = inputs["offsets"][:]
    clouds = [inputs["points"][int(offsets[r]) : int(offsets[r + 1])] for r in rows]
    cameras = [pc.frame_camera(source, int(inputs["frames"][int(r)])) for r in rows]
    models = [_load_model(run.upstream[stage_name(s.name)] / MODEL, config) for s in config.stages]
    metrics: dict = {"frames": int(len(rows)), "widest": config.stages[0].name, "single": {}, "chain": {}}
    for stage, model in zip(config.stages, models):
        table = inputs[f"eval/{stage.name}/test/perturbation"][:]
        H = pc.perturbation_matrices(table)
        depth = torch.from_numpy(inputs[f"eval/{stage.name}/test/depth"][:])[:, None]
        C = ev.corrections(model, rgb, depth, config.evaluate.batch_size)
        baseline = ev.summarise(ev.residual_errors(H))
        result = ev.summarise(ev.residual_errors(np.einsum("nij,njk->nik", C, H)))
        metrics["single"][stage.name] = {"baseline": baseline, "model": result}
    table = inputs[f"eval/{config.stages[0].name}/test/perturbation"][:]
    H = pc.perturbation_matrices(table)
    residuals = ev.chain(models, rgb, clouds, H, cameras, (p.input_height, p.input_width), p.interpolation, p.max_depth_m,
                         config.evaluate.batch_size)
    baseline = ev.summarise(ev.residual_errors(H))
    metrics["chain"]["baseline"] = baseline
    for stage, E in zip(config.stages, residuals):
        metrics["chain"][f"after_{stage.name}"] = ev.summarise(ev.residual_errors(E))
    (run.out_dir / "metrics.json").write_text(json.dumps(metrics, indent=1))
    (run.out_dir / "table.md").write_text(render_tables(metrics))
    final = metrics["chain"][f"after_{config.stages[-1].name}"]
    return {"chain_mean_translation_cm": final["mean_translation_cm"], "chain_mean_rotation_deg": final["mean_rotation_deg"],
            "baseline_mean_translation_cm": baseline["mean_translation_cm"],
            "baseline_mean_rotation_deg": baseline["mean_rotation_deg"]}


def render_tables(metrics: dict, stages: list[str] | None = None, chain: bool = True) -> str:
    """``metrics.json`` as paper-shaped Markdown: the single-stage table of ``stages`` (every range when ``None``, no
    table when empty) and, with ``chain``, the chain table."""
    names = list(metrics["single"]) if stages is None else stages
    lines = [f"# Evaluation on {metrics['frames']} test frames"]
    if names:
        lines += ["", "## Single stage (each model on its own range)", "", HEADER]
        for name in names:
            single = metrics["single"][name]
            lines += [table_row(f"{name} no correction", single["baseline"]), table_row(f"{name} model", single["model"])]
    if chain:
        lines += ["", f"## Chain from the {metrics['widest']} perturbations", "", HEADER]
        lines += [table_row("no correction" if key == "baseline" else key.replace("_", " ", 1), value)
                  for key, value in metrics["chain"].items()]
    return "\n".join(lines) + "\n"


def specs(config: Config) -> list[StageSpec]:
    return [StageSpec(
        name="evaluate",
        folder="evaluate",
        version=VERSION,
        config={"evaluate": to_plain(config.evaluate)},
        run=_run,
        upstream=("ingest", "precompute", *(stage_name(s.name) for s in config.stages)),
        description="metrics and tables, single-stage and chained",
    )]


def register(cli: click.Group) -> None:
    @cli.command("evaluate")
    @click.option("--stage", "names", multiple=True, metavar="NAME", help="Print this range's single-stage rows (repeatable).")
    @click.option("--chain", is_flag=True, help="Print the chain table.")
    @click.option("--force", is_flag=True, help="Recompute even if cached.")
    @click.option("--dry-run", is_flag=True, help="Print what would run and why; change nothing.")
    @click.pass_obj
    def evaluate_command(session, names, chain, force, dry_run):
        """Evaluate every trained range alone and the chain, beside the no-correction baseline.

        Every range and the chain are always evaluated and written (metrics.json, table.md); --stage and --chain
        choose what is printed (both tables without either)."""
        ranges = [s.name for s in session.config.stages]
        unknown = [n for n in names if n not in ranges]
        if unknown:
            raise click.UsageError(f"--stage {unknown[0]}: not a range of this config ({', '.join(ranges)})")
        outputs = session.run(["evaluate"], force=force, dry_run=dry_run)
        if outputs:
            metrics = json.loads((outputs["evaluate"] / "metrics.json").read_text())
            everything = not names and not chain
            click.echo(render_tables(metrics, None if everything else list(names), everything or chain), nl=False)
            click.echo(f"evaluate: {outputs['evaluate'] / 'metrics.json'}")
