"""Batches on loky and on a real dask ``LocalCluster``: the same reports, a worker that dies fails only its drive, a
worker in another working directory, a scheduler that answers nothing."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import socket
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import pytest

from pipeline.calibrate.batch import calibrate_batch
from pipeline.calibrate.executors import LOCAL_DASK_CONFIG, DriveTask, _thread_limits, run_tasks
from pipeline.calibrate.user_inputs import CalibrationError, DriveOptions
from pipeline.cli import main
from pipeline.synth.drive import write_drive
from tests.calibrate.drives import REFINING, SETTINGS, SYNTH
from tests.calibrate.faults import die_on_marked_drive, echo, working_directory

distributed = pytest.importorskip("distributed")

VOLATILE = {"runtime_s", "seconds", "created", "host", "time"}  # fields that differ between two runs of the same drive


@pytest.fixture(scope="module")
def drives(tmp_path_factory) -> list[Path]:
    out = tmp_path_factory.mktemp("batch")
    for i in range(3):
        write_drive(out, i, replace(SYNTH, drive_frames=5), jobs=1)
    return sorted(out.glob("*.mcap"))


@pytest.fixture(scope="module")
def cluster():
    import dask

    with dask.config.set(LOCAL_DASK_CONFIG):  # the scheduler calibrate starts itself when no address is given
        local = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                                         silence_logs=40)
    with local:
        yield local


def _report(path: Path) -> dict:
    return json.loads(path.read_text())


def _assert_same(a, b, where: str = "") -> None:
    if isinstance(a, dict):
        assert set(a) == set(b), where
        for key in a:
            if key not in VOLATILE:
                _assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b)):
            _assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float):
        assert b == pytest.approx(a, abs=1e-9), where
    else:
        assert a == b, where


@pytest.mark.slow
def test_dask_gives_the_reports_of_loky(drives, models, cluster, tmp_path):
    files = sorted(models.rglob("model.pt"))
    loky = calibrate_batch(drives, tmp_path / "loky", files, replace(SETTINGS, jobs=2), DriveOptions())
    dask = calibrate_batch(drives, tmp_path / "dask", files,
                           replace(SETTINGS, jobs=2, backend="dask", scheduler=cluster.scheduler_address),
                           DriveOptions())
    assert loky["succeeded"] == dask["succeeded"] == 3
    assert [r["drive"] for r in dask["results"]] == [str(d) for d in drives]  # the order given
    for a, b in zip(loky["results"], dask["results"]):
        assert a["report"] == b["report"]
        _assert_same(_report(tmp_path / "loky" / a["report"]), _report(tmp_path / "dask" / b["report"]), a["report"])
        folder_a, folder_b = (tmp_path / "loky" / a["report"]).parent, (tmp_path / "dask" / b["report"]).parent
        assert sorted(p.name for p in folder_a.iterdir()) == sorted(p.name for p in folder_b.iterdir())
        assert len(list(folder_b.glob("*_overlay_*.png"))) == 3


@pytest.mark.parametrize(("backend", "jobs"), [("loky", 1), ("threading", 2), ("loky", 2)])
def test_every_row_is_delivered_once_as_its_drive_ends_and_returned_in_order(backend, jobs):
    tasks = [DriveTask(f"/drives/d{i}.mcap", "report.json", (), SETTINGS, DriveOptions()) for i in range(5)]
    delivered = []

    def deliver(i: int, row: dict) -> dict:
        assert row["drive"] == tasks[i].drive
        delivered.append(i)
        return {**row, "delivered": True}

    rows = run_tasks(tasks, replace(SETTINGS, backend=backend, jobs=jobs), deliver, run=echo)
    assert sorted(delivered) == [0, 1, 2, 3, 4]
    assert [r["drive"] for r in rows] == [t.drive for t in tasks] and all(r["delivered"] for r in rows)


WORKER_ENVIRON = ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def worker_threads(task: DriveTask) -> dict:
    """A row with what a worker's task runs with, without calibrating (module-level, so that workers import it)."""
    import cv2
    import torch

    return {"drive": task.drive, "status": "ok", "files": {}, "torch": torch.get_num_threads(),
            "cv2": cv2.getNumThreads(), "environ": {name: os.environ.get(name) for name in WORKER_ENVIRON}}


