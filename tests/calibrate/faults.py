"""A per-drive function whose worker process dies on a drive named ``*die*`` (SIGKILL, as the kernel's OOM killer
ends a process), for the failure-isolation tests; module-level so that worker processes import it."""

from __future__ import annotations

import os
import signal
from pathlib import Path

from pipeline.calibrate.executors import DriveTask, run_drive_task


def die_on_marked_drive(task: DriveTask) -> dict:
    if "die" in Path(task.drive).stem:
        os.kill(os.getpid(), signal.SIGKILL)
    return run_drive_task(task)


def working_directory(task: DriveTask) -> dict:
    """The worker's working directory, beside the drive's row."""
    return {**run_drive_task(task), "cwd": os.getcwd()}


def echo(task: DriveTask) -> dict:
    """A row naming the task's drive, without calibrating it (the dispatch tests)."""
    return {"drive": task.drive, "status": "ok", "files": {}}
