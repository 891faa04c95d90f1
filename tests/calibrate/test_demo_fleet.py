"""The calibrate stage's fleet (issue 32, item 3): each drive of the synthetic world has its own rig, so the stage's
summary counts it as its own vehicle and never flags a drift between two rigs' results."""

from __future__ import annotations

import json
from dataclasses import replace
from functools import partial
from pathlib import Path

import pytest

import stages.calibrate as calibrate_stage
from pipeline.calibrate.batch import calibrate_batch
from pipeline.calibrate.executors import DriveTask, run_drive_task
from pipeline.calibrate.user_inputs import DriveOptions
from pipeline.config import Config, FleetConfig
from pipeline.synth.drive import write_drive
from pipeline.workflow.runner import StageRun
from stages.train import stage_name
from tests.calibrate.drives import SETTINGS, SYNTH


@pytest.fixture(scope="module")
def world(drive, tmp_path_factory) -> Path:
    """A synth entry with two drives (two rigs), as the synth stage writes them: ``drives/drive_NN.mcap``."""
    root = tmp_path_factory.mktemp("synth")
    for index in (0, 1):
        write_drive(root / "drives", index, SYNTH, jobs=1)
    return root


@pytest.fixture(scope="module")
def finished(world, models) -> dict:
    """One drive's real result row, to hand back (with each drive's own truth as its result) for every drive."""
    task = DriveTask(str(world / "drives" / "drive_00.mcap"), "report.json", tuple(sorted(models.rglob("model.pt"))),
                     SETTINGS, DriveOptions())
    row = run_drive_task(task)
    assert row["status"] == "ok"
    return row


def _exact(row: dict):
    """A per-drive function that calibrates nothing: each drive's result is its true extrinsic, accepted, as sure as a
    good drive's (0.5 cm, 0.05 deg), and starts at its own first message."""
    def run(task: DriveTask) -> dict:
        drive = Path(task.drive).resolve()
        truth = json.loads(drive.with_suffix(".truth.json").read_text())
        report = json.loads(row["files"]["report.json"])
        report["result"]["T_cam_lidar"] = truth["T_cam_lidar"]["matrix"]
        report["uncertainty"].update(spread_translation_cm=[0.5] * 3, spread_rotation_deg=[0.05] * 3, held_axes=[])
        report["drive"]["start_ns"] += 3_600_000_000_000 * int(drive.stem.split("_")[1])
        return {**row, "drive": task.drive, "accepted": True, "uncertainty": report["uncertainty"],
                "files": {**row["files"], "report.json": json.dumps(report).encode()}}
    return run


def test_the_demo_drives_are_one_vehicle_each_and_no_drift_is_flagged(world, finished, monkeypatch, tmp_path):
    exact = _exact(finished)
    truths = [json.loads(p.read_text())["T_cam_lidar"]["matrix"] for p in sorted(world.glob("drives/*.truth.json"))]
    assert truths[0] != truths[1]  # two rigs, two mountings

    # batched from the synth folder as they lie, the two rigs are one vehicle that "drifted": the false alarm
    one = calibrate_batch(sorted(world.glob("drives/*.mcap")), tmp_path / "one", [], SETTINGS, DriveOptions(),
                          run=exact)
    assert list(one["fleet"]["vehicles"]) == ["drives"] and one["fleet"]["vehicles"]["drives"]["drifts"] == 1
    assert "1 drifted" in (tmp_path / "one" / "summary.html").read_text()

    config = Config(calibrate=replace(SETTINGS, fleet=FleetConfig(vehicle_from="metadata")))  # not read: given
    monkeypatch.setattr(calibrate_stage, "calibrate_batch", partial(calibrate_batch, run=exact))
    out = tmp_path / "calibrate.partial"
    out.mkdir()
    upstream = {"synth": world, **{stage_name(s.name): tmp_path / s.name for s in config.stages}}
    calibrate_stage.run(StageRun("calibrate", "key", out, config, upstream))

    summary = json.loads((out / "reports" / "summary.json").read_text())
    fleet = summary["fleet"]
    assert fleet["vehicle_from"] == "given" and fleet["unassigned"] == []
    assert sorted(fleet["vehicles"]) == ["rig_00", "rig_01"]
    assert [fleet["vehicles"][v]["drives"] for v in ("rig_00", "rig_01")] == [1, 1]
    assert all(v["drifts"] == 0 for v in fleet["vehicles"].values())
    assert [r["vehicle"] for r in summary["results"]] == ["rig_00", "rig_01"]
    assert [r["report"] for r in summary["results"]] == ["drive_00/report.json", "drive_01/report.json"]
    page = (out / "reports" / "summary.html").read_text()
    assert page.count("0 drifted") == 2 and "class=no>drift:" not in page
    assert [r["drive"] for r in summary["results"]] == [str(world / "drives" / f"drive_0{i}.mcap") for i in (0, 1)]
    truth = json.loads((out / "truth.json").read_text())
    assert [row["drive"] for row in truth["drives"]] == ["drive_00.mcap", "drive_01.mcap"]
