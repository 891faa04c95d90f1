"""``calibpipe calibrate``: batch-calibrate logged MCAP drives with the trained chain, and the cached stage that does it
for the synthetic drives (``make demo``, nightly CI).

``calibpipe calibrate drive.mcap --out report.json`` writes one report and its overlays beside it;
``calibpipe calibrate a.mcap b.mcap DIR 'logs/*.mcap' --out-dir OUT`` writes ``OUT/<drive>/report.json`` per drive and
``OUT/summary.json`` (:mod:`pipeline.calibrate.batch`). Models: the train stages of the current config (they must be
trained; nothing is trained implicitly), or ``--models DIR``.

The cached stage ``calibrate`` (``<workdir>/calibrate/<key>/``) reads ``calibrate`` (except ``jobs``, ``backend``,
``threads``, which do not change results) and its upstream ``synth`` and every ``train.<range>``. It calibrates every
drive of the synthetic world into ``reports/`` and, since those drives come with their truth, writes
``truth.json``: per drive the initial and final errors against the true extrinsic (per axis, cm and degrees) and
whether the reported spread covers the final error (on the axes the chain moved; held axes claim no spread);
``metrics.json`` (also the manifest summary) holds their means over the drives (mean absolute error over the three
axes, initial and final).
"""

from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path

import click
import numpy as np
import torch

from pipeline.workflow.cache import write_json_atomic
from pipeline.calibrate.drive import CalibrationError, DriveOptions
from pipeline.calibrate.batch import calibrate_batch, calibrate_one, expand_drives
from pipeline.config import Config, to_plain
from pipeline.errors import StageError
from pipeline.core.geometry import invert_transform, matrix_to_euler_xyz
from pipeline.calibrate.chain import AXES, ModelChain, find_model_files, load_model
from pipeline.workflow.runner import Pipeline, StageRun, StageSpec
from pipeline.learn.training import MODEL
from stages.train import stage_name

VERSION = 2  # 2: truth.json rows name the held axes; the spread check skips them
UNHASHED = ("jobs", "backend", "threads")
log = logging.getLogger("calibpipe")


def trained_model_files(pipeline: Pipeline, config: Config) -> list[Path]:
    """``model.pt`` of every range of the config, from the cache; an error naming what to run when one is missing."""
    files = []
    for stage in config.stages:
        name = stage_name(stage.name)
        if pipeline.hit(name) is None:
            raise StageError(f"{name} is not trained for this config under {pipeline.cache.workdir}: run "
                             "`calibpipe train --all-stages` (same --config/--set/--workdir), or pass --models DIR")
        files.append(pipeline.entry_dir(name) / MODEL)
    return files


def _axis_errors(T_estimate: np.ndarray, T_true: np.ndarray) -> dict:
    E = T_estimate @ invert_transform(T_true)
    return {"translation_cm": (E[:3, 3] * 100).tolist(), "rotation_deg": np.rad2deg(matrix_to_euler_xyz(E[:3, :3])).tolist()}


def _truth_row(report_path: Path, truth_path: Path) -> dict:
    report = json.loads(report_path.read_text())
    truth = json.loads(truth_path.read_text())
    T_true = np.array(truth["T_cam_lidar"]["matrix"])
    initial = _axis_errors(np.array(report["initial"]["T_cam_lidar"]), T_true)
    final = _axis_errors(np.array(report["result"]["T_cam_lidar"]), T_true)
    u = report["uncertainty"]
    errors = np.abs(np.concatenate([final["translation_cm"], final["rotation_deg"]]))
    spreads = u["spread_translation_cm"] + u["spread_rotation_deg"]  # null on a held axis (and where undefined)
    covered = all(spread is not None and error <= 3 * spread
                  for axis, error, spread in zip(AXES, errors, spreads) if axis not in u["held_axes"])
    return {"drive": truth["drive"], "initial_error": initial, "final_error": final, "accepted": report["quality"]["accepted"],
            "held_axes": u["held_axes"], "spread_covers_final_error_3sigma": covered,
            "initial_mean_abs": [float(np.mean(np.abs(initial["translation_cm"]))), float(np.mean(np.abs(initial["rotation_deg"])))],
            "final_mean_abs": [float(np.mean(np.abs(final["translation_cm"]))), float(np.mean(np.abs(final["rotation_deg"])))]}


def _run(run: StageRun) -> dict:
    config = run.config
    drives = sorted((run.upstream["synth"] / "drives").glob("*.mcap"))
    if not drives:
        raise StageError("calibrate: the synthetic world has no drives (synth.drives is 0)")
    models = [run.upstream[stage_name(s.name)] / MODEL for s in config.stages]
    reports = run.out_dir / "reports"
    summary = calibrate_batch(drives, reports, models, config.calibrate, DriveOptions())
    rows = []
    for drive, result in zip(drives, summary["results"]):
        if result["status"] != "ok":
            raise StageError(f"calibrate: {result['error']}")
        rows.append(_truth_row(reports / result["report"], drive.with_suffix(".truth.json")))
    write_json_atomic(run.out_dir / "truth.json", {"drives": rows})
    initial = np.mean([r["initial_mean_abs"] for r in rows], axis=0)
    final = np.mean([r["final_mean_abs"] for r in rows], axis=0)
    metrics = {"drives": len(rows), "accepted": summary["accepted"],
               "initial_mean_translation_cm": float(initial[0]), "initial_mean_rotation_deg": float(initial[1]),
               "final_mean_translation_cm": float(final[0]), "final_mean_rotation_deg": float(final[1])}
    write_json_atomic(run.out_dir / "metrics.json", metrics)
    return metrics


