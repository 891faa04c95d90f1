"""Batches of drives: expanding the arguments, report paths, a failing drive among good ones."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from pipeline.calibrate.batch import calibrate_batch, expand_drives, report_paths
from pipeline.calibrate.user_inputs import CalibrationError, DriveOptions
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
