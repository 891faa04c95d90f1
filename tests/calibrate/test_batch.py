"""Batches of drives: expanding the arguments, report folders, a failing drive among good ones, outputs that would
overwrite each other, and the output folder of concurrent and killed batches."""

from __future__ import annotations

import json
import re
import shutil
import signal
import subprocess
import sys
import threading
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pytest

from pipeline.calibrate.batch import calibrate_batch, expand_drives, report_paths
from pipeline.calibrate.executors import DriveTask, run_drive_task
from pipeline.calibrate.user_inputs import CalibrationError, DriveOptions
from pipeline.config import FleetConfig
from pipeline.errors import CalibpipeError
from tests.calibrate.drives import SETTINGS


def test_expand_drives_and_report_paths(drive, tmp_path):
    path, _ = drive
    assert expand_drives([str(path.parent)]) == [path]
    assert expand_drives([str(path.parent / "*.mcap"), str(path)]) == [path]
    with pytest.raises(CalibrationError, match="no such drive file"):
        expand_drives([str(tmp_path / "missing.mcap")])
    assert report_paths([Path("a/x.mcap"), Path("b/x.mcap")], Path("out")) == [Path("out/x/report.json"),
                                                                            Path("out/x_2/report.json")]


def test_batch_with_two_jobs_keeps_going_past_a_failing_drive(drive, models, tmp_path):
    path, _ = drive
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    settings = replace(SETTINGS, jobs=2)
    files = sorted(models.rglob("model.pt"))
    summary = calibrate_batch([path, bad], tmp_path / "out", files, settings, DriveOptions())
    assert (summary["drives"], summary["succeeded"], summary["failed"]) == (2, 1, 1)
    ok, failed = summary["results"]
    assert ok["status"] == "ok" and (tmp_path / "out" / ok["report"]).is_file()
    assert failed["status"] == "failed" and str(bad) in failed["error"]
    on_disk = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert on_disk["failed"] == 1 and "tracebacks" not in on_disk


# --- the report folders (issue 26, item 3) ---------------------------------------------------------------------------

HOSTILE_STEMS = ("x/a.mcap", "y/a.mcap", "z/a_2.mcap", "w/...mcap", "t/..mcap", "s/.mcap", "v/summary.json.mcap",
                 "u/summary.html.mcap", "p/B.mcap", "o/b.mcap", "q/.calibpipe-batch.lock.mcap")


def test_report_folders_are_unique_inside_out_dir_and_independent_of_the_order_given(tmp_path):
    out = tmp_path / "out"
    drives = [tmp_path / name for name in HOSTILE_STEMS]
    paths = report_paths(drives, out)
    names = [p.parent.name for p in paths]
    assert all(p.name == "report.json" and p.parent.parent == out for p in paths)
    assert len({n.casefold() for n in names}) == len(drives)  # unique, also on a case-insensitive file system
    assert not {n.casefold() for n in names} & {"summary.json", "summary.html", "", ".", ".."}
    assert not [n for n in names if n.startswith(".")]  # never a lock or temporary file's name
    assert all((out / n).resolve().parent == out.resolve() for n in names)
    by_drive = dict(zip(drives, paths))
    for order in (drives[::-1], drives[3:] + drives[:3]):
        assert dict(zip(order, report_paths(order, out))) == by_drive
    named = dict(zip(HOSTILE_STEMS, names))
    assert (named["x/a.mcap"], named["z/a_2.mcap"]) == ("a", "a_2")  # today's names where nothing collides
    assert named["y/a.mcap"] not in ("a", "a_2")


def _copies(source: Path, root: Path, names: tuple[str, ...]) -> list[Path]:
    drives = []
    for name in names:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        drives.append(Path(shutil.copy(source, root / name)))
    return drives


@pytest.fixture(scope="module")
def finished(drive, models) -> dict:
    """One drive's real result row (report and overlays as bytes), to hand back for any drive of a fake batch."""
    task = DriveTask(str(drive[0]), "report.json", tuple(sorted(models.rglob("model.pt"))), SETTINGS, DriveOptions())
    row = run_drive_task(task)
    assert row["status"] == "ok"
    return row


def _canned(row: dict) -> Callable[[DriveTask], dict]:
    """A per-drive function that calibrates nothing: each drive gets ``row``'s result under its own name."""
    return lambda task: {**row, "drive": task.drive, "files": dict(row["files"])}


def test_a_batch_of_colliding_and_odd_stems_writes_one_folder_per_drive_inside_out_dir(drive, finished, tmp_path):
    drives = _copies(drive[0], tmp_path / "in", HOSTILE_STEMS)
    out = tmp_path / "deep" / "out"
    summary = calibrate_batch(drives, out, [], SETTINGS, DriveOptions(), run=_canned(finished))
    reports = [row["report"] for row in summary["results"]]
    assert summary["succeeded"] == len(drives) and len(set(reports)) == len(drives)
    assert all((out / report).is_file() for report in reports)
    assert sorted(p.name for p in (tmp_path / "deep").iterdir()) == ["out"]  # nothing above --out-dir
    assert (out / "summary.json").is_file() and (out / "summary.html").is_file()
    assert json.loads((out / "summary.json").read_text())["succeeded"] == len(drives)


# --- one drive never stops the batch (item 7) ------------------------------------------------------------------------

