"""Batch calibration: many drives in parallel with joblib, one report per drive and a ``summary.json`` across them.

Drives are given as files, folders (every ``*.mcap`` inside, sorted) or glob patterns (:func:`expand_drives`). Each
drive is calibrated in its own task (``calibrate.jobs`` workers on ``calibrate.backend``, :mod:`.executors`: loky
processes by default, threads, a dask cluster or a Ray cluster; each task runs :func:`.drive_work.calibrate_one`, as
the single-drive command does) into ``OUT/<name>/report.json`` with its overlays (and ``--write-tf`` file) beside it,
written by the caller from what the task returns. A drive that fails, whose worker process dies, whose outputs cannot
be written (a file where its folder goes) or whose vehicle id cannot be read records its one-line error in the summary
and never stops the others.

Folder names (:func:`folder_names`): the drive's file stem, unique under OUT and inside it whatever the file names:
leading dots become ``_`` (``...mcap`` is ``__``, never the parent folder), a name already taken (compared
case-insensitively) or ``summary.json``/``summary.html`` gets ``_2``, ``_3``, ...; decided on the sorted resolved
paths, so the order of the arguments does not change them.

The output folder: a batch holds the lock ``OUT/.calibpipe-batch.lock`` while it runs (the stage cache's
:func:`~pipeline.core.file_lock.exclusive_lock`, released by the kernel when the process dies); a second batch into
the same folder is refused (:class:`OutDirBusy`). It removes the previous ``summary.json`` and ``summary.html`` first
and writes them at the end (``summary.json`` last), so a summary that exists is complete: a killed batch leaves none.

``summary.json``: ``schema_version``, ``drives`` (total), ``succeeded``, ``failed``, ``accepted`` (results that
improved on the initial guess) and ``results``, one entry per drive in the order given: ``drive``, ``status``
(``ok`` or ``failed``), and either ``report`` (its path relative to OUT), ``vehicle``, ``accepted``, ``correction``
and ``uncertainty`` from the report, or ``error``; ``fleet``: the drives per vehicle in time order, each vehicle's
spread and the results that drifted (:mod:`.fleet`). ``summary.html`` beside it shows the same at a glance
(:mod:`.summary_page`).
"""

from __future__ import annotations

import contextlib
import glob
import json
import struct
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

from mcap.exceptions import McapError

from pipeline.calibrate.executors import DriveTask, run_drive_task, run_tasks, write_outputs
from pipeline.calibrate.fleet import fleet_section
from pipeline.calibrate.report import SCHEMA_VERSION
from pipeline.calibrate.summary_page import PAGE, write_summary_page
from pipeline.calibrate.tf_result import check_tf_name
from pipeline.calibrate.user_inputs import CalibrationError, DriveOptions
from pipeline.config import CalibrateConfig, FleetConfig
from pipeline.core.atomic_files import write_json_atomic
from pipeline.core.file_lock import exclusive_lock
from pipeline.data.vehicles import vehicle_of
from pipeline.errors import CalibpipeError, first_line

__all__ = ["LOCK", "REPORT", "SUMMARY", "DriveOutputError", "OutDirBusy", "expand_drives", "folder_names",
           "report_paths", "calibrate_batch"]

REPORT = "report.json"
SUMMARY = "summary.json"
LOCK = ".calibpipe-batch.lock"
RESERVED = (SUMMARY, PAGE)  # what the batch writes in OUT beside the drive folders (and hidden: the lock, temporaries)
NAME_BYTES = 255  # the longest file name of common file systems


class OutDirBusy(CalibrationError):
    """Another batch holds the output folder's lock."""


class DriveOutputError(CalibrationError):
    """A drive's outputs cannot be written or its vehicle id cannot be read: that drive fails, the others go on."""


def expand_drives(arguments: list[str]) -> list[Path]:
    """The drive files named by files, folders and glob patterns, in the order given, without duplicates (a file named
    twice, by any path, counts once)."""
    drives: list[Path] = []
    seen: set[Path] = set()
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
        for p in found:
            if p.resolve() not in seen:
                seen.add(p.resolve())
                drives.append(p)
    return drives


