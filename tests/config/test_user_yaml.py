"""YAML that users give (config files, ``--set`` values, ``--initial``, ``--intrinsics`` and trusted files): alias
bombs, recursive aliases and keys given twice are refused in one line, before anything expands them, and error
messages show a short preview of a value, never the whole of it."""

from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.config import load_config, parse_yaml
from pipeline.core import user_yaml
from pipeline.core.user_yaml import MAX_ALIAS_NODES, YamlRefused, preview
from pipeline.errors import ConfigError
from pipeline.io.calibration_files import InitialGuessError, read_initial_guess

GIB = 1 << 30
BOMB_LINE = "refused: its YAML aliases expand beyond 100,000 nodes"


def alias_bomb(indent: str = "    ", levels: int = 9, width: int = 9) -> str:
    """The "billion laughs": a YAML list of ``levels`` lists, each ``width`` aliases of the one before (9 ** 9 strings
    once expanded, from about 400 bytes)."""
    items = [f"{indent}- &l0 [{', '.join(['x'] * width)}]"]
    items += [f"{indent}- &l{k} [{', '.join([f'*l{k - 1}'] * width)}]" for k in range(1, levels)]
    return "\n".join(items) + "\n"


def run_limited(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """``python ARGS`` with at most 1 GiB of address space, killed (a test failure) after 10 s. OpenCV's worker
    threads are left out: their stacks would not fit the limit, and it says so on stderr."""
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (GIB, GIB))

    return subprocess.run([sys.executable, *args], cwd=cwd, capture_output=True, text=True, timeout=10,
                          preexec_fn=limit, env={**os.environ, "OPENCV_FOR_THREADS_NUM": "1"})


def test_an_alias_bomb_in_a_config_file_is_refused_in_one_line_without_expanding(tmp_path: Path) -> None:
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("train:\n  lr:\n" + alias_bomb())
    assert len(bomb.read_bytes()) < 500
    done = run_limited(["-m", "pipeline", "--config", str(bomb), "config", "show"], tmp_path)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.splitlines() == [f"error: {bomb}: {BOMB_LINE}"]


def test_an_alias_bomb_as_an_initial_file_is_refused_in_one_line(drive, tmp_path: Path) -> None:
    bomb = tmp_path / "initial.yaml"
    bomb.write_text("quaternion_xyzw: [0, 0, 0, 1]\ntranslation:\n" + alias_bomb())
    done = run_limited(["-m", "pipeline", "-q", "calibrate", str(drive[0]), "--no-chain", "--out",
                        str(tmp_path / "r.json"), "--initial", str(bomb)], tmp_path)
    assert done.returncode == 1  # an input file's error, as every --initial error
    assert done.stderr.splitlines() == [f"error: --initial {bomb}: {BOMB_LINE}"]


FLOW_BOMB = "[" + ", ".join(["&l0 [x, x, x, x, x, x, x, x, x]"]
                            + [f"&l{k} [{', '.join([f'*l{k - 1}'] * 9)}]" for k in range(1, 9)]) + "]"
READ_AND_PRINT = """import sys
from pipeline.io.calibration_files import read_initial_guess, read_intrinsics
from pipeline.errors import CalibpipeError
try:
    {call}(sys.argv[1])
except CalibpipeError as exc:
    sys.exit(f"error: {{exc}}")
"""


def test_a_bomb_in_set_intrinsics_and_initial_is_refused(tmp_path: Path) -> None:
    done = run_limited(["-m", "pipeline", "--set", f"train.lr={FLOW_BOMB}", "config", "show"], tmp_path)
    assert done.returncode == 2 and done.stderr.splitlines() == [f"error: --set train.lr: {BOMB_LINE}"]
    path = tmp_path / "camera.yaml"
    path.write_text(f"width: 640\nheight: 480\nK: {FLOW_BOMB}\n")
    done = run_limited(["-c", READ_AND_PRINT.format(call="read_intrinsics"), str(path)], tmp_path)
    assert done.stderr.splitlines() == [f"error: --intrinsics {path}: {BOMB_LINE}"]
    path.write_text(f"T_cam_lidar: {FLOW_BOMB}\n")
    done = run_limited(["-c", READ_AND_PRINT.format(call="read_initial_guess"), str(path)], tmp_path)
    assert done.stderr.splitlines() == [f"error: --initial {path}: {BOMB_LINE}"]