def test_a_file_where_a_drives_folder_goes_fails_that_drive_alone(drive, finished, tmp_path):
    drives = _copies(drive[0], tmp_path / "in", ("a.mcap", "b.mcap"))
    out = tmp_path / "out"
    out.mkdir()
    (out / "a").write_text("not a folder")
    summary = calibrate_batch(drives, out, [], SETTINGS, DriveOptions(), run=_canned(finished))
    failed, ok = summary["results"]
    assert (failed["status"], ok["status"]) == ("failed", "ok") and (out / ok["report"]).is_file()
    assert str(out / "a") in failed["error"] and "\n" not in failed["error"]
    assert (out / "a").read_text() == "not a folder"
    assert json.loads((out / "summary.json").read_text())["failed"] == 1 and (out / "summary.html").is_file()


def test_a_truncated_drive_whose_metadata_cannot_be_read_fails_alone(drive, models, tmp_path):
    good, = _copies(drive[0], tmp_path / "in", ("good.mcap",))
    cut = tmp_path / "in" / "cut.mcap"
    cut.write_bytes(good.read_bytes()[: int(good.stat().st_size * 0.7)])
    settings = replace(SETTINGS, fleet=FleetConfig(vehicle_from="metadata"))
    out = tmp_path / "out"
    summary = calibrate_batch([cut, good], out, sorted(models.rglob("model.pt")), settings, DriveOptions())
    failed, ok = summary["results"]
    assert (failed["status"], ok["status"]) == ("failed", "ok")
    assert str(cut) in failed["error"] and "metadata" in failed["error"] and "\n" not in failed["error"]
    assert not (out / "cut" / "report.json").exists()  # nothing that looks like a result
    assert json.loads((out / "summary.json").read_text())["failed"] == 1


# --- --write-tf over the reports (item 4) ----------------------------------------------------------------------------

@pytest.mark.parametrize("name", ["report.json", "report_overlay_0.png", "report_edges_2.png", "sub/tf.mcap", "..",
                                  "folder"])
def test_a_batch_refuses_a_write_tf_over_its_own_outputs_before_any_work(drive, tmp_path, name):
    out = tmp_path / "out"
    if name == "folder":
        (out / drive[0].stem / name).mkdir(parents=True)
    ran = []
    with pytest.raises(CalibpipeError, match=r"^--write-tf ") as refused:
        calibrate_batch([drive[0]], out, [], SETTINGS, DriveOptions(), run=ran.append, write_tf=name)
    assert refused.value.exit_code == 2 and "\n" not in str(refused.value)
    assert not ran and not (out / "summary.json").exists()


# --- the output folder of concurrent and killed batches (item 10) ---------------------------------------------------

def test_a_second_batch_into_a_folder_in_use_is_refused_and_the_first_finishes(drive, finished, tmp_path):
    drives = _copies(drive[0], tmp_path / "in", ("a.mcap",))
    out = tmp_path / "out"
    started, release = threading.Event(), threading.Event()

    def slow(task: DriveTask) -> dict:
        started.set()
        release.wait(timeout=60)
        return _canned(finished)(task)

    first: dict = {}
    thread = threading.Thread(target=lambda: first.update(
        calibrate_batch(drives, out, [], SETTINGS, DriveOptions(), run=slow)))
    thread.start()
    try:
        assert started.wait(timeout=60)
        with pytest.raises(CalibrationError, match=rf"^{re.escape(str(out))}: another calibrate batch") as refused:
            calibrate_batch(drives, out, [], SETTINGS, DriveOptions(), run=_canned(finished))
        assert refused.value.exit_code == 1
    finally:
        release.set()
        thread.join(timeout=60)
    assert first["succeeded"] == 1 and json.loads((out / "summary.json").read_text())["succeeded"] == 1


KILLED_BATCH = """
import sys
from pathlib import Path
from pipeline.calibrate.batch import calibrate_batch
from pipeline.calibrate.user_inputs import DriveOptions
from tests.calibrate.drives import SETTINGS
from tests.calibrate.faults import die_on_marked_drive
drives, out, models = [Path(a) for a in sys.argv[1:3]], Path(sys.argv[3]), [Path(a) for a in sys.argv[4:]]
calibrate_batch(drives, out, models, SETTINGS, DriveOptions(), run=die_on_marked_drive)
"""


def test_a_batch_killed_midway_leaves_no_finished_looking_summary_and_a_rerun_recovers(drive, models, finished,
                                                                                        tmp_path):
    drives = _copies(drive[0], tmp_path / "in", ("good.mcap", "drive_die.mcap"))
    out = tmp_path / "out"
    calibrate_batch(drives, out, [], SETTINGS, DriveOptions(), run=_canned(finished))  # an earlier, finished batch
    assert (out / "summary.json").is_file()
    files = [str(p) for p in sorted(models.rglob("model.pt"))]
    killed = subprocess.run([sys.executable, "-c", KILLED_BATCH, *map(str, drives), str(out), *files],
                            cwd=Path(__file__).resolve().parents[2], capture_output=True, text=True, timeout=300)
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
    assert (out / "good" / "report.json").is_file()  # the drive delivered before the kill
    assert not (out / "summary.json").exists() and not (out / "summary.html").exists()
    summary = calibrate_batch(drives, out, sorted(models.rglob("model.pt")), SETTINGS, DriveOptions())
    assert summary["succeeded"] == 2 and json.loads((out / "summary.json").read_text())["succeeded"] == 2
    assert not [p for p in out.rglob("*") if ".tmp-" in p.name]