def specs(config: Config) -> list[StageSpec]:
    settings = {k: v for k, v in to_plain(config.calibrate).items() if k not in UNHASHED}
    return [StageSpec(
        name="calibrate",
        folder="calibrate",
        version=VERSION,
        config={"calibrate": settings},
        run=_run,
        upstream=("synth", *(stage_name(s.name) for s in config.stages)),
        description="calibrate the synthetic drives and score them against their truth",
    )]


def _print_report(report: dict, path: Path) -> None:
    c, u, q = report["correction"], report["uncertainty"], report["quality"]
    t, r = c["translation_cm"], c["rotation_deg"]
    click.echo(f"{report['drive']['path']}: {report['frames']['used']} frames, inliers {u['inlier_fraction']:.0%}, "
               f"correction x {t[0]:+.2f} y {t[1]:+.2f} z {t[2]:+.2f} cm, roll {r[0]:+.2f} pitch {r[1]:+.2f} "
               f"yaw {r[2]:+.2f} deg, {'accepted' if q['accepted'] else 'initial guess kept'}")
    for warning in report["warnings"]:
        click.echo(f"warning: {warning}", err=True)
    click.echo(f"report: {path}")


def register(cli: click.Group) -> None:
    @cli.command("calibrate")
    @click.argument("drives", nargs=-1, required=True, metavar="DRIVE...")
    @click.option("--out", type=click.Path(dir_okay=False, path_type=Path), help="Report file of a single drive.")
    @click.option("--out-dir", type=click.Path(file_okay=False, path_type=Path),
                  help="Folder for one report per drive and summary.json (several drives).")
    @click.option("--models", type=click.Path(path_type=Path), help="Folder of model.pt files instead of this config's train stages.")
    @click.option("--initial", type=click.Path(dir_okay=False, path_type=Path), help="Initial T_cam_lidar (YAML/JSON) instead of /tf_static.")
    @click.option("--intrinsics", type=click.Path(dir_okay=False, path_type=Path), help="Camera intrinsics (YAML/JSON) instead of CameraInfo.")
    @click.option("--lidar-topic", help="PointCloud2 topic, when the drive has several.")
    @click.option("--image-topic", help="Image or CompressedImage topic, when the drive has several.")
    @click.option("--camera-info-topic", help="CameraInfo topic, when the drive has several.")
    @click.option("--jobs", type=click.IntRange(min=1), help="Drives calibrated in parallel (calibrate.jobs).")
    @click.option("--backend", help="joblib backend of the batch (calibrate.backend), e.g. loky, threading, dask.")
    @click.option("--start-stage", metavar="NAME",
                  help="Start the chain at this range's model (calibrate.start_stage), for an initial guess known to be closer.")
    @click.pass_obj
    def calibrate_command(session, drives, out, out_dir, models, initial, intrinsics, lidar_topic, image_topic,
                          camera_info_topic, jobs, backend, start_stage):
        """Calibrate logged MCAP drives (files, folders or glob patterns) into reports."""
        config = session.config
        settings = config.calibrate
        overrides = {k: v for k, v in (("jobs", jobs), ("backend", backend), ("start_stage", start_stage)) if v is not None}
        if overrides:
            settings = replace(settings, **overrides)
        paths = expand_drives(list(drives))
        if out is not None and out_dir is not None:
            raise click.UsageError("give --out (one drive) or --out-dir (any number), not both")
        if out is None and out_dir is None:
            raise click.UsageError("where should the report go? --out report.json (one drive) or --out-dir DIR")
        if out is not None and len(paths) > 1:
            raise click.UsageError(f"{len(paths)} drives: use --out-dir DIR for one report per drive")
        model_files = find_model_files(models) if models is not None else trained_model_files(session.pipeline(), config)
        if settings.start_stage is not None:  # refuse an unknown range once, before any drive is read
            ModelChain([load_model(p, torch.device("cpu")) for p in model_files], settings.min_axis_gain, settings.start_stage)
        options = DriveOptions(lidar_topic, image_topic, camera_info_topic, initial, intrinsics)
        if out is not None:
            report = calibrate_one(paths[0], out, model_files, settings, options)
            _print_report(report, out)
            return
        summary = calibrate_batch(paths, out_dir, model_files, settings, options)
        for row in summary["results"]:
            if row["status"] == "ok":
                click.echo(f"{row['drive']}: {'accepted' if row['accepted'] else 'initial guess kept'} -> "
                           f"{out_dir / row['report']}")
            else:
                click.echo(f"error: {row['error']}", err=True)
        for trace in summary["tracebacks"] if log.isEnabledFor(logging.DEBUG) else ():
            click.echo(trace, err=True)
        click.echo(f"summary: {out_dir / 'summary.json'} ({summary['succeeded']} of {summary['drives']} drives calibrated)")
        if summary["failed"]:
            raise CalibrationError(f"{summary['failed']} of {summary['drives']} drives failed (see {out_dir / 'summary.json'})")
