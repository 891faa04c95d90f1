"""Synthetic drives: frames spread along the path, and scan and image rendered each at its own stamp."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pipeline.config import SynthConfig, config_from_dict
from pipeline.io.mcap_reader import DriveReader
from pipeline.synth.drive import SCAN_PERIOD_NS, SPEED_M_S, write_drive
from stages.synth import synth_key

SMALL = SynthConfig(seed=5, drive_frames=3, width=96, height=60)


def _stamps(path: Path, truth: dict) -> tuple[np.ndarray, np.ndarray]:
    with DriveReader(path) as reader:
        scans = np.array([s.stamp_ns for s in reader.stamps(truth["lidar_topic"])])
        images = np.array([s.stamp_ns for s in reader.stamps(truth["image_topic"])])
    return scans, images


@pytest.fixture(scope="module")
def drives(tmp_path_factory) -> dict[str, tuple[Path, dict]]:
    out = {}
    for name, synth in (("default", SMALL), ("spaced", replace(SMALL, drive_frame_spacing_m=6.0)),
                        ("own", replace(SMALL, drive_sensor_timing="own", time_offset_ms=40.0))):
        folder = tmp_path_factory.mktemp(name)
        out[name] = folder / "drive_00.mcap", write_drive(folder, 0, synth, jobs=1)
    return out


def test_by_default_scans_are_one_scan_period_apart_and_the_truth_has_no_stations(drives) -> None:
    path, truth = drives["default"]
    scans, _ = _stamps(path, truth)
    assert np.diff(scans).tolist() == [SCAN_PERIOD_NS] * 2
    assert "scan_stations_m" not in json.loads(path.with_suffix(".truth.json").read_text())


def test_spaced_frames_are_that_far_apart_in_space_and_in_time(drives) -> None:
    path, truth = drives["spaced"]
    scans, images = _stamps(path, truth)
    assert np.diff(truth["scan_stations_m"]) == pytest.approx([6.0, 6.0])
    assert np.diff(scans).tolist() == [2_000_000_000] * 2  # 6 m at 3 m/s
    assert truth["image_stations_m"] == truth["scan_stations_m"] and truth["sensor_timing"] == "shared"
    assert np.all(np.abs(images - scans - 12e6) < 15e6)  # the default 12 ms offset, jitter 3 ms


def test_own_timing_renders_the_image_where_the_vehicle_is_at_its_stamp(drives) -> None:
    path, truth = drives["own"]
    scans, images = _stamps(path, truth)
    lag = np.array(truth["image_stations_m"]) - np.array(truth["scan_stations_m"])
    assert lag == pytest.approx(SPEED_M_S * (images - scans) / 1e9, abs=1e-6)
    assert np.all(lag > 0.05)  # 40 ms at 3 m/s: 12 cm


def test_the_image_moves_with_own_timing_and_not_without(drives) -> None:
    def first_image(name: str) -> np.ndarray:
        path, truth = drives[name]
        with DriveReader(path) as reader:
            return next(reader.images(truth["image_topic"], [0])).bgr.astype(float)

    same_scene = replace(SMALL, time_offset_ms=40.0)
    folder = Path(drives["own"][0]).parent / "shared_40ms"
    path = folder / "drive_00.mcap"
    truth = write_drive(folder, 0, same_scene, jobs=1)
    with DriveReader(path) as reader:
        shared = next(reader.images(truth["image_topic"], [0])).bgr.astype(float)
    assert np.abs(first_image("own") - shared).mean() > 0.5  # rendered 12 cm farther along
    with DriveReader(drives["own"][0]) as reader, DriveReader(path) as other:
        scans = [next(r.clouds(t, [0])).xyz for r, t in ((reader, drives["own"][1]["lidar_topic"]),
                                                         (other, truth["lidar_topic"]))]
    np.testing.assert_array_equal(scans[0], scans[1])  # the scans are the same


def test_the_new_options_join_the_synth_key_only_when_set() -> None:
    assert "drive_frame_spacing_m" not in synth_key(config_from_dict({}))
    assert "drive_sensor_timing" not in synth_key(config_from_dict({}))
    key = synth_key(config_from_dict({"synth": {"drive_frame_spacing_m": 5, "drive_sensor_timing": "own"}}))
    assert key["drive_frame_spacing_m"] == 5.0 and key["drive_sensor_timing"] == "own"
