"""A batch seen per vehicle: drives grouped by vehicle, ordered by time, each accepted result judged against the
vehicle's earlier ones.

Vehicle ids are read as :func:`pipeline.data.vehicles.vehicle_of` reads them; a drive without one is grouped
under ``null`` and listed in ``unassigned``.

Conventions: a result is compared with another as the report's correction is read (:mod:`.report`): ``Delta =
T_b @ inv(T_a)``, a transform of the camera frame, as x, y, z in cm and roll, pitch, yaw in degrees about the camera
axes. Per vehicle, every accepted result is read as its offset from the vehicle's first accepted result (time order:
the drive's first message, ``drive.start_ns``); ``spread`` is the standard deviation of those offsets per axis
(``null`` with fewer than two). Drift: the accepted results since the last flag form a *segment*; a new result is
compared with the mean of its segment and flagged (``drift``, with ``drift_axes``) when, on some axis, it is farther
than ``calibrate.fleet.drift_sigmas`` times ``sqrt(own^2 + segment^2)``, where ``own`` is the drive's own uncertainty
on that axis (the report's ``spread_*``; an axis it holds is not judged) and ``segment`` the sample standard deviation
of the segment (as ``spread``; 0 with one result). A flagged result starts a new segment, so a vehicle whose mounting
changed once is flagged once. Results that were not accepted are listed, never judged, and never join a segment.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.calibrate.report import correction_section
from pipeline.config import FleetConfig
from pipeline.core.geometry import AXES

__all__ = ["fleet_section"]


def _offset(T_first: np.ndarray, T: np.ndarray) -> np.ndarray:
    c = correction_section(T_first, T)
    return np.array(c["translation_cm"] + c["rotation_deg"])


def _own_spread(uncertainty: dict) -> list[float | None]:
    return list(uncertainty["spread_translation_cm"]) + list(uncertainty["spread_rotation_deg"])


def _axes(values: np.ndarray | None) -> dict | None:
    if values is None:
        return None
    return {"translation_cm": [float(v) for v in values[:3]], "rotation_deg": [float(v) for v in values[3:]]}


def _vehicle(entries: list[dict], drift_sigmas: float) -> dict:
    entries = sorted(entries, key=lambda e: (e["start_ns"], e["drive"]))
    accepted = [e for e in entries if e["accepted"]]
    first = np.asarray(accepted[0]["T_cam_lidar"]) if accepted else None
    segment: list[np.ndarray] = []
    offsets: list[np.ndarray] = []
    timeline = []
    for e in entries:
        row = {"drive": e["drive"], "start_ns": e["start_ns"], "accepted": e["accepted"], "offset": None,
               "moved": None, "drift": False, "drift_axes": []}
        if e["accepted"]:
            offset = _offset(first, np.asarray(e["T_cam_lidar"]))
            row["offset"] = _axes(offset)
            if segment:
                reference = np.mean(segment, axis=0)
                spread = np.std(segment, axis=0, ddof=1) if len(segment) > 1 else np.zeros(6)
                moved = offset - reference
                row["moved"] = _axes(moved)
                for i, (axis, own) in enumerate(zip(AXES, _own_spread(e["uncertainty"]))):
                    sigma = math.hypot(own, spread[i]) if own is not None else 0.0
                    if sigma > 0 and abs(moved[i]) > drift_sigmas * sigma:
                        row["drift_axes"].append(axis)
                row["drift"] = bool(row["drift_axes"])
            segment = [offset] if row["drift"] else [*segment, offset]
            offsets.append(offset)
        timeline.append(row)
    spread = _axes(np.std(offsets, axis=0, ddof=1)) if len(offsets) > 1 else None
    return {"drives": len(entries), "accepted": len(accepted), "spread": spread,
            "drifts": sum(r["drift"] for r in timeline), "timeline": timeline}


def fleet_section(rows: list[dict], reports: list[dict | None], vehicles: list[str | None],
                  settings: FleetConfig, vehicle_from: str | None = None) -> dict:
    """``vehicles`` (by id, sorted: each with its time-ordered ``timeline``, ``spread`` and ``drifts``) and
    ``unassigned`` (drives without a vehicle id) of a batch's summary, from its result rows, each drive's report
    (``None`` where it failed) and vehicle id; ``vehicle_from`` says where the ids came from (default
    ``settings.vehicle_from``; ``"given"`` where the caller named them)."""
    groups: dict[str, list[dict]] = {}
    unassigned = []
    for row, report, vehicle in zip(rows, reports, vehicles):
        if report is None:
            continue
        if vehicle is None:
            unassigned.append(row["drive"])
            continue
        groups.setdefault(vehicle, []).append({
            "drive": row["drive"], "start_ns": report["drive"]["start_ns"], "accepted": bool(row["accepted"]),
            "T_cam_lidar": report["result"]["T_cam_lidar"], "uncertainty": report["uncertainty"]})
    return {"vehicle_from": vehicle_from or settings.vehicle_from, "drift_sigmas": settings.drift_sigmas,
            "vehicles": {v: _vehicle(entries, settings.drift_sigmas) for v, entries in sorted(groups.items())},
            "unassigned": unassigned}
