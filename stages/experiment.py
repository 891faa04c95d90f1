"""``calibpipe experiment NAME``: a paper experiment (``interpolation``, ``scl``, ``subsample``; see
:mod:`pipeline.workflow.experiments`) run through the stage cache, its table written to ``<workdir>/experiments/NAME.md`` and its
numbers to ``NAME.json`` (``NAME-equal-samples.md`` / ``.json`` with ``--equal-samples``, which trains the SCL variants
on as many distinct samples as the SCL-off ones; see :func:`pipeline.workflow.experiments.equal_sample_overrides`). It adds no
stage of its own: every variant is the ordinary pipeline under a config with the
row's overrides, so it shares every cached stage it can.
"""

from __future__ import annotations

import json

import click

from pipeline.workflow.cache import write_json_atomic
from pipeline.config import Config, load_config
from pipeline.workflow.experiments import EXPERIMENTS, Row, equal_sample_overrides, rows_of
from pipeline.workflow.runner import Pipeline, StageSpec
from stages import build_specs
from stages.evaluate import HEADER, table_row


def specs(config: Config) -> list[StageSpec]:
    return []


def _tables(name: str, results: list[tuple[str, Config, dict]]) -> list[str]:
    kind = EXPERIMENTS[name][1]
    lines = [f"# Experiment {name}", ""]
    if kind == "chain":
        lines += [f"Chain from the {results[0][1].stages[0].name} perturbations, after the last range.", "", HEADER]
        lines.append(table_row("no correction", results[0][2]["chain"]["baseline"]))
        for label, config, metrics in results:
            lines.append(table_row(label, metrics["chain"][f"after_{config.stages[-1].name}"]))
        return lines
    ranges = [results[0][1].stages[0].name] if kind == "single" else [s.name for s in results[0][1].stages]
    for stage in ranges:
        lines += [f"## {stage}", "", HEADER, table_row("no correction", results[0][2]["single"][stage]["baseline"])]
        lines += [table_row(label, metrics["single"][stage]["model"]) for label, _, metrics in results]
        lines.append("")
    return lines


def register(cli: click.Group) -> None:
    @cli.command("experiment")
    @click.argument("name", type=click.Choice(sorted(EXPERIMENTS)))
    @click.option("--equal-samples", is_flag=True,
                  help="Train the SCL variants on as many samples as the SCL-off ones (epochs and LR milestones / b^2, "
                       "/ b in a pretraining phase).")
    @click.option("--dry-run", is_flag=True, help="Print what each variant would run; change nothing.")
    @click.pass_obj
    def experiment_command(session, name, equal_samples, dry_run):
        """Run a paper experiment (Table 3: interpolation, 4: scl, 5: subsample) and write its table."""
        configs = [load_config(session.config_path, (*session.overrides, *row.overrides)) for row in rows_of(name)]
        if equal_samples and not any(config.scl.enabled for config in configs):
            raise click.UsageError(f"--equal-samples: no variant of {name!r} trains with SCL")
        results, rows = [], []
        for row, config in zip(rows_of(name), configs):
            if equal_samples and config.scl.enabled:
                row = Row(f"{row.label}, equal samples", row.overrides + equal_sample_overrides(config))
                config = load_config(session.config_path, (*session.overrides, *row.overrides))
            rows.append(row)
            pipeline = Pipeline(config, session.workdir, build_specs(config))
            click.echo(f"{name}: {row.label} ({', '.join(row.overrides)})", err=True)
            outputs = pipeline.run(["evaluate"], dry_run=dry_run)
            if not dry_run:
                results.append((row.label, config, json.loads((outputs["evaluate"] / "metrics.json").read_text())))
        if dry_run:
            return
        out = session.workdir / "experiments"
        out.mkdir(parents=True, exist_ok=True)
        stem = f"{name}-equal-samples" if equal_samples else name
        table = "\n".join(_tables(name, results)).rstrip() + "\n"
        (out / f"{stem}.md").write_text(table)
        write_json_atomic(out / f"{stem}.json", {"experiment": name, "equal_samples": equal_samples, "rows": [
            {"label": label, "overrides": list(row.overrides), "metrics": metrics}
            for (label, _, metrics), row in zip(results, rows)]})
        click.echo(table, nl=False)
        click.echo(f"experiment: {out / f'{stem}.md'}")
