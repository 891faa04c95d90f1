"""Torch files are read with ``weights_only=True``: a model file, a checkpoint or ``train.init_weights`` that holds a
pickled object is refused in one line and its code never runs (``calibrate --models``, ``status``, the model bytes a
batch worker receives, a resumed training), and every file calibpipe writes reads back that way."""

from __future__ import annotations

import ast
import hashlib
import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.learn.model_file import ModelFileError, load_model, model_file_digest, plain_values, read_torch_file

REPO = Path(__file__).resolve().parents[2]
CPU = torch.device("cpu")


class _Payload:
    """Unpickling this creates ``marker``: what a hostile model file would do instead."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _payload_file(path: Path, marker: Path, template: Path | None = None) -> Path:
    """A torch file whose ``model`` entry runs code when loaded with ``weights_only=False`` (the rest of a real
    model file's keys around it when ``template`` is given)."""
    state = torch.load(template, weights_only=True) if template is not None else {}
    torch.save({**state, "model": _Payload(marker)}, path)
    return path


def test_the_payload_would_run_code_with_weights_only_off(tmp_path: Path) -> None:
    """The attack the tests below refuse is real: loaded the old way, the file creates its marker."""
    marker = tmp_path / "ran"
    path = _payload_file(tmp_path / "model.pt", marker)
    torch.load(path, weights_only=False)
    assert marker.exists()


def test_a_model_file_holding_code_is_refused_and_nothing_runs(models: Path, tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    path = _payload_file(tmp_path / "model.pt", marker, next(models.rglob("model.pt")))
    expected = (rf"^{path}: refused: it holds Python objects beyond tensors and plain values, which could run code "
                r"when loaded \(a calibpipe model file holds none\)$")
    with pytest.raises(ModelFileError, match=expected):
        load_model(path, CPU)
    with pytest.raises(ModelFileError, match=r"^worker/model\.pt: refused: "):  # the bytes a batch worker receives
        load_model("worker/model.pt", CPU, path.read_bytes())
    with pytest.raises(ModelFileError, match=rf"^{path}: refused: .*\(a calibpipe training checkpoint holds none\)$"):
        read_torch_file(path, what="training checkpoint")
    assert not marker.exists()


def test_files_that_are_not_torch_files_name_the_file(tmp_path: Path) -> None:
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model" * 10)
    with pytest.raises(ModelFileError, match=rf"^{junk}: not a calibpipe model file \(\w+\)$"):
        read_torch_file(junk)
    with pytest.raises(ModelFileError, match=rf"^{tmp_path / 'none.pt'}: no such model file$"):
        read_torch_file(tmp_path / "none.pt")


def test_numpy_values_are_written_as_plain_python(tmp_path: Path) -> None:
    """numpy scalars do not load with weights_only=True; what calibpipe writes goes through plain_values."""
    value = {"a": np.float64(1.5), "b": [np.int64(3), (np.float32(0.25),)], "c": np.arange(3), "t": torch.ones(2)}
    plain = plain_values(value)
    assert plain["a"] == 1.5 and type(plain["a"]) is float and type(plain["b"][0]) is int
    assert plain["b"][1] == (0.25,) and plain["c"] == [0, 1, 2] and plain["t"] is value["t"]
    buffer = io.BytesIO()
    torch.save(plain, buffer)
    assert torch.load(io.BytesIO(buffer.getvalue()), weights_only=True)["a"] == 1.5


def test_the_init_weights_key_is_the_files_digest_without_loading_it(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    path = _payload_file(tmp_path / "model.pt", marker)
    digest = model_file_digest(path)
    assert digest == {"init_weights": str(path.resolve()), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    assert not marker.exists()
    with pytest.raises(ModelFileError, match=r"nowhere\.pt: no such model file$"):
        model_file_digest(tmp_path / "nowhere.pt")


def _cli(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "CALIBPIPE_QUIET": "1"}
    return subprocess.run([sys.executable, "-m", "pipeline", "--workdir", "work", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def test_status_with_a_hostile_init_weights_loads_nothing(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    path = _payload_file(tmp_path / "model.pt", marker)
    done = _cli(tmp_path, "--config", "tiny", "--set", f"train.init_weights={path}", "status", "--keys")
    assert done.returncode == 0, done.stderr
    assert "train." in done.stdout and not marker.exists()


def test_calibrate_with_a_hostile_model_folder_refuses_it_in_one_line(models: Path, drive, tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    folder = tmp_path / "models"
    folder.mkdir()
    path = _payload_file(folder / "model.pt", marker, next(models.rglob("model.pt")))
    done = _cli(tmp_path, "--config", "tiny", "calibrate", str(drive[0]), "--models", str(folder),
                "--out", str(tmp_path / "report.json"))
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f"error: {path}: refused: it holds Python objects beyond tensors and plain values, which could run code when "
        "loaded (a calibpipe model file holds none)"]
    assert not marker.exists() and not (tmp_path / "report.json").exists()


def _torch_load_calls(root: Path) -> list[tuple[str, int, bool]]:
    """Every ``torch.load(...)`` call below ``root``: (file, line, whether it passes ``weights_only=True``)."""
    found = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "load"
                    and isinstance(node.func.value, ast.Name) and node.func.value.id == "torch"):
                safe = any(k.arg == "weights_only" and isinstance(k.value, ast.Constant) and k.value.value is True
                           for k in node.keywords)
                found.append((str(path.relative_to(REPO)), node.lineno, safe))
    return found


def test_every_torch_load_in_the_product_is_weights_only() -> None:
    calls = _torch_load_calls(REPO / "pipeline") + _torch_load_calls(REPO / "stages")
    assert calls, "no torch.load found: the scan is broken"
    assert [c for c in calls if not c[2]] == []
    sources = "".join(p.read_text() for root in ("pipeline", "stages") for p in (REPO / root).rglob("*.py"))
    assert "weights_only=False" not in sources
