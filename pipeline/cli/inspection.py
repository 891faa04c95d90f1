"""Commands that look at the pipeline without running it: ``status``, ``config show``, ``check-regression``."""

from __future__ import annotations

from pathlib import Path

import click

from pipeline.cli.app import Session, cli
from pipeline.errors import StageError


@cli.command()
@click.option("--keys", is_flag=True, help="Print each stage's cache key instead (e.g. for a CI cache key).")
@click.pass_obj
def status(session: Session, keys: bool) -> None:
    """One line per stage: cached, missing, or stale (and which config keys changed)."""
    pipeline = session.pipeline()
    if keys:
        for name in pipeline.specs:
            click.echo(f"{name} {pipeline.key(name)}")
        return
    rows = pipeline.status()
    if not rows:
        click.echo("no stages are defined yet")
    width = max((len(name) for name, _, _ in rows), default=0)
    for name, state, where in rows:
        click.echo(f"{name:<{width}}  {state}" + (f"  {where}" if where else ""))


@cli.command("check-regression")
@click.argument("thresholds", type=click.Path(dir_okay=False))
@click.pass_obj
def check_regression(session: Session, thresholds: str) -> None:
    """Fail (exit 1) when cached metrics cross the limits in THRESHOLDS (see workflows/regression.yaml)."""
    from pipeline.workflow.regression import check_thresholds, load_checks

    checks = load_checks(Path(thresholds))
    failures = check_thresholds(session.pipeline(), checks)
    for line in failures:
        click.echo(f"regression: {line}", err=True)
    if failures:
        raise StageError(f"{len(failures)} of {len(checks)} metric checks failed")
    click.echo(f"{len(checks)} metric checks passed")


@cli.group("config")
def config_group() -> None:
    """Inspect the configuration."""


@config_group.command("show")
@click.option("--doc", is_flag=True,
              help="Each value with its help and where it came from (default, base, file, --set).")
@click.pass_obj
def config_show(session: Session, doc: bool) -> None:
    """Print the resolved config (file, its bases, --set overrides, defaults) as YAML."""
    from pipeline.config import dump_yaml, render_doc

    click.echo(render_doc(*session.resolved()) if doc else dump_yaml(session.config), nl=False)