@pytest.mark.slow
def test_a_local_dask_worker_gets_the_thread_limits_of_loky_and_glibc_malloc_at_its_defaults(monkeypatch):
    for name in WORKER_ENVIRON:
        monkeypatch.delenv(name, raising=False)
    tasks = [DriveTask(f"/drives/d{i}.mcap", "report.json", (), SETTINGS, DriveOptions()) for i in range(2)]
    rows = run_tasks(tasks, replace(SETTINGS, backend="dask", jobs=2, threads=0), lambda i, row: row,
                     run=worker_threads)
    limits = _thread_limits(2)
    for row in rows:
        assert row["torch"] == 1  # calibrate.threads 0: one thread a drive
        assert row["cv2"] >= 1
        # dask's default MALLOC_TRIM_THRESHOLD_=65536 made every drive about three times slower (issue 32)
        assert row["environ"] == {"MALLOC_TRIM_THRESHOLD_": None, **limits}
    assert not any(name in os.environ for name in WORKER_ENVIRON)  # the nanny's writes to this process are undone


def _with_a_dying_drive(drives: list[Path], folder: Path) -> list[Path]:
    folder.mkdir()
    dying = folder / "drive_die.mcap"
    shutil.copy(drives[0], dying)
    return [drives[0], dying, drives[1], drives[2]]


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["loky", "dask"])
def test_a_worker_that_dies_fails_only_its_drive(backend, drives, cluster, tmp_path):
    batch = _with_a_dying_drive(drives, tmp_path / "in")
    settings = replace(REFINING, jobs=2, backend=backend,
                       scheduler=cluster.scheduler_address if backend == "dask" else None)
    summary = calibrate_batch(batch, tmp_path / "out", [], settings, DriveOptions(), run=die_on_marked_drive)
    assert [r["status"] for r in summary["results"]] == ["ok", "failed", "ok", "ok"]
    assert "the worker process died while calibrating this drive" in summary["results"][1]["error"]
    assert str(batch[1].absolute()) in summary["results"][1]["error"]
    assert not (tmp_path / "out" / "drive_die").exists()  # nothing that looks like a result
    on_disk = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert (on_disk["succeeded"], on_disk["failed"]) == (3, 1)


@pytest.mark.slow
def test_a_worker_in_another_directory_gets_its_inputs_and_the_caller_writes_the_outputs(drives, cluster, tmp_path,
                                                                                      monkeypatch):
    elsewhere = tmp_path / "worker-home"
    elsewhere.mkdir()
    with distributed.Client(cluster.scheduler_address) as client:
        before = client.run(os.getcwd)
        client.run(os.chdir, str(elsewhere))
        try:
            caller = tmp_path / "caller"
            caller.mkdir()
            shutil.copy(drives[0], caller / "mine.mcap")
            monkeypatch.chdir(caller)
            settings = replace(REFINING, jobs=2, backend="dask", scheduler=cluster.scheduler_address)
            summary = calibrate_batch([Path("mine.mcap")], Path("out"), [], settings, DriveOptions(),
                                      run=working_directory)
        finally:
            for address, cwd in before.items():
                client.run(os.chdir, cwd, workers=[address])
    row = summary["results"][0]
    assert row["status"] == "ok" and row["cwd"] == str(elsewhere) and row["drive"] == "mine.mcap"
    assert (caller / "out" / "mine" / "report.json").is_file()
    assert not list(elsewhere.iterdir())  # the worker wrote nothing where it runs


@pytest.mark.slow
@pytest.mark.ray
def test_ray_gives_the_reports_of_loky_and_survives_a_dying_worker(drives, tmp_path):
    pytest.importorskip("ray", reason="the ray extra is not installed")
    batch = _with_a_dying_drive(drives, tmp_path / "in")
    loky = calibrate_batch(drives, tmp_path / "loky", [], replace(REFINING, jobs=2), DriveOptions())
    ray = calibrate_batch(batch, tmp_path / "ray", [], replace(REFINING, jobs=2, backend="ray"), DriveOptions(),
                          run=die_on_marked_drive)
    assert [r["status"] for r in ray["results"]] == ["ok", "failed", "ok", "ok"]
    assert "the worker process died while calibrating this drive" in ray["results"][1]["error"]
    for a, b in zip(loky["results"], [ray["results"][i] for i in (0, 2, 3)]):
        _assert_same(_report(tmp_path / "loky" / a["report"]), _report(tmp_path / "ray" / b["report"]), a["report"])


def _silent_port() -> socket.socket:
    """A TCP port that accepts connections and never answers."""
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(8)
    return listener


def test_a_scheduler_that_answers_nothing_is_an_error(drives, tmp_path):
    with _silent_port() as listener:
        address = f"tcp://127.0.0.1:{listener.getsockname()[1]}"
        settings = replace(REFINING, backend="dask", scheduler=address)
        started = time.monotonic()
        with pytest.raises(CalibrationError, match=rf"calibrate.scheduler {address}: no dask scheduler answered "
                                                   r"within 4 s"):
            calibrate_batch(drives[:1], tmp_path / "out", [], settings, DriveOptions())
        assert time.monotonic() - started < 30  # a bounded wait, not a hang (the bound itself is SCHEDULER_TIMEOUT_S)
    assert not (tmp_path / "out").exists()


