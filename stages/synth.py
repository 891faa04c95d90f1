"""Stage ``synth``: the synthetic world, written as a RELLIS-3D tree plus ROS 2 MCAP drives.

Reads the config section ``synth`` only. Output (``<workdir>/synth/<key>/`` or ``calibpipe synth --out DIR``)::

    Rellis-3D/<seq>/...            the RELLIS-3D layout and formats (see pipeline/synth/dataset.py)
    Rellis-3D/pt_{train,val,test}.lst
    drives/drive_NN.mcap           ROS 2 drives with an initial-guess extrinsic on /tf_static
    drives/drive_NN.truth.json     the true T_cam_lidar and the miscalibration applied to the initial guess
    truth.json                     the generator's ground truth per sequence (T_cam_lidar for both LiDARs)
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import click

from pipeline.config import Config, SynthConfig, to_plain
from pipeline.errors import InputError
from pipeline.workflow.runner import StageRun, StageSpec
from pipeline.synth.dataset import write_world

VERSION = 1
DATASET_DIR = "Rellis-3D"  # the synthetic RELLIS-3D root inside the stage output


def default_jobs() -> int:
    """Worker processes for rendering: the CPU count, at most 4 (the output does not depend on it)."""
    return max(1, min(4, os.cpu_count() or 1))


def _run(run: StageRun) -> dict:
    return write_world(run.out_dir, run.config.synth, jobs=default_jobs())


def specs(config: Config) -> list[StageSpec]:
    return [
        StageSpec(
            name="synth",
            folder="synth",
            version=VERSION,
            config={"synth": to_plain(config.synth)},
            run=_run,
            description="render the synthetic world: a RELLIS-3D tree and MCAP drives",
        )
    ]


def write_to_folder(out: Path, synth: SynthConfig, jobs: int) -> dict:
    """``calibpipe synth --out DIR``: write outside the cache, through a sibling that is renamed when done."""
    out = out.resolve()
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"--out {out}: exists and is not an empty folder; choose a new or empty folder")
    partial = out.with_name(f".{out.name}.partial-{os.getpid()}")
    try:
        partial.mkdir(parents=True)
    except OSError as exc:
        raise InputError(f"--out {out}: cannot write there ({exc.strerror})") from None
    try:
        summary = write_world(partial, synth, jobs=jobs)
        if out.exists():
            out.rmdir()
        os.rename(partial, out)
    finally:
        shutil.rmtree(partial, ignore_errors=True)
    return summary


def register(cli: click.Group) -> None:
    @cli.command("synth")
    @click.option("--out", type=click.Path(file_okay=False, path_type=Path), help="Write here instead of the stage cache.")
    @click.option("--seed", type=click.IntRange(min=0), help="RNG seed (synth.seed).")
    @click.option("--sequences", type=click.IntRange(min=1), help="Number of sequences (synth.sequences).")
    @click.option("--frames", type=click.IntRange(min=1), help="Camera frames per sequence (synth.frames).")
    @click.option("--drives", type=click.IntRange(min=0), help="Number of MCAP drives (synth.drives).")
    @click.option("--lidar", type=click.Choice(["os1", "vel", "both"]), help="Which LiDAR(s) (synth.lidar).")
    @click.option("--width", type=click.IntRange(min=16), help="Image width in pixels (synth.width).")
    @click.option("--height", type=click.IntRange(min=16), help="Image height in pixels (synth.height).")
    @click.option("--jobs", type=click.IntRange(min=1), default=default_jobs, show_default="CPUs, at most 4",
                  help="Rendering processes (with --out; the output does not depend on it).")
    @click.option("--force", is_flag=True, help="Recompute the cached stage.")
    @click.option("--dry-run", is_flag=True, help="Print what would run and why; change nothing.")
    @click.pass_obj
    def synth_command(session, out, jobs, force, dry_run, **fields):
        """Render the synthetic world: a RELLIS-3D-layout dataset and ROS 2 MCAP drives with known ground truth."""
        session.overrides += tuple(f"synth.{name}={value}" for name, value in fields.items() if value is not None)
        if out is not None:
            summary = write_to_folder(out, session.config.synth, jobs)
            click.echo(f"synth: wrote {summary['frames']} frames in {summary['sequences']} sequences and "
                       f"{summary['drives']} drives to {out}")
            return
        outputs = session.run(["synth"], force=force, dry_run=dry_run)
        if outputs:
            click.echo(f"synth: {outputs['synth']}")
