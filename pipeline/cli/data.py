"""Data commands: ``synth`` (the synthetic world), ``ingest`` (dataset -> Zarr store), ``precompute`` (network
inputs)."""

from __future__ import annotations

from pathlib import Path

import click

from pipeline.cli.app import Session, cli, stage_options
from pipeline.config import SynthConfig, field_choices


@cli.command("synth")
@click.option("--out", type=click.Path(file_okay=False, path_type=Path), help="Write here instead of the stage cache.")
@click.option("--seed", type=click.IntRange(min=0), help="RNG seed (synth.seed).")
@click.option("--sequences", type=click.IntRange(min=1), help="Number of sequences (synth.sequences).")
@click.option("--frames", type=click.IntRange(min=1), help="Camera frames per sequence (synth.frames).")
@click.option("--drives", type=click.IntRange(min=0), help="Number of MCAP drives (synth.drives).")
@click.option("--lidar", type=click.Choice(field_choices(SynthConfig, "lidar")), help="Which LiDAR(s) (synth.lidar).")
@click.option("--width", type=click.IntRange(min=16), help="Image width in pixels (synth.width).")
@click.option("--height", type=click.IntRange(min=16), help="Image height in pixels (synth.height).")
@click.option("--jobs", type=click.IntRange(min=1), show_default="CPUs, at most 4",
              help="Rendering processes (with --out; the output does not depend on it).")
@stage_options
@click.pass_obj
def synth_command(session: Session, out: Path | None, jobs: int | None, force: bool, dry_run: bool, **fields) -> None:
    """Render the synthetic world: a RELLIS-3D-layout dataset and ROS 2 MCAP drives with known ground truth."""
    session.overrides += tuple(f"synth.{name}={value}" for name, value in fields.items() if value is not None)
    if out is not None:
        from pipeline.synth.dataset import default_jobs, write_world_to_folder

        summary = write_world_to_folder(out, session.config.synth, jobs or default_jobs())
        click.echo(f"synth: wrote {summary['frames']} frames in {summary['sequences']} sequences and "
                   f"{summary['drives']} drives to {out}")
        return
    outputs = session.run(["synth"], force=force, dry_run=dry_run)
    if outputs:
        click.echo(f"synth: {outputs['synth']}")


@cli.command("ingest")
@click.option(
    "--root", type=click.Path(file_okay=False), help="Dataset root (dataset.root); default: the synthetic world."
)
@stage_options
@click.pass_obj
def ingest_command(session: Session, root: str | None, force: bool, dry_run: bool) -> None:
    """Ingest a dataset (dataset.kind: RELLIS-3D, KITTI odometry, or a folder of logged MCAP drives) into a chunked
    Zarr store."""
    from stages.ingest import STORE

    if root is not None:
        session.overrides += (f"dataset.root={Path(root).resolve()}",)
    outputs = session.run(["ingest"], force=force, dry_run=dry_run)
    if outputs:
        click.echo(f"ingest: {outputs['ingest'] / STORE}")


@cli.command("precompute")
@stage_options
@click.pass_obj
def precompute_command(session: Session, force: bool, dry_run: bool) -> None:
    """Precompute network inputs, subsamples and the fixed evaluation perturbations."""
    from stages.precompute import INPUTS

    outputs = session.run(["precompute"], force=force, dry_run=dry_run)
    if outputs:
        click.echo(f"precompute: {outputs['precompute'] / INPUTS}")
