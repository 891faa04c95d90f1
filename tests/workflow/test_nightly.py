"""The nightly workflow definition: scheduled and on demand, cached by stage keys, tests + pipeline + checks."""

from __future__ import annotations

from pathlib import Path

import yaml

WORKFLOW = Path(__file__).resolve().parents[2] / "workflows" / "nightly.yml"


def test_nightly_workflow_runs_the_pipeline_through_the_stage_cache() -> None:
    workflow = yaml.safe_load(WORKFLOW.read_text())
    triggers = workflow[True]  # YAML 1.1 reads the key `on` as true
    assert "schedule" in triggers and "workflow_dispatch" in triggers
    steps = workflow["jobs"]["pipeline"]["steps"]
    runs = "\n".join(step.get("run", "") for step in steps)
    for command in ("status --keys", "make test", "make demo", "check-regression workflows/regression.yaml"):
        assert command in runs
    cache = next(step for step in steps if step.get("uses", "").startswith("actions/cache"))
    assert "hashFiles('stage-keys.txt')" in cache["with"]["key"]
    assert any(step.get("uses", "").startswith("actions/upload-artifact") for step in steps)
    order = [i for i, step in enumerate(steps) if "run" in step]
    keys_step = next(i for i in order if "status --keys" in steps[i]["run"])
    cache_step = steps.index(cache)
    demo_step = next(i for i in order if "make demo" in steps[i]["run"])
    assert keys_step < cache_step < demo_step
