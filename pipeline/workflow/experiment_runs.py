"""Running a paper experiment (:mod:`pipeline.workflow.experiments`) through the stage cache, and its table.

Every variant is the ordinary pipeline under the current config plus the row's overrides, so variants share every
cached stage they can, and an interrupted experiment resumes where it stopped.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from pipeline.config import Config, load_config
from pipeline.core.atomic_files import write_json_atomic, write_text_atomic
from pipeline.errors import ConfigError
from pipeline.learn.tables import HEADER, table_row
from pipeline.workflow.experiments import EXPERIMENTS, Row, equal_sample_overrides, rows_of
from pipeline.workflow.runner import Pipeline, StageSpec


def experiment_table(name: str, results: list[tuple[str, Config, dict]]) -> str:
    """The Markdown table of experiment ``name`` from ``(label, config, metrics.json)`` per variant."""
    kind = EXPERIMENTS[name][1]
    lines = [f"# Experiment {name}", ""]
    if kind == "chain":
        lines += [f"Chain from the {results[0][1].stages[0].name} perturbations, after the last range.", "", HEADER]
        lines.append(table_row("no correction", results[0][2]["chain"]["baseline"]))
        for label, config, metrics in results:
            lines.append(table_row(label, metrics["chain"][f"after_{config.stages[-1].name}"]))
    else:
        ranges = [results[0][1].stages[0].name] if kind == "single" else [s.name for s in results[0][1].stages]
        for stage in ranges:
            lines += [f"## {stage}", "", HEADER, table_row("no correction", results[0][2]["single"][stage]["baseline"])]
            lines += [table_row(label, metrics["single"][stage]["model"]) for label, _, metrics in results]
            lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def run_experiment(name: str, config_path: Path | None, overrides: tuple[str, ...], workdir: Path, equal_samples: bool,
                   dry_run: bool, build_specs: Callable[[Config], list[StageSpec]],
                   announce: Callable[[str], None] = print) -> Path | None:
    """Run every variant of experiment ``name`` through the cache under ``workdir`` and write its table to
    ``<workdir>/experiments/NAME.md`` and its numbers to ``NAME.json`` (``NAME-equal-samples.*`` with
    ``equal_samples``); returns the table's path (``None`` for a dry run). ``build_specs`` gives a config's stages;
    ``announce`` is told each variant before it runs."""
    configs = [load_config(config_path, (*overrides, *row.overrides)) for row in rows_of(name)]
    if equal_samples and not any(config.scl.enabled for config in configs):
        raise ConfigError(f"--equal-samples: no variant of {name!r} trains with SCL")
    results, rows = [], []
    for row, config in zip(rows_of(name), configs):
        if equal_samples and config.scl.enabled:
            row = Row(f"{row.label}, equal samples", row.overrides + equal_sample_overrides(config))
            config = load_config(config_path, (*overrides, *row.overrides))
        rows.append(row)
        pipeline = Pipeline(config, workdir, build_specs(config))
        announce(f"{name}: {row.label} ({', '.join(row.overrides)})")
        outputs = pipeline.run(["evaluate"], dry_run=dry_run)
        if not dry_run:
            results.append((row.label, config, json.loads((outputs["evaluate"] / "metrics.json").read_text())))
    if dry_run:
        return None
    out = workdir / "experiments"
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{name}-equal-samples" if equal_samples else name
    write_text_atomic(out / f"{stem}.md", experiment_table(name, results))
    write_json_atomic(out / f"{stem}.json", {"experiment": name, "equal_samples": equal_samples, "rows": [
        {"label": label, "overrides": list(row.overrides), "metrics": metrics}
        for (label, _, metrics), row in zip(results, rows)]})
    return out / f"{stem}.md"