def _folder_base(stem: str) -> str:
    """A stem as a folder name: each leading ``.`` becomes ``_`` (no ``.``, ``..`` or hidden name, which are the
    parent, the folder itself and the names of the lock and the temporary files); an empty stem is ``drive``."""
    bare = stem.lstrip(".")
    return ("_" * (len(stem) - len(bare)) + bare) or "drive"


def _numbered(base: str, k: int) -> str:
    """``base_k``, ``base`` shortened by whole characters so that the name fits in :data:`NAME_BYTES`."""
    suffix = f"_{k}"
    while len((base + suffix).encode()) > NAME_BYTES:
        base = base[:-1]
    return base + suffix


def folder_names(drives: list[Path]) -> list[str]:
    """Each drive's folder name under OUT, in the order given: its stem (:func:`_folder_base`) where that is free,
    otherwise the first free ``<stem>_2``, ``<stem>_3``, ... Names are unique compared case-insensitively (as a
    case-insensitive file system compares them) and never :data:`RESERVED`. The drives are taken in the order of their
    resolved paths, stems that are free first, so the names do not depend on the order of the arguments and a drive
    whose stem no other drive shares keeps it."""
    order = sorted(range(len(drives)), key=lambda i: (str(Path(drives[i]).resolve()), i))
    bases = [_folder_base(Path(drive).stem) for drive in drives]
    taken = {name.casefold() for name in RESERVED}
    names: dict[int, str] = {}
    for i in order:
        if bases[i].casefold() not in taken:
            names[i] = bases[i]
            taken.add(bases[i].casefold())
    for i in (i for i in order if i not in names):
        k = 2
        while _numbered(bases[i], k).casefold() in taken:
            k += 1
        names[i] = _numbered(bases[i], k)
        taken.add(names[i].casefold())
    return [names[i] for i in range(len(drives))]


def report_paths(drives: list[Path], out_dir: Path) -> list[Path]:
    """``OUT/<name>/report.json`` per drive, in the order given (:func:`folder_names`)."""
    return [out_dir / name / REPORT for name in folder_names(drives)]


def _absolute(options: DriveOptions) -> DriveOptions:
    """The options with their files as absolute paths: a worker's working directory need not be the caller's."""
    return replace(options, **{name: Path(value).absolute() for name in ("initial", "intrinsics")
                               if (value := getattr(options, name)) is not None})


def _remove_summary(out_dir: Path) -> None:
    """Remove the previous batch's summary files (a folder of that name is an error: it is not the batch's)."""
    for name in RESERVED:
        path = out_dir / name
        if path.is_dir() and not path.is_symlink():
            raise CalibrationError(f"{path}: is a folder where the batch writes its {name} (move it away)")
        path.unlink(missing_ok=True)


def _busy(out_dir: Path) -> None:
    raise OutDirBusy(f"{out_dir}: another calibrate batch is writing into this folder (wait until it ends, or give "
                     "another --out-dir)")


def _remove_if_untouched(out_dir: Path) -> None:
    """Remove ``out_dir`` when nothing but the lock is in it (a batch that created it and failed before any drive)."""
    with contextlib.suppress(OSError):
        if [p.name for p in out_dir.iterdir()] == [LOCK]:
            (out_dir / LOCK).unlink()
            out_dir.rmdir()


@contextlib.contextmanager
def _claimed(out_dir: Path) -> Iterator[None]:
    """Hold ``out_dir``'s lock (:data:`LOCK`) for the block, the previous summary removed; refused at once
    (:class:`OutDirBusy`) when another batch holds it. A folder created here goes again if the block fails before
    writing anything into it."""
    created = not out_dir.exists()
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CalibrationError(f"{out_dir}: cannot be the batch's output folder ({exc.strerror or exc})") from None
    with exclusive_lock(out_dir / LOCK, on_wait=lambda: _busy(out_dir)):
        try:
            _remove_summary(out_dir)
            yield
        except BaseException:
            if created:
                _remove_if_untouched(out_dir)
            raise


