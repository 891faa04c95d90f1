"""``dataset.kind: mcap``: a fleet's logged drives with a trusted extrinsic as training data, and a fine-tune on them.

The drives are real ROS 2 MCAP files of the synthetic world, each in its vehicle's folder, with their truth as the
trusted extrinsic (one ``VEHICLE.yaml`` each); the start model is trained on the synthetic RELLIS-3D world."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from pipeline.cli import main
from pipeline.config import DatasetConfig, FleetConfig, find_config, load_config
from pipeline.data import store
from pipeline.data.inputs import INPUTS, NetworkInputs
from pipeline.data.mcap_dataset import index_mcap_drives
from pipeline.data.mcap_frames import KEEP_OPEN, _open_drives, read_mcap_frame
from pipeline.io.mcap_reader import DriveReader
from pipeline.learn.evaluation import evaluate_models
from pipeline.learn.model_file import load_model
from pipeline.synth.drive import write_drive
from stages.ingest import specs as ingest_specs
from stages.ingest import trusted_digest
from tests.calibrate.drives import SYNTH as CALIBRATE_SYNTH

DRIVES = 6
SYNTH = replace(CALIBRATE_SYNTH, drive_frames=12)
NETWORK = ["--config", "tiny", "--set", "precompute.input_height=48", "--set", "precompute.input_width=80",
           "--set", "model.width_multiplier=0.125", "--set", "ingest.jobs=1"]
RANGE = "stages=[{name: r, max_translation_m: 0.2, max_rotation_deg: 5.0, epochs: %d}]"


@pytest.fixture(scope="module")
def fleet(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("fleet")
    for i in range(DRIVES):
        truth = write_drive(root / "drives" / f"car_{i}", i, SYNTH, jobs=1)
        (root / "trusted").mkdir(exist_ok=True)
        (root / "trusted" / f"car_{i}.yaml").write_text(yaml.safe_dump({"T_cam_lidar": truth["T_cam_lidar"]["matrix"]}))
    return root


def _drives_options(root: Path) -> list[str]:
    return ["--set", "dataset.kind=mcap", "--set", f"dataset.root={root / 'drives'}",
            "--set", f"dataset.trusted={root / 'trusted'}"]


def _entry(work: Path, stage: str) -> Path:
    return next(p.parent for p in (work / stage).glob("*/manifest.json"))


def test_ingest_pairs_each_drive_with_its_camera_and_trusted_extrinsic_and_splits_by_drive(fleet, tmp_path):
    main([*NETWORK, "--workdir", str(tmp_path), *_drives_options(fleet), "ingest"])
    group = store.open_store(_entry(tmp_path, "ingest") / "store.zarr")
    assert group.attrs["dataset"] == "mcap" and group.attrs["split_source"] == "seeded by drive (seed 0)"
    names = [str(n) for n in group["sequences"]["name"][:]]
    assert names == [f"car_{i}/drive_{i:02d}" for i in range(DRIVES)]
    sequence = np.asarray(group["sequence"][:])
    assert np.bincount(sequence).tolist() == [SYNTH.drive_frames] * DRIVES  # every scan paired with its image
    split_of = {int(row): split for split in ("train", "val", "test") for row in group["splits"][split][:]}
    assert len(split_of) == len(sequence)  # every frame in a split
    assert sum(group["splits"][s].shape[0] for s in ("train", "val", "test")) == len(sequence)  # and in one only
    for drive in range(DRIVES):  # and a drive's frames all in the same one
        assert len({split_of[row] for row in np.flatnonzero(sequence == drive)}) == 1
    truth = json.loads((fleet / "drives" / "car_2" / "drive_02.truth.json").read_text())
    np.testing.assert_allclose(group["sequences"]["T_cam_lidar"][2], truth["T_cam_lidar"]["matrix"], atol=1e-12)
    assert group["sequences"]["image_size"][2].tolist() == [SYNTH.width, SYNTH.height]  # from its CameraInfo
    image = store.frame_image(group, 0)
    assert image.shape == (SYNTH.height, SYNTH.width, 3)
    points, ring = store.frame_points(group, 0)
    assert len(points) > 1000 and (ring == -1).all()


def test_a_drive_without_a_trusted_extrinsic_is_a_one_line_error(fleet, tmp_path, capsys):
    (tmp_path / "trusted").mkdir()
    (tmp_path / "trusted" / "car_0.yaml").write_text((fleet / "trusted" / "car_0.yaml").read_text())
    options = ["--set", "dataset.kind=mcap", "--set", f"dataset.root={fleet / 'drives'}",
               "--set", f"dataset.trusted={tmp_path / 'trusted'}"]
    with pytest.raises(SystemExit) as info:
        main([*NETWORK, "--workdir", str(tmp_path / "work"), *options, "ingest"])
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert info.value.code == 1 and len(errors) == 1 and "Traceback" not in err
    assert errors[0].startswith(f"error: dataset.trusted: {tmp_path / 'trusted'} holds no car_1.yaml, .yml or .json")
    assert not list((tmp_path / "work" / "ingest").glob("*/manifest.json"))  # nothing that looks finished


def test_ingest_reads_each_frame_from_where_it_lies_and_closes_the_drives_it_no_longer_needs(fleet, monkeypatch):
    _open_drives.clear()
    read = []
    messages = DriveReader._messages

    def counted(self, topic, **window):
        for item in messages(self, topic, **window):
            read.append(topic)
            yield item

    monkeypatch.setattr(DriveReader, "_messages", counted)
    index = index_mcap_drives(fleet / "drives", DatasetConfig(kind="mcap", trusted=str(fleet / "trusted")),
                              FleetConfig(), 0)
    read.clear()
    first = [f for f in index.frames if f.sequence == "car_0/drive_00"]
    _, _, last_points, _ = read_mcap_frame(first[-1])  # a frame late in the drive first, then all in order
    for frame in first:
        read_mcap_frame(frame)
    # the log times once per topic (2 x 12 records), then each frame's own message: not every message before it
    assert len(read) <= 2 * len(first) + 2 * (len(first) + 1), len(read)
    with DriveReader(first[-1].scan_path) as fresh:  # the same frame as a reader reading from the drive's start
        cloud = next(fresh.clouds(first[-1].mcap.lidar_topic, [first[-1].mcap.scan]))
    np.testing.assert_array_equal(last_points[:, :3], cloud.xyz)
    oldest = _open_drives[str(first[0].scan_path)]
    for frame in {f.sequence: f for f in index.frames}.values():
        read_mcap_frame(frame)
    assert len(_open_drives) == KEEP_OPEN and oldest._file.closed  # the least recent drive was closed
    for reader in _open_drives.values():
        reader.close()
    _open_drives.clear()


def test_the_trusted_files_contents_key_the_store_and_the_drift_setting_does_not(fleet, tmp_path):
    trusted = tmp_path / "trusted"
    trusted.mkdir()
    (trusted / "car_0.yaml").write_text("T_cam_lidar: [[1, 0, 0, 0.05], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n")
    before = trusted_digest(trusted)
    (trusted / "car_0.yaml").write_text("T_cam_lidar: [[1, 0, 0, 0.06], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n")
    assert trusted_digest(trusted)["sha256"] != before["sha256"]  # the same size, another extrinsic

    def key(*overrides: str) -> dict:
        config = load_config(find_config("tiny"), ("dataset.kind=mcap", f"dataset.root={fleet / 'drives'}",
                                                   f"dataset.trusted={trusted}", *overrides))
        return ingest_specs(config)[0].config

    assert key("calibrate.fleet.drift_sigmas=5") == key() != key("calibrate.fleet.vehicle_from=topic")
    assert key("calibrate.fleet.metadata_key=car") == key()  # read only when vehicle_from is metadata
    assert "lidar_topic" not in key()["dataset"] and key("dataset.lidar_topic=/points")["dataset"]["lidar_topic"]


def test_a_drive_without_a_vehicle_id_or_a_camera_topic_it_lacks_is_a_one_line_error(fleet, tmp_path, capsys):
    def error(*overrides: str) -> str:
        with pytest.raises(SystemExit):
            main([*NETWORK, "--workdir", str(tmp_path), *_drives_options(fleet),
                  *[a for o in overrides for a in ("--set", o)], "ingest"])
        return [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")][0]

    drive = fleet / "drives" / "car_0" / "drive_00.mcap"
    assert error("calibrate.fleet.vehicle_from=topic") == (
        f"error: {drive}: no vehicle id (calibrate.fleet.vehicle_from: topic), so no file of dataset.trusted "
        f"{fleet / 'trusted'} can be picked for it")
    assert error("dataset.image_topic=/nope").startswith(f"error: {drive}: no topic '/nope' (expected a ")


@pytest.mark.slow
def test_a_model_fine_tuned_on_the_drives_beats_the_one_it_started_from_on_held_out_drives(fleet, tmp_path):
    torch.manual_seed(0)
    base = tmp_path / "rellis"  # the start: the synthetic RELLIS-3D world, a short training
    main([*NETWORK, "--workdir", str(base), "--set", "synth.sequences=10", "--set", "synth.drives=0",
          "--set", RANGE % 2, "train", "--all-stages"])
    start = _entry(base, "train") / "model.pt"
    work = tmp_path / "fleet"
    tune = [*NETWORK, "--workdir", str(work), *_drives_options(fleet), "--set", RANGE % 24,
            "--set", f"train.init_weights={start}"]
    main([*tune, "evaluate"])
    config = load_config(find_config("tiny"), [tune[i + 1] for i, a in enumerate(tune) if a == "--set"])
    inputs = NetworkInputs(_entry(work, "precompute") / INPUTS)
    source = store.open_store(_entry(work, "ingest") / "store.zarr")
    cpu = torch.device("cpu")

    def test_error(model_file: Path) -> float:
        model = load_model(model_file, cpu).network
        metrics = evaluate_models(inputs, source, list(config.stages), [model], config.precompute, 8)
        return metrics["single"]["r"]["model"]["mean_rotation_deg"]

    tuned = _entry(work, "train") / "model.pt"
    tuned_error, start_error = test_error(tuned), test_error(start)
    assert tuned_error < 0.95 * start_error, (tuned_error, start_error)  # measured 2.37 against 2.58 deg
