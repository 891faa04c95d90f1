"""``summary.html`` of a batch, rendered by a real headless browser: its tables fill and its images decode."""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import replace

import pytest

from pipeline.calibrate.batch import calibrate_batch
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
