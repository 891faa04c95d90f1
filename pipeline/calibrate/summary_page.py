"""``summary.html``: one static, self-contained page for a batch, beside ``summary.json``.

Per drive: its vehicle, status, acceptance, correction (x, y, z in cm, roll, pitch, yaw in degrees: the report's
``correction``, camera frame), uncertainty (the report's ``spread_*``), held axes and the overlay thumbnails (each
overlay downscaled to 480 px wide, embedded as a JPEG data URI, so the page opens from anywhere without its folder).
Per vehicle: one small SVG plot per axis of the accepted results' offsets from the vehicle's first (``fleet`` in the
summary, :mod:`.fleet`) against the drive's start time, drifted results in red. No script loads anything: the page's
only script counts the images that decoded into ``data-images-loaded`` on ``<body>`` (what the browser test reads).
"""

from __future__ import annotations

import base64
import datetime as dt
import html
import json
from pathlib import Path

import cv2
import numpy as np

from pipeline.core.atomic_files import write_text_atomic
from pipeline.core.geometry import AXES

__all__ = ["PAGE", "write_summary_page"]

PAGE = "summary.html"
THUMB_WIDTH = 480
UNITS = ("cm", "cm", "cm", "°", "°", "°")
STYLE = """body{font-family:sans-serif;margin:1.5em;color:#222}table{border-collapse:collapse;margin:.5em 0 1.5em}
td,th{border:1px solid #ccc;padding:.25em .5em;text-align:right;vertical-align:top}th{background:#f3f3f3}
td.name{text-align:left}.yes{color:#060}.no{color:#a00}img{height:90px;margin:2px}svg{margin:4px;background:#fafafa}"""
COUNT_IMAGES = ("<script>window.addEventListener('load',()=>{document.body.dataset.imagesLoaded="
                "[...document.images].filter(i=>i.complete&&i.naturalWidth>0).length});</script>")


def _thumbnail(path: Path) -> str | None:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        return None
    height = max(1, round(image.shape[0] * THUMB_WIDTH / image.shape[1]))
    small = cv2.resize(image, (THUMB_WIDTH, height), interpolation=cv2.INTER_AREA)
    ok, data = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 80])
    return "data:image/jpeg;base64," + base64.b64encode(data.tobytes()).decode() if ok else None


def _number(value: float | None, digits: int = 2) -> str:
    if value is None:
        return "—"
    text = f"{value:.{digits}f}"
    return text[1:] if text.startswith("-") and not text.strip("-0.") else text  # no "-0.00"


def _drive_row(out_dir: Path, row: dict) -> str:
    name = html.escape(Path(row["drive"]).name)
    vehicle = html.escape(str(row.get("vehicle") or "—"))
    if row["status"] != "ok":
        return (f"<tr><td class=name>{name}</td><td class=name>{vehicle}</td><td class=no>failed</td>"
                f"<td class=name colspan=15>{html.escape(row.get('error', ''))}</td></tr>")
    report_path = out_dir / row["report"]
    report = json.loads(report_path.read_text())
    correction = report["correction"]["translation_cm"] + report["correction"]["rotation_deg"]
    spread = report["uncertainty"]["spread_translation_cm"] + report["uncertainty"]["spread_rotation_deg"]
    accepted = "<td class=yes>accepted</td>" if row["accepted"] else "<td class=no>not accepted</td>"
    thumbs = [_thumbnail(report_path.parent / name) for name in report.get("overlays", [])]
    images = "".join(f'<img alt="{html.escape(n)}" src="{t}">' for n, t in zip(report.get("overlays", []), thumbs)
                     if t is not None)
    return (f"<tr><td class=name>{name}</td><td class=name>{vehicle}</td><td>ok</td>{accepted}"
            + "".join(f"<td>{_number(v)}</td>" for v in correction)
            + "".join(f"<td>{_number(v)}</td>" for v in spread)
            + f"<td class=name>{html.escape(', '.join(report['uncertainty']['held_axes']) or '—')}</td>"
            + f"<td class=name>{images}</td></tr>")


