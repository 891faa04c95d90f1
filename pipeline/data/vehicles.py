"""Vehicle ids: the names a fleet's drives are grouped by (:mod:`pipeline.calibrate.fleet`), which also name files
(``dataset.trusted/VEHICLE.yaml``, :mod:`pipeline.data.mcap_dataset`).

Vehicle id (``calibrate.fleet.vehicle_from``): ``folder``, the name of the folder holding the drive; ``topic``, the
first component of the drive's LiDAR topic (``/truck_07/velodyne_points`` -> ``truck_07``); ``metadata``, the value of
``calibrate.fleet.metadata_key`` in the drive's MCAP metadata records (the first record that has it).

An id is untrusted text. :func:`checked_vehicle_id` accepts an id only when it can name a file inside a folder and
nothing else: not empty, at most :data:`MAX_VEHICLE_ID_BYTES` bytes of UTF-8, and free of ``/``, ``\\``, ``..`` and
NUL.
"""

from __future__ import annotations

from pathlib import Path

from mcap.reader import make_reader

from pipeline.config import FleetConfig
from pipeline.errors import InputError

__all__ = ["MAX_VEHICLE_ID_BYTES", "VehicleIdError", "checked_vehicle_id", "vehicle_of"]

MAX_VEHICLE_ID_BYTES = 255  # the longest file name most file systems allow


class VehicleIdError(InputError):
    """A vehicle id that cannot name a file inside a folder."""


def _preview(vehicle: str, limit: int = 40) -> str:
    shown = vehicle if len(vehicle) <= limit else f"{vehicle[:limit]}..."
    return repr(shown)


def checked_vehicle_id(vehicle: str, where: str) -> str:
    """``vehicle`` unchanged when it is a usable id, else :class:`VehicleIdError` in one line starting with
    ``where`` (the drive or option it came from) and saying what an id may not hold."""
    if not isinstance(vehicle, str) or vehicle == "":
        raise VehicleIdError(f"{where}: the vehicle id is empty")
    size = len(vehicle.encode("utf-8", "surrogatepass"))
    if size > MAX_VEHICLE_ID_BYTES:
        raise VehicleIdError(f"{where}: the vehicle id {_preview(vehicle)} is {size} bytes long (at most "
                             f"{MAX_VEHICLE_ID_BYTES})")
    for bad, name in (("/", "'/'"), ("\\", "'\\'"), ("..", "'..'"), ("\0", "NUL")):
        if bad in vehicle:
            raise VehicleIdError(f"{where}: the vehicle id {_preview(vehicle)} holds {name} (an id names a file "
                                 "inside a folder: no path separators, '..' or NUL)")
    return vehicle


def vehicle_of(drive: Path, lidar_topic: str | None, settings: FleetConfig) -> str | None:
    """The vehicle id of ``drive`` under ``settings.vehicle_from`` (``None`` when the drive does not name one)."""
    if settings.vehicle_from == "folder":
        return drive.absolute().parent.name or None
    if settings.vehicle_from == "topic":
        parts = [p for p in (lidar_topic or "").split("/") if p]
        return parts[0] if len(parts) > 1 else None
    with open(drive, "rb") as f:
        for record in make_reader(f).iter_metadata():
            if settings.metadata_key in record.metadata:
                return record.metadata[settings.metadata_key]
    return None
