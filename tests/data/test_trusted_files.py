"""``dataset.trusted`` as a folder of ``VEHICLE.yaml`` files: the vehicle id read from a drive picks a file inside the
folder and nothing else (ids that leave it, empty or over-long ids, links out of it and two files for one vehicle are
refused in one line), and the ingest manifest records the file each vehicle's drives used."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.cli import main
from pipeline.config import DatasetConfig, FleetConfig
from pipeline.data.mcap_dataset import index_mcap_drives, trusted_extrinsic, trusted_file
from pipeline.data.vehicles import VehicleIdError, checked_vehicle_id
from pipeline.errors import InputError
from tests.calibrate.drives import rewrite_drive

METADATA = FleetConfig(vehicle_from="metadata")
T = np.eye(4)
T[0, 3] = 0.05


def _trusted(folder: Path, *names: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        (folder / name).write_text(yaml.safe_dump({"T_cam_lidar": T.tolist()}))
    return folder


@pytest.mark.parametrize("vehicle,says", [
    ("../../secret", "holds '/'"), ("/etc/passwd", "holds '/'"), ("a\\b", "holds '\\\\'"), ("..", "holds '..'"),
    ("x..y", "holds '..'"), ("nul\0id", "holds NUL"), ("", "is empty"),
    ("v" * 5000, "is 5000 bytes long \\(at most 255\\)"), ("é" * 128, "is 256 bytes long")])
def test_ids_that_cannot_name_a_file_in_the_folder_are_refused(vehicle: str, says: str) -> None:
    with pytest.raises(VehicleIdError, match=rf"^drive\.mcap: the vehicle id (.* )?{says}"):
        checked_vehicle_id(vehicle, "drive.mcap")


def test_plain_ids_pass_unchanged() -> None:
    for vehicle in ("truck_07", "VIN 1HGCM82633A004352", "é" * 127, "a.b", "v" * 255):
        assert checked_vehicle_id(vehicle, "d") == vehicle


def test_a_traversal_id_never_reads_outside_the_folder(tmp_path: Path) -> None:
    trusted = _trusted(tmp_path / "trusted", "car.yaml")
    _trusted(tmp_path, "secret.yaml")  # what ../secret would have read
    with pytest.raises(VehicleIdError, match=r"holds '/'"):
        trusted_file(trusted, "../secret", Path("d.mcap"))
    assert trusted_file(trusted, "car", Path("d.mcap")) == trusted / "car.yaml"


def test_a_link_out_of_the_folder_is_refused_and_one_inside_is_read(tmp_path: Path) -> None:
    trusted = _trusted(tmp_path / "trusted", "car.yaml")
    _trusted(tmp_path / "elsewhere", "outside.yaml")
    (trusted / "truck.yaml").symlink_to(tmp_path / "elsewhere" / "outside.yaml")
    (trusted / "van.yaml").symlink_to(trusted / "car.yaml")
    with pytest.raises(InputError, match=rf"^dataset.trusted: {trusted / 'truck.yaml'} links to a file outside "
                                         rf"{trusted}: refused"):
        trusted_file(trusted, "truck", Path("d.mcap"))
    assert trusted_file(trusted, "van", Path("d.mcap")) == trusted / "van.yaml"


def test_two_files_for_one_vehicle_are_an_ambiguity_not_a_choice(tmp_path: Path) -> None:
    trusted = _trusted(tmp_path / "trusted", "truck_07.yaml", "truck_07.json")
    with pytest.raises(InputError, match=r"holds truck_07\.yaml and truck_07\.json for vehicle 'truck_07': keep one$"):
        trusted_file(trusted, "truck_07", Path("d.mcap"))


@pytest.fixture(scope="module")
def metadata_drives(drive, tmp_path_factory) -> Path:
    """Copies of the synthetic drive naming their vehicle in MCAP metadata: a good one and hostile ones."""
    root = tmp_path_factory.mktemp("metadata_drives")
    for name, vehicle in (("good", "car"), ("dotdot", "../../etc/x"), ("long", "v" * 5000), ("empty", "")):
        (root / name).mkdir()
        rewrite_drive(drive[0], root / name / "drive.mcap", metadata={"vehicle": vehicle})
    return root


@pytest.mark.parametrize("name,says", [("dotdot", "holds '/'"), ("long", "is 5000 bytes long"),
                                       ("empty", "is empty")])
def test_a_drive_with_a_hostile_vehicle_id_is_refused_naming_it(metadata_drives: Path, tmp_path: Path, name: str,
                                                                says: str) -> None:
    trusted = _trusted(tmp_path / "trusted", "car.yaml", ".yaml")
    dataset = DatasetConfig(kind="mcap", trusted=str(trusted))
    with pytest.raises(VehicleIdError, match=rf"^{metadata_drives / name / 'drive.mcap'}: the vehicle id (.* )?{says}"):
        index_mcap_drives(metadata_drives / name, dataset, METADATA, 0)


def test_the_ingest_manifest_records_the_trusted_file_each_vehicle_used(metadata_drives: Path, tmp_path: Path,
                                                                      capsys) -> None:
    trusted = _trusted(tmp_path / "trusted", "car.yaml")
    code = main(["--workdir", str(tmp_path / "work"), "--config", "tiny", "--set", "ingest.jobs=1",
                 "--set", "dataset.kind=mcap", "--set", f"dataset.root={metadata_drives / 'good'}",
                 "--set", f"dataset.trusted={trusted}", "--set", "calibrate.fleet.vehicle_from=metadata", "ingest"])
    assert code in (0, None), capsys.readouterr()
    manifest = json.loads(next((tmp_path / "work" / "ingest").glob("*/manifest.json")).read_text())
    assert manifest["result"]["trusted"] == [{
        "vehicle": "car", "file": str((trusted / "car.yaml").resolve()), "drives": 1,
        "sha256": hashlib.sha256((trusted / "car.yaml").read_bytes()).hexdigest()}]


def _report(accepted, form: str) -> str:
    report = {"schema_version": 3, "result": {"T_cam_lidar": T.tolist()}, "quality": accepted}
    return json.dumps(report) if form == "json" else yaml.safe_dump(report)


@pytest.mark.parametrize("suffix", [".json", ".yaml", ".yml"])
@pytest.mark.parametrize("quality", [{"accepted": False}, "yes", {"accepted": "yes"}, None, {}])
def test_a_report_that_was_not_accepted_is_never_trusted_in_any_form(tmp_path: Path, suffix: str, quality) -> None:
    path = tmp_path / f"car{suffix}"
    path.write_text(_report(quality, "json" if suffix == ".json" else "yaml"))
    with pytest.raises(InputError, match=rf"^dataset.trusted: {path}: a report whose result was not accepted "
                                         r"\(quality.accepted is not true\); trust an accepted one$"):
        trusted_extrinsic(path)


@pytest.mark.parametrize("suffix", [".json", ".yaml"])
def test_an_accepted_report_is_trusted(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"car{suffix}"
    path.write_text(_report({"accepted": True}, "json" if suffix == ".json" else "yaml"))
    np.testing.assert_array_equal(trusted_extrinsic(path), T)