def _axis_plot(axis: str, unit: str, points: list[tuple[int, float, bool]]) -> str:
    """An SVG of one axis over time: ``points`` are (start_ns, offset, drift)."""
    width, height, pad = 260, 140, 28
    stamps = [p[0] for p in points]
    times = np.array([(t - min(stamps)) / 1e9 for t in stamps])  # seconds after the first drive
    values = np.array([p[1] for p in points])
    t0, t1 = 0.0, max(times.max(), 1.0)
    low, high = min(values.min(), 0.0), max(values.max(), 0.0)
    high = high if high > low else low + 1

    def x(t: float) -> float:
        return pad + (t - t0) / (t1 - t0) * (width - 2 * pad)

    def y(v: float) -> float:
        return height - pad - (v - low) / (high - low) * (height - 2 * pad)

    line = " ".join(f"{x(t):.1f},{y(v):.1f}" for t, v in zip(times, values))
    dots = "".join(f'<circle cx="{x(t):.1f}" cy="{y(v):.1f}" r="3" fill="{"#c00" if d else "#036"}"/>'
                   for (t, v, d) in zip(times, values, [p[2] for p in points]))
    return (f'<svg width="{width}" height="{height}" role="img" aria-label="{axis} over time">'
            f'<text x="4" y="14" font-size="12">{axis} ({unit}) from the first accepted</text>'
            f'<line x1="{pad}" x2="{width - pad}" y1="{y(0):.1f}" y2="{y(0):.1f}" stroke="#bbb"/>'
            f'<text x="2" y="{y(high) + 4:.1f}" font-size="10">{high:.2f}</text>'
            f'<text x="2" y="{y(low) + 4:.1f}" font-size="10">{low:.2f}</text>'
            f'<text x="{pad}" y="{height - 6}" font-size="10">{_when(min(stamps))}</text>'
            f'<text x="{width - pad}" y="{height - 6}" font-size="10" text-anchor="end">{_when(max(stamps))}</text>'
            f'<polyline points="{line}" fill="none" stroke="#036"/>{dots}</svg>')


def _when(stamp_ns: int) -> str:
    return dt.datetime.fromtimestamp(stamp_ns / 1e9, dt.timezone.utc).strftime("%Y-%m-%d %H:%M")


def _vehicle_block(vehicle: str, entry: dict) -> str:
    judged = [r for r in entry["timeline"] if r["offset"] is not None]
    spread = entry["spread"]
    head = (f"<h3>{html.escape(vehicle)}</h3><p>{entry['drives']} drives, {entry['accepted']} accepted, "
            f"{entry['drifts']} drifted")
    if spread is not None:
        values = spread["translation_cm"] + spread["rotation_deg"]
        head += "; spread " + ", ".join(f"{a} {v:.2f} {u}" for a, v, u in zip(AXES, values, UNITS))
    head += "</p>"
    flagged = [r for r in entry["timeline"] if r["drift"]]
    if flagged:
        head += "<p class=no>drift: " + "; ".join(
            f"{html.escape(Path(r['drive']).name)} ({', '.join(r['drift_axes'])})" for r in flagged) + "</p>"
    if not judged:
        return head
    plots = []
    for i, (axis, unit) in enumerate(zip(AXES, UNITS)):
        key, k = ("translation_cm", i) if i < 3 else ("rotation_deg", i - 3)
        plots.append(_axis_plot(axis, unit, [(r["start_ns"], r["offset"][key][k], r["drift"]) for r in judged]))
    return head + "<div>" + "".join(plots) + "</div>"


def write_summary_page(out_dir: Path, summary: dict) -> Path:
    """Write ``out_dir/summary.html`` for ``summary`` (the batch's ``summary.json``, its reports under ``out_dir``)."""
    columns = ("drive", "vehicle", "status", "result") + tuple(f"{a} ({u})" for a, u in zip(AXES, UNITS)) + tuple(
        f"± {a}" for a in AXES) + ("held", "overlays")
    rows = "".join(_drive_row(out_dir, row) for row in summary["results"])
    vehicles = "".join(_vehicle_block(v, e) for v, e in summary["fleet"]["vehicles"].items())
    made = dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    page = (f"<!DOCTYPE html><html lang=en><head><meta charset=utf-8><title>calibpipe batch</title>"
            f"<style>{STYLE}</style></head><body><h1>Calibration batch</h1>"
            f"<p>{summary['drives']} drives: {summary['succeeded']} calibrated, {summary['failed']} failed, "
            f"{summary['accepted']} accepted (written {made}). Correction: the result against the initial guess, "
            f"camera frame; ±: the result's standard deviation per axis.</p>"
            f"<h2>Drives</h2><table id=drives><tr>" + "".join(f"<th>{html.escape(c)}</th>" for c in columns)
            + f"</tr>{rows}</table><h2>Vehicles</h2><div id=vehicles>{vehicles or '<p>none</p>'}</div>"
            f"{COUNT_IMAGES}</body></html>\n")
    path = out_dir / PAGE
    write_text_atomic(path, page)
    return path
