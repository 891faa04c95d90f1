"""``calibpipe demo``: every stage of the config end to end, then where each output is and what it found."""

from __future__ import annotations

import click

from pipeline.cli.app import Session, cli, stage_options


@cli.command()
@stage_options
@click.pass_obj
def demo(session: Session, force: bool, dry_run: bool) -> None:
    """Run the whole pipeline end to end (use with --config tiny for the CPU demo)."""
    pipeline = session.pipeline()
    targets = list(pipeline.specs)
    if not targets:
        click.echo("no stages are defined yet")
        return
    outputs = pipeline.run(targets, force=targets if force else (), dry_run=dry_run)
    for name, path in outputs.items():
        click.echo(f"{name}: {path}")
    if "evaluate" in outputs:
        click.echo("")
        click.echo((outputs["evaluate"] / "table.md").read_text(), nl=False)
    if "calibrate" in outputs:
        reports = outputs["calibrate"] / "reports"
        click.echo("")
        for report in sorted(reports.glob("*/report.json")):
            overlays = ", ".join(p.name for p in sorted(report.parent.glob("*.png")))
            click.echo(f"report: {report} (overlays beside it: {overlays})")
        click.echo(f"summary: {reports / 'summary.json'} (the batch at a glance: {reports / 'summary.html'}); "
                   "errors against the synthetic truth: "
                   f"{outputs['calibrate'] / 'truth.json'}")