def test_the_cli_says_so_in_one_line(drives, tmp_path):
    with _silent_port() as listener:
        address = f"tcp://127.0.0.1:{listener.getsockname()[1]}"
        done = subprocess.run([sys.executable, "-m", "pipeline", "calibrate", str(drives[0]), str(drives[1]),
                               "--out-dir", "out", "--no-chain", "--scheduler", address], cwd=tmp_path,
                              capture_output=True, text=True, timeout=120, env={**os.environ, "CALIBPIPE_QUIET": "1"})
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: calibrate.scheduler {address}: no dask scheduler "
                                                   "answered within 4 s (")
    assert "Traceback" not in done.stderr and not (tmp_path / "out").exists()


def test_a_scheduler_address_keeps_the_ray_backend_the_config_names(drives, tmp_path, capsys):
    if importlib.util.find_spec("ray") is not None:
        pytest.skip("ray is installed: joining a dead address would wait for Ray's own timeout")
    with pytest.raises(SystemExit) as info:
        main(["--set", "calibrate.backend=ray", "--workdir", str(tmp_path / "work"), "calibrate", str(drives[0]),
              str(drives[1]), "--out-dir", str(tmp_path / "out"), "--no-chain", "--scheduler", "ray://127.0.0.1:9"])
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert info.value.code == 1  # not "no dask scheduler answered": the address is the Ray cluster's
    assert errors == ["error: calibrate.backend ray: ray is not installed (pip install 'calibpipe[ray]')"]


def _banner_port() -> tuple[socket.socket, threading.Thread]:
    """A TCP port whose server greets every connection with an SSH banner (bytes that are not dask's protocol)."""
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(8)

    def serve() -> None:
        while True:
            try:
                connection, _ = listener.accept()
            except OSError:  # closed: the test is over
                return
            connection.sendall(b"SSH-2.0-OpenSSH_9.6p1 Ubuntu-3ubuntu13\r\n" + b"\xff" * 64)
            connection.close()

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    return listener, thread


def test_a_server_that_is_not_dask_is_named_as_such(drives, tmp_path):
    listener, _ = _banner_port()
    with listener:
        address = f"tcp://127.0.0.1:{listener.getsockname()[1]}"
        with pytest.raises(CalibrationError, match=rf"^calibrate.scheduler {address}: something answered that does not "
                                                   r"speak dask's protocol; is this the scheduler's port\? \(\w+\)$"):
            calibrate_batch(drives[:1], tmp_path / "out", [], replace(REFINING, backend="dask", scheduler=address),
                            DriveOptions())
    assert not (tmp_path / "out").exists()


def test_a_port_with_nothing_listening_ends_within_the_timeout(drives, tmp_path):
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{probe.getsockname()[1]}"  # bound, not listening: connections are refused
        started = time.monotonic()
        with pytest.raises(CalibrationError, match=rf"^calibrate.scheduler {address}: no dask scheduler answered "
                                                   r"within 4 s"):
            calibrate_batch(drives[:1], tmp_path / "out", [], replace(REFINING, backend="dask", scheduler=address),
                            DriveOptions())
        assert time.monotonic() - started < 30


@pytest.mark.parametrize("address,says", [
    ("ucx://127.0.0.1:8786", "the ucx:// transport is not supported by calibrate (use tcp://HOST:PORT)"),
    ("tls://127.0.0.1:8786", "the tls:// transport is not supported by calibrate (use tcp://HOST:PORT)"),
    ("tcp://127.0.0.1:notaport", "not a dask scheduler address (expected tcp://HOST:PORT, e.g. tcp://10.0.0.5:8786)"),
    ("tcp//127.0.0.1:8786", "not a dask scheduler address (expected tcp://HOST:PORT, e.g. tcp://10.0.0.5:8786)"),
    ("tcp://[::1:8786", "not a dask scheduler address (expected tcp://HOST:PORT, e.g. tcp://10.0.0.5:8786)"),
    ("tcp://127.0.0.1:99999", "port 99999 is out of range (1 to 65535)")])
def test_an_address_calibrate_cannot_use_is_a_usage_error_in_one_line(drives, tmp_path, capsys, address, says):
    started = time.monotonic()
    with pytest.raises(SystemExit) as info:
        main(["calibrate", str(drives[0]), str(drives[1]), "--out-dir", str(tmp_path / "out"), "--no-chain",
              "--scheduler", address])
    assert info.value.code == 2 and time.monotonic() - started < 4  # refused before anything is tried
    assert capsys.readouterr().err.strip().splitlines() == [f"error: calibrate.scheduler {address}: {says}"]
    assert not (tmp_path / "out").exists()
