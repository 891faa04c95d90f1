"""Running a paper experiment (:mod:`pipeline.workflow.experiments`) through the stage cache, over seeds.

Every variant is the ordinary pipeline under the current config plus the row's overrides (and, with ``seeds`` > 1,
``train.seed`` = the config's seed + 0, 1, ...), so variants share every cached stage they can, and an interrupted
experiment resumes where it stopped. Each run is the experiment's stage, and its figures are read from that stage's
metrics file (``Experiment.stage``, ``Experiment.metrics``). A ``widest``-scope experiment (Table 3) trains the config's
widest range alone.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from pipeline.config import Config, load_config
from pipeline.config.files import preset_dir
from pipeline.core.atomic_files import write_json_atomic, write_text_atomic
from pipeline.errors import ConfigError
from pipeline.workflow.cache import read_manifest
from pipeline.workflow.experiment_tables import Variant, comparisons, render_experiment, section_figures, sections_of
from pipeline.workflow.experiments import EXPERIMENTS, equal_sample_overrides
from pipeline.workflow.paper_figures import paper_of
from pipeline.workflow.runner import Pipeline, StageSpec

__all__ = ["run_experiment"]


def _config(config_path: Path | None, overrides: tuple[str, ...], scope: str) -> Config:
    config = load_config(config_path, overrides)
    return replace(config, stages=config.stages[:1]) if scope == "widest" else config


def results_folder(workdir: Path, config_path: Path | None, overrides: tuple[str, ...]) -> Path:
    """``<workdir>/experiments/<config>`` (``default`` without a config file; a file that is not the built-in preset of
    its name adds ``@`` and 8 hex digits of its resolved path's digest; ``--set`` overrides add ``+`` and 8 hex digits
    of theirs), so two configs sharing a work directory keep their tables apart."""
    label = "default"
    if config_path is not None:
        path = Path(config_path).resolve()
        label = path.stem
        presets = preset_dir()
        if presets is None or path != (presets / path.name).resolve():
            label += "@" + hashlib.sha256(str(path).encode()).hexdigest()[:8]
    if overrides:
        label += "+" + hashlib.sha256("\n".join(overrides).encode()).hexdigest()[:8]
    return workdir / "experiments" / label


def training_seconds(outputs: dict[str, Path]) -> float:
    """Seconds the train stages among ``outputs`` took when they were computed (their manifests' ``duration_s``)."""
    manifests = [read_manifest(entry) for name, entry in outputs.items() if name.startswith("train.")]
    return float(sum(m["duration_s"] for m in manifests if m is not None))


def run_experiment(name: str, config_path: Path | None, overrides: tuple[str, ...], workdir: Path, equal_samples: bool,
                   dry_run: bool, build_specs: Callable[[Config], list[StageSpec]], seeds: int = 1,
                   announce: Callable[[str], None] = print) -> Path | None:
    """Run every variant of experiment ``name``, each with ``seeds`` seeds, through the cache under ``workdir`` and
    write its table to ``NAME.md`` and its numbers to ``NAME.json`` (``NAME-equal-samples.*`` with ``equal_samples``)
    in :func:`results_folder`; returns the table's path (``None`` for a dry run). ``build_specs`` gives a config's
    stages; ``announce`` is told each run before it starts."""
    if seeds < 1:
        raise ConfigError(f"--seeds: expected at least 1, got {seeds}")
    experiment = EXPERIMENTS[name]
    base_seed = load_config(config_path, overrides).train.seed
    configs = [load_config(config_path, (*overrides, *row.overrides)) for row in experiment.rows]
    if equal_samples and not any(config.scl.enabled for config in configs):
        raise ConfigError(f"--equal-samples: no variant of {name!r} trains with SCL")
    variants: list[Variant] = []
    for row, config in zip(experiment.rows, configs):
        variant = Variant(row, row.label, row.overrides, [base_seed + k for k in range(seeds)], [], [])
        if equal_samples and config.scl.enabled:
            variant.label = f"{row.label}, equal samples"
            variant.overrides = row.overrides + equal_sample_overrides(config)
        for seed in variant.seeds:
            seed_overrides = (f"train.seed={seed}",) if seeds > 1 else ()
            run_config = _config(config_path, (*overrides, *variant.overrides, *seed_overrides), experiment.scope)
            announce(f"{name}: {variant.label}" + (f", seed {seed}" if seeds > 1 else "")
                     + f" ({', '.join(variant.overrides)})")
            outputs = Pipeline(run_config, workdir, build_specs(run_config)).run([experiment.stage], dry_run=dry_run)
            if not dry_run:
                variant.metrics.append(json.loads((outputs[experiment.stage] / experiment.metrics).read_text()))
                variant.training_s.append(training_seconds(outputs))
        variants.append(variant)
    if dry_run:
        return None
    first = _config(config_path, (*overrides, *variants[0].overrides), experiment.scope)
    out = results_folder(workdir, config_path, overrides)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{name}-equal-samples" if equal_samples else name
    write_text_atomic(out / f"{stem}.md", render_experiment(experiment, first, variants, equal_samples))
    write_json_atomic(out / f"{stem}.json", {"config": None if config_path is None else str(config_path),
                                             "overrides": list(overrides),
                                             **_record(name, first, variants, equal_samples, seeds)})
    return out / f"{stem}.md"


def _record(name: str, config: Config, variants: list[Variant], equal_samples: bool, seeds: int) -> dict:
    experiment = EXPERIMENTS[name]
    paper = paper_of(experiment)
    figures = {s.title: section_figures(variants, s) for s in sections_of(experiment, config)}

    def plain(aggregated: dict) -> dict:
        return {c: None if f is None else {"mean": f[0], "spread": f[1]} for c, f in aggregated.items()}

    return {
        "experiment": name, "table": experiment.table, "equal_samples": equal_samples, "seeds": variants[0].seeds,
        "rows": [{"label": v.label, "overrides": list(v.overrides), "paper_row": v.row.paper_row, "rate": v.row.rate,
                  "runs": [{"seed": seed, "training_s": round(t, 1), "metrics": m}
                           for seed, t, m in zip(v.seeds, v.training_s, v.metrics)],
                  "figures": {title: plain(section[v.row.label]) for title, section in figures.items()}}
                 for v in variants],
        "differences": {title: comparisons(experiment, section, seeds) for title, section in figures.items()},
        "paper": [] if paper is None else [{"row": r.row, "range": r.range, "rate": r.rate, **r.figures}
                                           for r in paper.rows],
    }
