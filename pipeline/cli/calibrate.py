"""``calibpipe calibrate DRIVE...``: batch-calibrate logged MCAP drives with the trained chain into reports.

``calibrate drive.mcap --out report.json`` writes one report and its overlays beside it; ``calibrate a.mcap b.mcap
DIR 'logs/*.mcap' --out-dir OUT`` writes ``OUT/<drive>/report.json`` per drive and ``OUT/summary.json``
(:mod:`pipeline.calibrate.batch`). Models: the train stages of the current config (they must be trained; nothing is
trained implicitly), or ``--models DIR``; ``--no-chain`` runs none and refines the initial guess on the drive alone.
Outputs that would overwrite the drive or each other (``--out`` on the drive, ``--write-tf`` on the report, an overlay,
the drive or a folder) are refused before any work, with exit 2.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from pathlib import Path

import click

from pipeline.cli.app import Session, cli
from pipeline.config import CalibrateConfig, field_choices

log = logging.getLogger("calibpipe")


def _print_report(report: dict, path: Path) -> None:
    c, u, q = report["correction"], report["uncertainty"], report["quality"]
    t, r = c["translation_cm"], c["rotation_deg"]
    click.echo(f"{report['drive']['path']}: {report['frames']['used']} frames, inliers {u['inlier_fraction']:.0%}, "
               f"correction x {t[0]:+.2f} y {t[1]:+.2f} z {t[2]:+.2f} cm, roll {r[0]:+.2f} pitch {r[1]:+.2f} "
               f"yaw {r[2]:+.2f} deg, {'accepted' if q['accepted'] else 'initial guess kept'}")
    for warning in report["warnings"]:
        click.echo(f"warning: {warning}", err=True)
    click.echo(f"report: {path}")


def _print_summary(summary: dict, out_dir: Path) -> None:
    for row in summary["results"]:
        if row["status"] == "ok":
            click.echo(f"{row['drive']}: {'accepted' if row['accepted'] else 'initial guess kept'} -> "
                       f"{out_dir / row['report']}")
        else:
            click.echo(f"error: {row['error']}", err=True)
    for trace in summary["tracebacks"] if log.isEnabledFor(logging.DEBUG) else ():
        click.echo(trace, err=True)
    click.echo(f"summary: {out_dir / 'summary.json'} ({summary['succeeded']} of {summary['drives']} drives calibrated)")


def _refuse_overwrites(drives: list[Path], out: Path | None, out_dir: Path | None, write_tf: str | None) -> None:
    """Refuse, before any work, outputs that would overwrite the drive or each other (exit 2): ``--out`` on the drive,
    and a ``--write-tf`` over the report, its overlays, the drive or a folder (:mod:`pipeline.calibrate.tf_result`)."""
    from pipeline.calibrate.batch import report_paths
    from pipeline.calibrate.tf_result import check_tf_name, check_tf_path

    if out is not None:
        if out.absolute().parent.resolve() / out.name == drives[0].absolute().parent.resolve() / drives[0].name:
            raise click.UsageError(f"--out {out}: is the drive being calibrated (expected a report file to write)")
        if write_tf is not None:
            check_tf_path(Path(write_tf), out, drives[0])
    elif write_tf is not None:
        check_tf_name(write_tf, report_paths(drives, out_dir))


@cli.command("calibrate")
@click.argument("drives", nargs=-1, required=True, metavar="DRIVE...")
@click.option("--out", type=click.Path(dir_okay=False, path_type=Path), help="Report file of a single drive.")
@click.option("--out-dir", type=click.Path(file_okay=False, path_type=Path),
              help="Folder for one report per drive and summary.json (several drives).")
@click.option(
    "--models", type=click.Path(path_type=Path), help="Folder of model.pt files instead of this config's train stages."
)
@click.option(
    "--initial",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Initial T_cam_lidar (YAML/JSON) instead of /tf_static.",
)
@click.option(
    "--intrinsics",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Camera intrinsics (YAML/JSON) instead of CameraInfo.",
)
@click.option("--lidar-topic", help="PointCloud2 topic, when the drive has several.")
@click.option("--image-topic", help="Image or CompressedImage topic, when the drive has several.")
@click.option("--camera-info-topic", help="CameraInfo topic, when the drive has several.")
@click.option("--jobs", type=click.IntRange(min=1), help="Drives calibrated in parallel (calibrate.jobs).")
@click.option("--backend", type=click.Choice(field_choices(CalibrateConfig, "backend")),
              help="Where the drives run (calibrate.backend): loky processes here, threads, a dask or a Ray cluster.")
@click.option("--scheduler", metavar="ADDRESS",
              help="Cluster address (calibrate.scheduler): a dask scheduler tcp://host:8786 (the default backend with "
                   "it), or with --backend ray ray://host:10001; none: a local cluster.")
@click.option(
    "--start-stage",
    metavar="NAME",
    help="Start the chain at this range's model (calibrate.start_stage), for an initial guess known to be closer.",
)
@click.option("--write-tf", metavar="FILE",
              help="Also write the corrected tf edge as an MCAP /tf_static (one per drive in a batch, in its folder) "
                   "to open after the drive in Foxglove.")
@click.option("--tf-initial", is_flag=True,
              help="With --write-tf: the initial guess too, under the child frame <camera frame>_initial.")
@click.option("--no-chain", is_flag=True,
              help="No trained models: refine the initial guess on the drive alone (calibrate.refine).")
@click.pass_obj
def calibrate_command(session: Session, drives: tuple[str, ...], out: Path | None, out_dir: Path | None,
                      models: Path | None, initial: Path | None, intrinsics: Path | None, lidar_topic: str | None,
                      image_topic: str | None, camera_info_topic: str | None, jobs: int | None, backend: str | None,
                      scheduler: str | None, start_stage: str | None, write_tf: str | None, tf_initial: bool,
                      no_chain: bool) -> None:
    """Calibrate logged MCAP drives (files, folders or glob patterns) into reports."""
    import torch

    from pipeline.calibrate.batch import calibrate_batch, expand_drives
    from pipeline.calibrate.chain import ModelChain
    from pipeline.calibrate.drive_work import calibrate_one
    from pipeline.calibrate.user_inputs import CalibrationError, DriveOptions
    from pipeline.config import config_from_dict, to_plain
    from pipeline.learn.model_file import find_model_files, load_model
    from stages.calibrate import trained_model_files

    config = session.config
    settings = config.calibrate
    if scheduler is not None and backend not in (None, "dask", "ray"):
        raise click.UsageError(f"--scheduler is a dask or Ray cluster's address, but --backend is {backend}")
    if scheduler is not None and backend is None and settings.backend not in ("dask", "ray"):
        backend = "dask"  # an address alone is a dask cluster's, unless the config already names Ray
    overrides = {k: v for k, v in (("jobs", jobs), ("backend", backend), ("scheduler", scheduler),
                                   ("start_stage", start_stage)) if v is not None}
    if overrides:  # through the config's own checks, so an option is held to its key's bounds
        settings = config_from_dict({"calibrate": to_plain(replace(settings, **overrides))}).calibrate
    paths = expand_drives(list(drives))
    if out is not None and out_dir is not None:
        raise click.UsageError("give --out (one drive) or --out-dir (any number), not both")
    if out is None and out_dir is None:
        raise click.UsageError("where should the report go? --out report.json (one drive) or --out-dir DIR")
    if out is not None and len(paths) > 1:
        raise click.UsageError(f"{len(paths)} drives: use --out-dir DIR for one report per drive")
    if no_chain and (models is not None or start_stage is not None):
        raise click.UsageError("--no-chain runs no models: leave out --models and --start-stage")
    if no_chain and not settings.refine.enabled:
        raise click.UsageError("--no-chain refines the initial guess, but calibrate.refine.enabled is false")
    if tf_initial and write_tf is None:
        raise click.UsageError("--tf-initial adds the initial guess to --write-tf FILE: give --write-tf too")
    _refuse_overwrites(paths, out, out_dir, write_tf)
    if no_chain:
        model_files = []
    elif models is not None:
        model_files = find_model_files(models)
    else:
        model_files = trained_model_files(session.pipeline(), config)
    if settings.start_stage is not None and model_files:  # refuse an unknown range once, before any drive is read
        ModelChain(
            [load_model(p, torch.device("cpu")) for p in model_files], settings.min_axis_gain, settings.start_stage
        )
    options = DriveOptions(lidar_topic, image_topic, camera_info_topic, initial, intrinsics)
    if out is not None:
        report = calibrate_one(paths[0], out, model_files, settings, options,
                               Path(write_tf) if write_tf is not None else None, tf_initial)
        _print_report(report, out)
        if write_tf is not None:
            click.echo(f"tf: {write_tf}")
        return
    summary = calibrate_batch(paths, out_dir, model_files, settings, options, write_tf=write_tf,
                              tf_with_initial=tf_initial)
    _print_summary(summary, out_dir)
    if summary["failed"]:
        raise CalibrationError(
            f"{summary['failed']} of {summary['drives']} drives failed (see {out_dir / 'summary.json'})"
        )
