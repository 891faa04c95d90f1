"""Metric regression checks for nightly CI.

A thresholds file (YAML) lists checks on JSON files written by cached stages::

    checks:
      - stage: evaluate              # a stage of the pipeline; its cached output folder is searched
        file: metrics.json           # a JSON file in that folder
        metric: chain.mean.translation_cm   # a dotted path into the JSON (list items by index)
        max: 10.0                    # fail when the value is above (and/or ``min``: below)
      - stage: evaluate
        file: metrics.json
        metric: chain.after_20cm_2deg.translation_cm.x.mean
        relative_to: chain.baseline.translation_cm.x.mean   # optional: compare value / this (same file)
        max: 0.8                     # here: fail unless x is at least 20 % below no correction

:func:`check_thresholds` returns one line per failed check; an empty list means no regression.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pipeline.config import parse_yaml
from pipeline.errors import ConfigError, InputError
from pipeline.workflow.runner import Pipeline


def load_checks(path: Path) -> list[dict]:
    try:
        data = parse_yaml(Path(path).read_text())
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read thresholds file ({exc.strerror})") from exc
    checks = (data or {}).get("checks") if isinstance(data, dict) else None
    if not isinstance(checks, list):
        raise ConfigError(f"{path}: expected a mapping with a list under 'checks'")
    for i, check in enumerate(checks):
        if (
            not isinstance(check, dict)
            or not {"stage", "file", "metric"} <= set(check)
            or not ({"min", "max"} & set(check))
        ):
            raise ConfigError(f"{path}: checks.{i}: expected stage, file, metric and min and/or max")
    return checks


def _lookup(data: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        if isinstance(data, list) and part.isdigit() and int(part) < len(data):
            data = data[int(part)]
        elif isinstance(data, dict) and part in data:
            data = data[part]
        else:
            raise KeyError(part)
    return data


def _metric(path: Path, data: Any, dotted: str) -> float:
    try:
        return float(_lookup(data, dotted))
    except KeyError as exc:
        raise InputError(f"{path}: no metric {dotted} (missing key {exc.args[0]})") from None
    except (TypeError, ValueError):
        raise InputError(f"{path}: metric {dotted} is not a number") from None


def check_thresholds(pipeline: Pipeline, checks: list[dict]) -> list[str]:
    """Failed checks as ``metric = value > max`` lines (the stages must be cached); with ``relative_to`` the value
    is the metric divided by that one (``metric / reference = ratio > max``)."""
    failures = []
    for check in checks:
        stage = check["stage"]
        if stage not in pipeline.specs:
            raise ConfigError(f"thresholds: unknown stage {stage!r}")
        if pipeline.hit(stage) is None:
            raise InputError(f"thresholds: stage {stage} has no cached output for this config; run it first")
        path = pipeline.entry_dir(stage) / check["file"]
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"{path}: cannot read metrics ({exc})") from exc
        value = _metric(path, data, check["metric"])
        name = f"{stage}/{check['file']}:{check['metric']}"
        if "relative_to" in check:
            reference = _metric(path, data, check["relative_to"])
            if not reference > 0:
                raise InputError(f"{path}: {check['relative_to']} = {reference:g}, expected > 0 to compare against")
            value /= reference
            name += f" / {check['relative_to']}"
        if "max" in check and value > check["max"]:
            failures.append(f"{name} = {value:g} > max {check['max']:g}")
        if "min" in check and value < check["min"]:
            failures.append(f"{name} = {value:g} < min {check['min']:g}")
    return failures
