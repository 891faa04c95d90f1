"""Batch calibration: many drives in parallel with joblib, one report per drive and a ``summary.json`` across them.

Drives are given as files, folders (every ``*.mcap`` inside, sorted) or glob patterns (:func:`expand_drives`). Each
drive is calibrated in its own joblib task (``calibrate.jobs`` workers on ``calibrate.backend``: ``loky`` processes by
default; any registered backend, e.g. dask's or ray's, runs it unchanged) into ``OUT/<drive stem>/report.json`` with its
overlays beside it. A drive that fails records its one-line error in the summary and never stops the others.
Each task loads the model files itself, so nothing large is pickled to the workers.

``summary.json``: ``schema_version``, ``drives`` (total), ``succeeded``, ``failed``, ``accepted`` (results that
improved on the initial guess) and ``results``, one entry per drive in the order given: ``drive``, ``status``
(``ok`` or ``failed``), and either ``report`` (its path relative to OUT), ``accepted``, ``correction`` and
``uncertainty`` from the report, or ``error``.
"""

from __future__ import annotations

import glob
import traceback
from pathlib import Path

import torch
from joblib import Parallel, delayed

from pipeline.calibrate.chain import ModelChain
from pipeline.calibrate.drive import calibrate_drive
from pipeline.calibrate.report import SCHEMA_VERSION
from pipeline.calibrate.user_inputs import CalibrationError, DriveOptions
from pipeline.config import CalibrateConfig
from pipeline.core.atomic_files import write_json_atomic
from pipeline.core.device import device_for
from pipeline.errors import CalibpipeError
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


def calibrate_one(drive: Path, report_path: Path, model_files: list[Path], settings: CalibrateConfig,
                  options: DriveOptions) -> dict:
    """Calibrate one drive (in a worker); the report, raising :class:`CalibpipeError` for a user error. No
    ``model_files``: the refinement alone (``--no-chain``)."""
    if settings.threads:
        torch.set_num_threads(settings.threads)
    device = device_for(settings.device, "calibrate.device")
    chain = (ModelChain([load_model(path, device) for path in model_files], settings.min_axis_gain,
                        settings.start_stage) if model_files else None)
    report_path.parent.mkdir(parents=True, exist_ok=True)
    return calibrate_drive(drive, report_path, chain, settings, options, device)


def _task(drive: Path, report_path: Path, model_files: list[Path], settings: CalibrateConfig,
          options: DriveOptions) -> dict:
    try:
        report = calibrate_one(drive, report_path, model_files, settings, options)
    except CalibpipeError as exc:
        return {"drive": str(drive), "status": "failed", "error": str(exc)}
    except Exception as exc:  # a bug must not stop the other drives either; keep its traceback for -v
        return {"drive": str(drive), "status": "failed", "error": f"internal error: {type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc()}
    return {"drive": str(drive), "status": "ok", "report": str(report_path), "accepted": report["quality"]["accepted"],
            "correction": report["correction"], "uncertainty": report["uncertainty"],
            "warnings": len(report["warnings"])}


def calibrate_batch(drives: list[Path], out_dir: Path, model_files: list[Path], settings: CalibrateConfig,
                    options: DriveOptions) -> dict:
    """Calibrate every drive into ``out_dir``; writes and returns the summary."""
    paths = report_paths(drives, out_dir)
    rows = Parallel(n_jobs=min(settings.jobs, len(drives)) or 1, backend=settings.backend)(
        delayed(_task)(drive, path, model_files, settings, options) for drive, path in zip(drives, paths)
    )
    for row in rows:
        if "report" in row:
            row["report"] = str(Path(row["report"]).relative_to(out_dir))
    summary = {
        "schema_version": SCHEMA_VERSION,
        "drives": len(rows),
        "succeeded": sum(r["status"] == "ok" for r in rows),
        "failed": sum(r["status"] == "failed" for r in rows),
        "accepted": sum(bool(r.get("accepted")) for r in rows),
        "results": [{k: v for k, v in r.items() if k != "traceback"} for r in rows],
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out_dir / "summary.json", summary)
    summary["tracebacks"] = [r["traceback"] for r in rows if "traceback" in r]
    return summary
