"""An experiment's table over seeds, beside the paper's figures (ours alone where the paper has no table of it), and
the differences it can call.

Figures are mean absolute errors, translation in cm (x, y, z and their mean) and rotation in degrees (roll, pitch,
yaw and their mean), as the paper prints them. A variant trained with several seeds gets, per column, the mean over
seeds and the *spread*, the largest minus the smallest seed's figure. A difference between two variants is called
(``lower`` / ``higher``) only when their means differ by more than the larger of their two spreads; otherwise it is
``within the spread``; with one seed there is no spread and nothing is called.

A *section* is what one block of the table scores: one range's single-stage model (each range of ``scl``, the widest
of ``interpolation``) or the chain after its last range (``channels``, ``chain``, ``subsample``). Its figures are read
from the experiment's metrics file, laid out as the evaluate stage's ``metrics.json``.
"""

from __future__ import annotations

from dataclasses import dataclass

from pipeline.config import Config
from pipeline.learn.tables import COLUMNS, HEADER, column_values
from pipeline.workflow.experiments import Experiment, Row
from pipeline.workflow.paper_figures import PaperRow, paper_of

__all__ = ["Section", "Variant", "aggregate", "comparisons", "differences", "render_experiment",
           "section_figures", "sections_of"]

LIDARS = {"vel": "the 32-beam Velodyne", "os1": "the 64-beam Ouster"}
COLUMN_NAMES = dict(zip(COLUMNS, ("x", "y", "z", "mean (cm)", "roll", "pitch", "yaw", "mean (°)")))


@dataclass(frozen=True)
class Section:
    title: str  # the block's heading
    range_: tuple[float, float] | None  # (cm, deg) of a single-stage section, None for the chain
    path: tuple[str, ...]  # where its model summary is in the experiment's metrics
    baseline: tuple[str, ...]  # where its no-correction summary is


@dataclass
class Variant:
    row: Row  # the experiment's row (its label names the variant in comparisons)
    label: str  # the label printed (the row's, or with ", equal samples")
    overrides: tuple[str, ...]  # the row's overrides as run (with --equal-samples' epochs)
    seeds: list[int]  # train.seed of each run
    metrics: list[dict]  # the experiment's metrics of each run, in the order of seeds
    training_s: list[float]  # seconds of training (the sum over its ranges) of each run


def sections_of(experiment: Experiment, config: Config) -> list[Section]:
    """The blocks of ``experiment``'s table under ``config`` (whose ranges are the ones trained)."""
    if experiment.scope == "chain":
        first, last = config.stages[0].name, config.stages[-1].name
        return [Section(f"Chain from the {first} perturbations, after {last}", None, ("chain", f"after_{last}"),
                        ("chain", "baseline"))]
    stages = config.stages[:1] if experiment.scope == "widest" else config.stages
    return [Section(f"{s.name}, single stage", (round(s.max_translation_m * 100, 6), s.max_rotation_deg),
                    ("single", s.name, "model"), ("single", s.name, "baseline")) for s in stages]


def _at(metrics: dict, path: tuple[str, ...]) -> dict:
    for key in path:
        metrics = metrics[key]
    return metrics


def aggregate(summaries: list[dict]) -> dict[str, tuple[float, float] | None]:
    """Per column, ``(mean, spread)`` over the seeds' summaries (spread: largest minus smallest); ``None`` where a
    seed has no figure."""
    rows = [column_values(s) for s in summaries]
    out: dict[str, tuple[float, float] | None] = {}
    for column in COLUMNS:
        values = [row[column] for row in rows]
        out[column] = None if not values or None in values else (sum(values) / len(values), max(values) - min(values))
    return out


def differences(a: dict[str, tuple[float, float] | None], b: dict[str, tuple[float, float] | None],
                seeds: int) -> dict[str, str]:
    """Per column, ``lower``, ``higher`` (``a`` against ``b``) or ``within the spread``; empty with fewer than two
    seeds or where a figure is missing."""
    if seeds < 2:
        return {}
    out = {}
    for column in COLUMNS:
        if a[column] is None or b[column] is None:
            continue
        (mean_a, spread_a), (mean_b, spread_b) = a[column], b[column]
        if abs(mean_a - mean_b) <= max(spread_a, spread_b):
            out[column] = "within the spread"
        else:
            out[column] = "lower" if mean_a < mean_b else "higher"
    return out


def _cell(value: tuple[float, float] | None, seeds: int) -> str:
    if value is None:
        return "—"
    mean, spread = value
    return f"{mean:.2f} ± {spread:.2f}" if seeds > 1 else f"{mean:.2f}"


def _paper_line(label: str, row: PaperRow) -> str:
    return f"| {label} | " + " | ".join(f"{row.figures[c]:.2f}" if c in row.figures else "—" for c in COLUMNS) + " |"


def _paper_rows(experiment: Experiment, section: Section) -> list[tuple[str, PaperRow]]:
    paper = paper_of(experiment)
    if paper is None:
        return []
    if section.range_ is None:
        return [(f"paper: {row.row}" + (f", rate {row.rate}" if row.rate else ""), row) for row in paper.rows]
    here = [row for row in paper.rows if row.range == section.range_]
    if here or experiment.scope != "widest":
        return [(f"paper: {row.row}", row) for row in here]
    # the paper's Table 3 is at its widest range only: print it beside ours, saying at which range
    return [(f"paper: {row.row} ({row.range[0]:g} cm / {row.range[1]:g}°)", row) for row in paper.rows]