def _vehicle(drive: Path, report: dict, fleet: FleetConfig) -> str | None:
    """The drive's vehicle id (:func:`~pipeline.calibrate.fleet.vehicle_of`); one that cannot be read (the metadata of
    a truncated drive) is a :class:`DriveOutputError`."""
    try:
        return vehicle_of(Path(drive), report["drive"]["lidar_topic"], fleet)
    except (CalibpipeError, McapError, OSError, ValueError, EOFError, struct.error) as exc:
        raise DriveOutputError(f"{drive}: calibrate.fleet.vehicle_from {fleet.vehicle_from}: cannot read the drive's "
                               f"vehicle id ({type(exc).__name__}: {first_line(exc)})") from None


def _write_drive(report_path: Path, files: dict[str, bytes]) -> None:
    """Write a drive's files (its overlays and ``--write-tf`` file, then the report); a path in the way or a failed
    write is a :class:`DriveOutputError`."""
    folder = report_path.parent
    if folder.exists() and not folder.is_dir():
        raise DriveOutputError(f"{folder}: a file is where this drive's report folder goes (expected a folder or "
                               "nothing; move it away)")
    try:
        write_outputs(folder, files)
    except OSError as exc:
        raise DriveOutputError(f"{exc.filename or folder}: cannot write this drive's outputs "
                               f"({exc.strerror or first_line(exc)})") from None


def calibrate_batch(drives: list[Path], out_dir: Path, model_files: list[Path], settings: CalibrateConfig,
                    options: DriveOptions, run: Callable[[DriveTask], dict] = run_drive_task,
                    write_tf: str | None = None, tf_with_initial: bool = False,
                    vehicles: list[str] | None = None) -> dict:
    """Calibrate every drive into ``out_dir`` on ``settings.backend``; writes and returns the summary. ``run`` is the
    per-drive function (:func:`~pipeline.calibrate.executors.run_drive_task`); ``write_tf`` a file name: each drive's
    folder gets its corrected tf edge as an MCAP of that name (:mod:`.tf_result`; a name that would overwrite another
    output is refused first, :class:`~pipeline.calibrate.tf_result.TfPathError`). The folder is held for the whole
    batch (:class:`OutDirBusy` when another batch has it). ``vehicles``: each drive's vehicle id, given instead of
    read from the drives (``calibrate.fleet.vehicle_from``; the summary's ``fleet.vehicle_from`` then says
    ``given``)."""
    paths = report_paths(drives, out_dir)
    if write_tf is not None:
        check_tf_name(write_tf, paths)
    models = tuple(Path(m).absolute() for m in model_files)
    tasks = [DriveTask(str(Path(drive).absolute()), path.name, models, settings, _absolute(options), write_tf,
                       tf_with_initial) for drive, path in zip(drives, paths)]

    reports: list[dict | None] = [None] * len(drives)
    found: list[str | None] = [None] * len(drives)

    def deliver(i: int, row: dict) -> dict:
        row["drive"] = str(drives[i])
        files = row.pop("files", None)
        if files is None:
            return row
        report = json.loads(files[paths[i].name])
        try:
            vehicle = vehicles[i] if vehicles is not None else _vehicle(drives[i], report, settings.fleet)
            _write_drive(paths[i], files)
        except DriveOutputError as exc:
            return {"drive": row["drive"], "status": "failed", "error": str(exc)}
        reports[i] = {key: report[key] for key in ("drive", "result", "uncertainty")}
        found[i] = row["vehicle"] = vehicle
        row["report"] = str(paths[i].relative_to(out_dir))
        return row

    with _claimed(out_dir):
        rows = run_tasks(tasks, settings, deliver, run)
        summary = {
            "schema_version": SCHEMA_VERSION,
            "drives": len(rows),
            "succeeded": sum(r["status"] == "ok" for r in rows),
            "failed": sum(r["status"] == "failed" for r in rows),
            "accepted": sum(bool(r.get("accepted")) for r in rows),
            "results": [{k: v for k, v in r.items() if k != "traceback"} for r in rows],
            "fleet": fleet_section(rows, reports, found, settings.fleet, None if vehicles is None else "given"),
        }
        write_summary_page(out_dir, summary)
        write_json_atomic(out_dir / SUMMARY, summary)  # last: a summary that exists is complete
    summary["tracebacks"] = [r["traceback"] for r in rows if "traceback" in r]
    return summary
