"""The distribution: every package is listed in pyproject.toml, and a wheel installed outside the checkout finds its
presets (``calibpipe --config tiny`` from an empty directory)."""

from __future__ import annotations

import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest
import tomllib

from pipeline.config import dump_yaml, load_config

REPO = Path(__file__).resolve().parents[1]


def test_pyproject_lists_every_package() -> None:
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(REPO).parts) for top in ("pipeline", "stages")
             for p in (REPO / top).rglob("__init__.py")}
    assert listed == found | {"pipeline.presets"}


@pytest.mark.slow
def test_a_wheel_installed_outside_the_checkout_has_the_presets(tmp_path: Path) -> None:
    pytest.importorskip("setuptools", minversion="64")
    source = tmp_path / "source"  # build from a copy: setuptools writes build/ beside the sources
    for name in ("pipeline", "stages", "configs"):
        shutil.copytree(REPO / name, source / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, source / name)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(tmp_path / "dist"), str(source)],
                   check=True, capture_output=True, timeout=300)
    fresh = tmp_path / "fresh"
    venv.create(fresh, with_pip=False)
    python = fresh / "bin" / "python"
    site = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               check=True, capture_output=True, text=True).stdout.strip())
    (site / "test-venv.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")  # torch, numpy, ... of this venv
    wheel = next((tmp_path / "dist").glob("calibpipe-*.whl"))
    subprocess.run([*pip, "--python", str(python), "install", "--no-deps", str(wheel)], check=True,
                   capture_output=True, timeout=300)
    empty = tmp_path / "empty"
    empty.mkdir()
    shown = subprocess.run([str(fresh / "bin" / "calibpipe"), "--config", "tiny", "config", "show"], cwd=empty,
                           capture_output=True, text=True, timeout=120)
    assert shown.returncode == 0, shown.stderr
    assert shown.stdout == dump_yaml(load_config(REPO / "configs" / "tiny.yaml"))
    where = subprocess.run([str(python), "-c", "import pipeline; print(pipeline.__file__)"], cwd=empty,
                           capture_output=True, text=True, check=True).stdout
    assert where.startswith(str(site))  # the wheel's package, not the checkout's
    table = subprocess.run([str(python), "-c", "from pipeline.workflow.paper_figures import paper_table; "
                            "print(paper_table('chain').find('MPSCL').figures['x'])"], cwd=empty,
                           capture_output=True, text=True, timeout=120)
    assert table.stdout.strip() == "0.23", table.stderr  # the paper's figures ship with the wheel
