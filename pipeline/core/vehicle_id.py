"""Vehicle ids: the names a fleet's drives are grouped by, which also name files (``dataset.trusted/VEHICLE.yaml``).

An id comes from a folder name, a topic or a drive's MCAP metadata (:mod:`pipeline.calibrate.fleet`), so it is
untrusted text. :func:`checked_vehicle_id` accepts an id only when it can name a file inside a folder and nothing
else: not empty, at most :data:`MAX_VEHICLE_ID_BYTES` bytes of UTF-8, and free of ``/``, ``\\``, ``..`` and NUL.
"""

from __future__ import annotations

from pipeline.errors import InputError

__all__ = ["MAX_VEHICLE_ID_BYTES", "VehicleIdError", "checked_vehicle_id"]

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