def dataset_line(config: Config, frames: str) -> str:
    """Which data our rows are on, in words (``frames``: how many test frames, as :func:`frames_text` says it)."""
    lidar = LIDARS[config.dataset.lidar]
    size = f"network input {config.precompute.input_height}x{config.precompute.input_width}"
    if config.dataset.root is None:
        s = config.synth
        return (f"Ours: calibpipe's synthetic RELLIS-3D world ({s.sequences} sequences of {s.frames} frames at "
                f"{s.width}x{s.height}, synth.seed {s.seed}), {lidar} unless the row says otherwise, {size}, "
                f"{frames}.")
    return (f"Ours: {config.dataset.kind} at {config.dataset.root}, {lidar} unless the row says otherwise, {size}, "
            f"{frames}.")


def section_figures(variants: list[Variant], section: Section) -> dict[str, dict]:
    """Per variant (by its row's label), :func:`aggregate` of its seeds' figures in ``section``."""
    return {v.row.label: aggregate([_at(metrics, section.path) for metrics in v.metrics]) for v in variants}


def comparisons(experiment: Experiment, figures: dict[str, dict], seeds: int) -> dict[str, dict[str, str]]:
    """:func:`differences` of each of ``experiment``'s comparisons whose two rows are in ``figures``, by
    ``"A against B"``."""
    return {f"{a} against {b}": differences(figures[a], figures[b], seeds)
            for a, b in experiment.comparisons if a in figures and b in figures}


def frames_text(variants: list[Variant]) -> str:
    """``"90 test frames"``, and the rows scored on another number (a row of another LiDAR keeps other frames)."""
    counts = [(v.label, v.metrics[0]["frames"]) for v in variants]
    others = [f"{label}: {n}" for label, n in counts[1:] if n != counts[0][1]]
    return f"{counts[0][1]} test frames" + (f" ({'; '.join(others)})" if others else "")


def _baseline_lines(variants: list[Variant], section: Section) -> list[str]:
    """The no-correction row, one per variant where the variants' test frames give different ones."""
    cells = [(v.label, " | ".join(_cell(value, 1) for value in
                                  (aggregate([_at(v.metrics[0], section.baseline)])[c] for c in COLUMNS)))
             for v in variants]
    if len({text for _, text in cells}) == 1:
        return [f"| no correction | {cells[0][1]} |"]
    return [f"| no correction ({label}) | {text} |" for label, text in cells]


def render_experiment(experiment: Experiment, config: Config, variants: list[Variant], equal_samples: bool) -> str:
    """The Markdown table of ``experiment`` from its ``variants`` (in row order; ``config`` is the first row's)."""
    paper = paper_of(experiment)
    seeds = len(variants[0].seeds)
    spread = ("Figures: mean ± spread (largest minus smallest) over " if seeds > 1 else "One run each, ") + \
        f"train.seed {', '.join(map(str, variants[0].seeds))}"
    heading = (f"`experiment {experiment.name}`: {experiment.summary} (the paper has no table of it)" if paper is None
               else f"Table {experiment.table} of the paper: {paper.title} (`experiment {experiment.name}`)")
    lines = [f"# {heading}", "", dataset_line(config, frames_text(variants)) + f" {spread}."
             + (" SCL at equal samples." if equal_samples else "")]
    if paper is not None:
        lines.append(f"Paper: RELLIS-3D, {paper.setup}.")
    lines.append("")
    for section in sections_of(experiment, config):
        lines += [f"## {section.title}", "", HEADER]
        lines += _baseline_lines(variants, section)
        figures = section_figures(variants, section)
        lines += [f"| {v.label} | " + " | ".join(_cell(figures[v.row.label][c], seeds) for c in COLUMNS) + " |"
                  for v in variants]
        lines += [_paper_line(label, row) for label, row in _paper_rows(experiment, section)]
        lines += ["", *_difference_lines(experiment, figures, seeds), ""]
    walls = [f"{v.label}: {sum(v.training_s) / 60:.1f}" for v in variants]
    lines.append("Training minutes per variant, all seeds together (the sum over its ranges; a range two variants "
                 "share counts in each): " + "; ".join(walls) + ".")
    return "\n".join(lines).rstrip() + "\n"


def _difference_lines(experiment: Experiment, figures: dict, seeds: int) -> list[str]:
    if seeds < 2:
        return ["One seed: no spread, so no difference is called (`--seeds 3` gives one)."]
    lines = ["Differences (called only where the means differ by more than the larger spread):"]
    for pair, verdicts in comparisons(experiment, figures, seeds).items():
        parts = []
        for verdict in ("lower", "higher", "within the spread"):
            names = [COLUMN_NAMES[c] for c, v in verdicts.items() if v == verdict]
            if names:
                parts.append(f"{verdict} on {', '.join(names)}")
        lines.append(f"- {pair}: " + "; ".join(parts) + ".")
    return lines