def test_aliases_below_the_limit_still_load(monkeypatch) -> None:
    assert parse_yaml("a: &a [1, 2]\nb: *a\n") == {"a": [1, 2], "b": [1, 2]}
    assert parse_yaml("base: &b {lr: 1}\ntrain: {<<: *b, seed: 2}\n")["train"] == {"lr": 1, "seed": 2}
    wide = parse_yaml("a: &a [" + ", ".join(["x"] * 999) + "]\nb: [" + ", ".join(["*a"] * 99) + "]\n")
    assert len(wide["b"]) == 99 and 99 * 1000 < MAX_ALIAS_NODES
    with pytest.raises(YamlRefused, match="expand beyond 100,000 nodes"):
        parse_yaml("a: &a [" + ", ".join(["x"] * 999) + "]\nb: [" + ", ".join(["*a"] * 101) + "]\n")
    monkeypatch.setattr(user_yaml, "MAX_ALIAS_NODES", 100)
    assert len(parse_yaml("[" + ", ".join(["1"] * 1000) + "]")) == 1000  # a large file without aliases is fine


def test_a_recursive_alias_is_a_one_line_config_error(tmp_path: Path) -> None:
    recursive = "an alias at line 1 refers to the node that holds it (a recursive structure); refused"
    with pytest.raises(ConfigError, match=rf"^--set train\.batch_size: {re.escape(recursive)}$"):
        load_config(None, ["train.batch_size=&a [*a]"])
    done = subprocess.run([sys.executable, "-m", "pipeline", "--set", "train.x=&a [*a]", "config", "show"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stderr.splitlines() == [f"error: --set train.x: {recursive}"]
    path = tmp_path / "loop.yaml"
    path.write_text("train:\n  lr_milestones: &m [1, *m]\n")
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: an alias at line 2 refers to the node that "
                                          r"holds it"):
        load_config(path)
    path.write_text("T_cam_lidar: &m [*m]\n")
    with pytest.raises(InitialGuessError, match="refers to the node that holds it"):
        read_initial_guess(path)


def test_a_key_given_twice_is_an_error_naming_the_key_the_file_and_the_lines(tmp_path: Path) -> None:
    path = tmp_path / "twice.yaml"
    path.write_text("train:\n  lr: 1.0e-3\n  seed: 1\n  lr: 2.0e-3\n")
    with pytest.raises(ConfigError, match=rf'^{re.escape(str(path))}: the key "lr" is given twice \(lines 2 and '
                                          r'4\)$'):
        load_config(path)
    path.write_text("train: {lr: 1.0e-3}\nsynth: {frames: 3}\ntrain: {seed: 2}\n")
    with pytest.raises(ConfigError, match=r'the key "train" is given twice \(lines 1 and 3\)'):
        load_config(path)
    with pytest.raises(ConfigError, match=r'^--set stages\.0: the key "name" is given twice \(lines 1 and 1\)$'):
        load_config(None, ["stages.0={name: a, name: b}"])
    path.write_text("T_cam_lidar: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\nT_cam_lidar: 1\n")
    with pytest.raises(InitialGuessError, match=r'the key "T_cam_lidar" is given twice \(lines 1 and 2\)'):
        read_initial_guess(path)
    # a merge key's keys are not given twice: the mapping's own win, as YAML says
    assert parse_yaml("b: &b {lr: 1, seed: 3}\ntrain: {<<: *b, lr: 2}\n")["train"] == {"lr": 2, "seed": 3}


def test_error_messages_show_a_short_preview_of_a_value(tmp_path: Path) -> None:
    assert preview(list(range(3))) == "[0, 1, 2]"
    assert preview("x" * 200) == '"' + "x" * 79 + "..."
    assert preview(object()).startswith("<object object at")
    with pytest.raises(ConfigError) as info:
        load_config(None, ["train.lr=[" + ", ".join(["12345"] * 1000) + "]"])
    assert str(info.value) == "train.lr: expected a positive float, got [" + "12345, " * 11 + "12..."
    path = tmp_path / "initial.yaml"
    path.write_text("quaternion_xyzw: [0, 0, 0, 1]\ntranslation: [" + ", ".join(["1"] * 5000) + "]\n")
    with pytest.raises(InitialGuessError) as info:
        read_initial_guess(path)
    assert str(info.value) == f"--initial {path}: translation: expected 3 finite numbers, got [{'1, ' * 26}1..."


def test_nesting_deeper_than_the_limit_is_a_one_line_error(tmp_path: Path) -> None:
    deep = "[" * 3000 + "]" * 3000  # Python's recursion limit, before: an internal error
    done = subprocess.run([sys.executable, "-m", "pipeline", "--set", f"train.lr={deep}", "config", "show"],
                          cwd=tmp_path, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.splitlines() == ["error: --set train.lr: refused: nested more than 100 levels deep at line 1"]
    path = tmp_path / "deep.yaml"
    path.write_text(f"train:\n  lr: {deep}\n")
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: refused: nested more than 100 levels deep"):
        load_config(path)
    path.write_text(f"T_cam_lidar: {deep}\n")
    with pytest.raises(InitialGuessError, match="nested more than 100 levels deep"):
        read_initial_guess(path)
    assert parse_yaml("[" * 99 + "]" * 99) == parse_yaml("[" * 99 + "]" * 99)  # 99 levels still load
