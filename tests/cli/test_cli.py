"""The command line as a user meets it: help, config show, status, errors and exit codes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from pipeline.cli import cli

REPO = Path(__file__).resolve().parents[2]


def calibpipe(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args], cwd=cwd, capture_output=True, text=True, timeout=120
    )


def test_every_command_has_help() -> None:
    names = []

    def walk(group, prefix):
        for name, command in group.commands.items():
            names.append(prefix + [name])
            if hasattr(command, "commands"):
                walk(command, prefix + [name])

    walk(cli, [])
    for expected in (["status"], ["config", "show"], ["demo"], ["synth"], ["ingest"], ["precompute"]):
        assert expected in names
    runner = CliRunner()
    for name in names:
        result = runner.invoke(cli, [*name, "--help"], prog_name="calibpipe")
        assert result.exit_code == 0, result.output
        assert "Usage: calibpipe" in result.output and len(result.output.splitlines()) > 3
    installed = calibpipe("--help")  # and once through the real entry point
    assert installed.returncode == 0 and "Commands:" in installed.stdout


def test_config_show_prints_the_resolved_config() -> None:
    result = calibpipe("--config", "tiny", "--set", "train.lr=0.001", "config", "show")
    assert result.returncode == 0, result.stderr
    shown = yaml.safe_load(result.stdout)
    assert shown["train"]["lr"] == 0.001
    assert shown["precompute"]["input_height"] == 96  # from tiny.yaml
    assert shown["train"]["weight_decay"] == 5e-6  # a default


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["--set", "train.lr=fast", "config", "show"], 2, 'error: train.lr: expected a positive float, got "fast"'),
        (["--config", "no-such-config", "status"], 2, "error: --config no-such-config: no such file"),
        (["no-such-command"], 2, "error: No such command 'no-such-command'"),
    ],
)
def test_user_errors_are_one_line_with_an_exit_code(args: list[str], code: int, message: str) -> None:
    result = calibpipe(*args)
    assert result.returncode == code
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert lines[0].startswith(message)


def test_verbose_shows_the_traceback() -> None:
    result = calibpipe("-v", "--set", "train.lr=fast", "config", "show")
    assert result.returncode == 2
    assert "Traceback" in result.stderr
    assert result.stderr.strip().splitlines()[-1] == 'error: train.lr: expected a positive float, got "fast"'


def test_status_runs_from_any_directory(tmp_path: Path) -> None:
    result = calibpipe("--workdir", str(tmp_path / "work"), "status", cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert not (tmp_path / "work").exists()  # status writes nothing
