"""Learning commands: ``train`` (one network per range), ``evaluate`` (the paper's tables), ``experiment`` (a paper
experiment through the cache)."""

from __future__ import annotations

import json

import click

from pipeline.cli.app import Session, check_ranges, cli, stage_options
from pipeline.workflow.experiments import EXPERIMENTS


@cli.command("train")
@click.option("--stage", "names", multiple=True, metavar="NAME", help="Train this range (repeatable).")
@click.option("--all-stages", is_flag=True, help="Train every range of the config, widest first.")
@stage_options
@click.pass_obj
def train_command(session: Session, names: tuple[str, ...], all_stages: bool, force: bool, dry_run: bool) -> None:
    """Train one network per miscalibration range (LCCNet + max-pooling + SCL)."""
    from pipeline.learn.model_file import MODEL_FILE
    from stages.train import stage_name

    ranges = check_ranges(session, names)
    if not names and not all_stages:
        raise click.UsageError(f"choose --all-stages or --stage NAME (ranges: {', '.join(ranges)})")
    targets = [stage_name(n) for n in (ranges if all_stages else names)]
    outputs = session.run(targets, force=force, dry_run=dry_run)
    for target in targets:
        if target in outputs:
            click.echo(f"{target}: {outputs[target] / MODEL_FILE}")


@cli.command("evaluate")
@click.option(
    "--stage", "names", multiple=True, metavar="NAME", help="Print this range's single-stage rows (repeatable)."
)
@click.option("--chain", is_flag=True, help="Print the chain table.")
@stage_options
@click.pass_obj
def evaluate_command(session: Session, names: tuple[str, ...], chain: bool, force: bool, dry_run: bool) -> None:
    """Evaluate every trained range alone and the chain, beside the no-correction baseline.

    Every range and the chain are always evaluated and written (metrics.json, table.md); --stage and --chain
    choose what is printed (both tables without either)."""
    from pipeline.learn.tables import render_tables

    check_ranges(session, names)
    outputs = session.run(["evaluate"], force=force, dry_run=dry_run)
    if outputs:
        metrics = json.loads((outputs["evaluate"] / "metrics.json").read_text())
        everything = not names and not chain
        click.echo(render_tables(metrics, None if everything else list(names), everything or chain), nl=False)
        click.echo(f"evaluate: {outputs['evaluate'] / 'metrics.json'}")


def _experiment_help() -> str:
    """The ``experiment`` command's help, naming every experiment of the registry in its order."""
    names = ", ".join(f"{e.name} ({'' if e.table is None else f'Table {e.table}: '}{e.summary})"
                      for e in EXPERIMENTS.values())
    return ("Run an experiment through the cache, our figures beside the paper's.\n\n"
            f"NAME is the experiment: {names}. The table goes to experiments/CONFIG/NAME.md, its numbers to "
            "NAME.json.")


@cli.command("experiment", help=_experiment_help())
@click.argument("name", type=click.Choice(list(EXPERIMENTS)))
@click.option("--seeds", type=click.IntRange(min=1), default=1, show_default=True,
              help="Train every variant with this many seeds (train.seed, +1, ...); the table gives mean and spread.")
@click.option("--equal-samples", is_flag=True,
              help="Train the SCL variants on as many samples as the SCL-off ones (epochs and LR milestones / b^2, "
                   "/ b in a pretraining phase).")
@click.option("--dry-run", is_flag=True, help="Print what each variant would run; change nothing.")
@click.pass_obj
def experiment_command(session: Session, name: str, seeds: int, equal_samples: bool, dry_run: bool) -> None:
    from pipeline.workflow.experiment_runs import run_experiment
    from stages import build_specs

    table = run_experiment(name, session.config_path, session.overrides, session.workdir, equal_samples, dry_run,
                           build_specs, seeds=seeds, announce=lambda line: click.echo(line, err=True))
    if table is not None:
        click.echo(table.read_text(), nl=False)
        click.echo(f"experiment: {table}")
