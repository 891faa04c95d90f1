"""Batch calibration: many drives in parallel with joblib, one report per drive and a ``summary.json`` across them.

Drives are given as files, folders (every ``*.mcap`` inside, sorted) or glob patterns (:func:`expand_drives`). Each
drive is calibrated in its own task (``calibrate.jobs`` workers on ``calibrate.backend``, :mod:`.executors`: loky
processes by default, or a dask cluster) into ``OUT/<drive stem>/report.json`` with its overlays beside it, written by
the caller from what the task returns. A drive that fails, or whose worker process dies, records its one-line error
in the summary and never stops the others.

``summary.json``: ``schema_version``, ``drives`` (total), ``succeeded``, ``failed``, ``accepted`` (results that
improved on the initial guess) and ``results``, one entry per drive in the order given: ``drive``, ``status``
(``ok`` or ``failed``), and either ``report`` (its path relative to OUT), ``vehicle``, ``accepted``, ``correction``
and ``uncertainty`` from the report, or ``error``; ``fleet``: the drives per vehicle in time order, each vehicle's
spread and the results that drifted (:mod:`.fleet`). ``summary.html`` beside it shows the same at a glance
(:mod:`.summary_page`).
"""

from __future__ import annotations

import glob
import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import torch

from pipeline.calibrate.chain import ModelChain
from pipeline.calibrate.drive import calibrate_drive
from pipeline.calibrate.executors import DriveTask, ModelBytes, run_drive_task, run_tasks, write_outputs
from pipeline.calibrate.fleet import fleet_section, vehicle_of
from pipeline.calibrate.report import SCHEMA_VERSION
from pipeline.calibrate.summary_page import write_summary_page
from pipeline.calibrate.tf_result import write_tf_result
from pipeline.calibrate.user_inputs import CalibrationError, DriveOptions
from pipeline.config import CalibrateConfig
from pipeline.core.atomic_files import write_json_atomic
from pipeline.core.device import device_for
from pipeline.learn.model_file import load_model

__all__ = ["expand_drives", "report_paths", "calibrate_one", "calibrate_batch"]


def expand_drives(arguments: list[str]) -> list[Path]:
    """The drive files named by files, folders and glob patterns, in the order given, without duplicates."""
    drives: list[Path] = []
    for argument in arguments:
        path = Path(argument)
        if path.is_dir():
            found = sorted(path.glob("*.mcap"))
            if not found:
                raise CalibrationError(f"{path}: folder has no *.mcap drives")
        elif path.is_file():
            found = [path]
        else:
            found = sorted(Path(p) for p in glob.glob(argument))
            if not found:
                raise CalibrationError(f"{argument}: no such drive file, folder or matching pattern")
        drives.extend(p for p in found if p not in drives)
    return drives


def report_paths(drives: list[Path], out_dir: Path) -> list[Path]:
    """``OUT/<stem>/report.json`` per drive; a repeated stem gets ``_2``, ``_3``, ... in the order given."""
    seen: dict[str, int] = {}
    paths = []
    for drive in drives:
        seen[drive.stem] = seen.get(drive.stem, 0) + 1
        name = drive.stem if seen[drive.stem] == 1 else f"{drive.stem}_{seen[drive.stem]}"
        paths.append(out_dir / name / "report.json")
    return paths


def calibrate_one(drive: Path, report_path: Path, model_files: list[Path | ModelBytes], settings: CalibrateConfig,
                  options: DriveOptions) -> dict:
    """Calibrate one drive (in a worker); the report, raising :class:`CalibpipeError` for a user error. Models by path
    or by value; none: the refinement alone (``--no-chain``)."""
    if settings.threads:
        torch.set_num_threads(settings.threads)
    device = device_for(settings.device, "calibrate.device")
    chain = (ModelChain([_load(model, device) for model in model_files], settings.min_axis_gain,
                        settings.start_stage) if model_files else None)
    report_path.parent.mkdir(parents=True, exist_ok=True)
    return calibrate_drive(drive, report_path, chain, settings, options, device)


def _load(model: Path | ModelBytes, device: torch.device):
    if isinstance(model, ModelBytes):
        return load_model(model.name, device, model.data)
    return load_model(model, device)


def _absolute(options: DriveOptions) -> DriveOptions:
    """The options with their files as absolute paths: a worker's working directory need not be the caller's."""
    return replace(options, **{name: Path(value).absolute() for name in ("initial", "intrinsics")
                               if (value := getattr(options, name)) is not None})


def calibrate_batch(drives: list[Path], out_dir: Path, model_files: list[Path], settings: CalibrateConfig,
                    options: DriveOptions, run: Callable[[DriveTask], dict] = run_drive_task,
                    write_tf: str | None = None, tf_with_initial: bool = False) -> dict:
    """Calibrate every drive into ``out_dir`` on ``settings.backend``; writes and returns the summary. ``run`` is the
    per-drive function (:func:`~pipeline.calibrate.executors.run_drive_task`); ``write_tf`` a file name: each drive's
    folder gets its corrected tf edge as an MCAP of that name (:mod:`.tf_result`)."""
    paths = report_paths(drives, out_dir)
    models = tuple(Path(m).absolute() for m in model_files)
    tasks = [DriveTask(str(Path(drive).absolute()), path.name, models, settings, _absolute(options))
             for drive, path in zip(drives, paths)]

    reports: list[dict | None] = [None] * len(drives)
    vehicles: list[str | None] = [None] * len(drives)

    def deliver(i: int, row: dict) -> dict:
        row["drive"] = str(drives[i])
        files = row.pop("files", None)
        if files is not None:
            write_outputs(paths[i].parent, files)
            row["report"] = str(paths[i].relative_to(out_dir))
            report = json.loads(files[paths[i].name])
            reports[i] = {key: report[key] for key in ("drive", "result", "uncertainty")}
            vehicles[i] = vehicle_of(Path(drives[i]), report["drive"]["lidar_topic"], settings.fleet)
            row["vehicle"] = vehicles[i]
            if write_tf is not None:
                write_tf_result(report, paths[i].parent / write_tf, tf_with_initial)
        return row

    rows = run_tasks(tasks, settings, deliver, run)
    summary = {
        "schema_version": SCHEMA_VERSION,
        "drives": len(rows),
        "succeeded": sum(r["status"] == "ok" for r in rows),
        "failed": sum(r["status"] == "failed" for r in rows),
        "accepted": sum(bool(r.get("accepted")) for r in rows),
        "results": [{k: v for k, v in r.items() if k != "traceback"} for r in rows],
        "fleet": fleet_section(rows, reports, vehicles, settings.fleet),
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out_dir / "summary.json", summary)
    write_summary_page(out_dir, summary)
    summary["tracebacks"] = [r["traceback"] for r in rows if "traceback" in r]
    return summary
