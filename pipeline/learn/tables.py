"""Paper-shaped Markdown tables of evaluation metrics (``metrics.json`` of the evaluate stage).

A row is mean absolute x, y, z in cm, their mean, roll, pitch, yaw in degrees and their mean, as the paper prints
them; ``—`` where a figure is undefined.
"""

from __future__ import annotations

from pipeline.learn.evaluation import AXES_R, AXES_T

HEADER = ("| | x (cm) | y (cm) | z (cm) | mean (cm) | roll (°) | pitch (°) | yaw (°) | mean (°) |\n"
          "|---|---|---|---|---|---|---|---|---|")


COLUMNS = ("x", "y", "z", "mean_cm", "roll", "pitch", "yaw", "mean_deg")  # a row's columns, in the paper's order


def column_values(s: dict) -> dict[str, float | None]:
    """The row's columns (:data:`COLUMNS`) of one :func:`pipeline.learn.evaluation.summarise` dict."""
    t, r = s["translation_cm"], s["rotation_deg"]
    values = [t[a]["mean"] for a in AXES_T] + [s["mean_translation_cm"]]
    values += [r[a]["mean"] for a in AXES_R] + [s["mean_rotation_deg"]]
    return dict(zip(COLUMNS, values))


def table_row(label: str, s: dict) -> str:
    """One row of the paper-shaped table from a :func:`pipeline.learn.evaluation.summarise` dict."""
    cells = column_values(s).values()
    return f"| {label} | " + " | ".join("—" if c is None else f"{c:.2f}" for c in cells) + " |"


def render_tables(metrics: dict, stages: list[str] | None = None, chain: bool = True) -> str:
    """``metrics.json`` as paper-shaped Markdown: the single-stage table of ``stages`` (every range when ``None``, no
    table when empty) and, with ``chain``, the chain table."""
    names = list(metrics["single"]) if stages is None else stages
    lines = [f"# Evaluation on {metrics['frames']} test frames"]
    if names:
        lines += ["", "## Single stage (each model on its own range)", "", HEADER]
        for name in names:
            single = metrics["single"][name]
            lines += [
                table_row(f"{name} no correction", single["baseline"]),
                table_row(f"{name} model", single["model"]),
            ]
    if chain:
        lines += ["", f"## Chain from the {metrics['widest']} perturbations", "", HEADER]
        lines += [table_row("no correction" if key == "baseline" else key.replace("_", " ", 1), value)
                  for key, value in metrics["chain"].items()]
    return "\n".join(lines) + "\n"
