"""``summary.html`` of a batch, rendered by a real headless browser: its tables fill and its images decode; hostile
file names, vehicle ids, topics, frame ids and error texts are text on it, never markup."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from dataclasses import replace
from html.parser import HTMLParser
from pathlib import Path

import pytest

from pipeline.calibrate.batch import calibrate_batch
from pipeline.calibrate.summary_page import COUNT_IMAGES, write_summary_page
from pipeline.calibrate.user_inputs import DriveOptions
from tests.calibrate.drives import SETTINGS

BROWSERS = ("chromium", "chromium-browser", "google-chrome")


def _browser() -> str:
    for name in BROWSERS:
        if shutil.which(name):
            return shutil.which(name)
    pytest.skip("no headless browser: `apt-get install chromium` (Debian) to render summary.html in this test")


def test_the_batch_page_loads_its_tables_and_images_in_a_headless_browser(drive, models, tmp_path):
    path, _ = drive
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    (tmp_path / "truck_07").mkdir()
    shutil.copy(path, tmp_path / "truck_07" / "drive_00.mcap")
    summary = calibrate_batch([tmp_path / "truck_07" / "drive_00.mcap", bad], tmp_path / "out",
                              sorted(models.rglob("model.pt")), replace(SETTINGS, jobs=1), DriveOptions())
    page = tmp_path / "out" / "summary.html"
    assert page.is_file() and summary["fleet"]["vehicles"]["truck_07"]["drives"] == 1
    text = page.read_text()
    assert "src=\"file:" not in text and "http" not in text  # self-contained: nothing to fetch
    images = text.count("<img ")
    overlays = (tmp_path / "out" / "drive_00" / "report.json").read_text().count("_overlay_")
    assert images == len(list((tmp_path / "out" / "drive_00").glob("*.png"))) > 0 and overlays > 0
    browser = _browser()
    done = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu", "--virtual-time-budget=5000",
                           "--dump-dom", page.as_uri()], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    dom = done.stdout
    loaded = re.search(r'<body data-images-loaded="(\d+)"', dom)
    assert loaded is not None and int(loaded.group(1)) == images  # every thumbnail decoded
    drives_table = dom.split('<table id="drives">')[1].split("</table>")[0]
    assert drives_table.count("<tr>") == 3  # the header, the calibrated drive and the failed one
    assert "truck_07" in drives_table and "failed" in drives_table and str(bad) in drives_table
    assert dom.count("<svg") == 6 and "drive_00" in dom  # the vehicle's six axes over time


# what a hostile file name, vehicle id, topic, frame id or error text could try; a file name cannot hold "/"
HOSTILE = "\"'><script>alert(1)</script><img src=x onerror=alert(2)>"
HOSTILE_NAME = "\"'><script>alert(1)<img src=x onerror=alert(2)>"


class _Page(HTMLParser):
    """The tags (with their attributes), the text and the scripts of a page, as a browser's tokenizer reads them."""

    def __init__(self, page: str) -> None:
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict]] = []
        self.text: list[str] = []
        self.scripts: list[str] = []
        self._in_script = False
        self.feed(page)
        self.close()

    def handle_starttag(self, tag: str, attrs: list) -> None:
        self.tags.append((tag, dict(attrs)))
        self._in_script = tag == "script"

    def handle_endtag(self, tag: str) -> None:
        self._in_script = False

    def handle_data(self, data: str) -> None:
        (self.scripts if self._in_script else self.text).append(data)


def _assert_inert(page: str, shown: list[str]) -> _Page:
    """One script, the page's own; no event-handler attribute; images only embedded; each of ``shown`` as text."""
    parsed = _Page(page)
    assert [tag for tag, _ in parsed.tags].count("script") == 1 and page.count("<script") == 1
    assert COUNT_IMAGES in page and len(parsed.scripts) == 1 and parsed.scripts[0] in COUNT_IMAGES
    assert not [(tag, name) for tag, attrs in parsed.tags for name in attrs if name.startswith("on")]
    assert all(attrs["src"].startswith("data:image/jpeg;base64,") for tag, attrs in parsed.tags if tag == "img")
    text = "".join(parsed.text)
    for value in shown:
        assert value in text, value
    return parsed


def _overlay(path: Path) -> None:
    import cv2
    import numpy as np

    assert cv2.imwrite(str(path), np.full((20, 40, 3), 128, np.uint8))


def test_hostile_names_ids_topics_frames_and_errors_are_text_on_the_page(tmp_path):
    folder = tmp_path / "out" / "d"
    folder.mkdir(parents=True)
    overlay = f"{HOSTILE_NAME}_overlay_0.png"
    _overlay(folder / overlay)
    axes = {"spread_translation_cm": [0.1, None, 0.3], "spread_rotation_deg": [0.01, 0.02, None],
            "held_axes": [f"y ({HOSTILE})"]}
    (folder / "report.json").write_text(json.dumps({
        "correction": {"translation_cm": [1.0, 2.0, 3.0], "rotation_deg": [0.1, 0.2, 0.3]}, "uncertainty": axes,
        "overlays": [overlay]}))
    drive, vehicle = f"logs/{HOSTILE_NAME}.mcap", f"/{HOSTILE}/velodyne"
    error = f"{drive}: no /tf_static path from frame '{HOSTILE}' to topic {HOSTILE}'s frame"
    offset = {"translation_cm": [0.0] * 3, "rotation_deg": [0.0] * 3}
    timeline = [{"drive": drive, "start_ns": 10**18 + k, "accepted": True, "offset": offset, "moved": offset,
                 "drift": k == 1, "drift_axes": ["x"] if k else []} for k in range(2)]
    summary = {"drives": 2, "succeeded": 1, "failed": 1, "accepted": 1, "results": [
        {"drive": drive, "status": "ok", "report": "d/report.json", "vehicle": vehicle, "accepted": True},
        {"drive": f"{HOSTILE_NAME}.mcap", "status": "failed", "vehicle": vehicle, "error": error}],
        "fleet": {"vehicles": {vehicle: {"drives": 2, "accepted": 2, "drifts": 1, "timeline": timeline,
                                         "spread": {"translation_cm": [0.0] * 3, "rotation_deg": [0.0] * 3}}}}}
    page = write_summary_page(tmp_path / "out", summary).read_text()
    assert HOSTILE not in page and HOSTILE_NAME not in page
    parsed = _assert_inert(page, [f"{HOSTILE_NAME}.mcap", vehicle, error, f"y ({HOSTILE})"])
    assert [attrs["alt"] for tag, attrs in parsed.tags if tag == "img"] == [overlay]


def test_a_batch_of_hostile_file_names_gives_an_inert_page(drive, models, tmp_path):
    vehicle = tmp_path / f"truck{HOSTILE_NAME}"
    vehicle.mkdir()
    good = Path(shutil.copy(drive[0], vehicle / f"{HOSTILE_NAME}.mcap"))
    bad = vehicle / f"bad{HOSTILE_NAME}.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    summary = calibrate_batch([good, bad], tmp_path / "out", sorted(models.rglob("model.pt")),
                              replace(SETTINGS, jobs=1), DriveOptions())
    assert [r["status"] for r in summary["results"]] == ["ok", "failed"] and str(bad) in summary["results"][1]["error"]
    page = (tmp_path / "out" / "summary.html").read_text()
    assert HOSTILE_NAME not in page
    parsed = _assert_inert(page, [good.name, bad.name, vehicle.name, summary["results"][1]["error"]])
    assert len([tag for tag, _ in parsed.tags if tag == "img"]) == len(list((tmp_path / "out").rglob("*.png"))) > 0
