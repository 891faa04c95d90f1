"""Running a batch's drive tasks on a backend (``calibrate.backend``), one drive per task, where a worker process
that dies fails its own drive and no other.

Backends:

- ``loky`` (the default): joblib's loky process pool on this machine, ``calibrate.jobs`` workers (one drive runs in
  this process when ``jobs`` is 1). A worker that dies (the kernel's OOM killer, a crash in a native library) breaks
  the whole pool, and every unfinished drive fails with it. Tasks start in the order given, so the drives running at
  that moment are among the first ``jobs`` unfinished ones: each of those is run again alone in a fresh one-worker
  pool, where a second death fails that drive ("worker process died"), and the other unfinished drives go on in a new
  pool. joblib's ``Parallel`` would abort the batch instead (``TerminatedWorkerError``).
- ``dask``: :mod:`dask.distributed` futures (``client.submit`` without retries, ``as_completed``) on the scheduler at
  ``calibrate.scheduler`` (``--scheduler tcp://host:port``), or on a local cluster of ``jobs`` single-threaded worker
  processes when none is given (spawned with loky's thread limits and without dask's ``MALLOC_TRIM_THRESHOLD_``:
  :func:`_worker_environ`). The scheduler reschedules a task whose worker died until its
  ``distributed.scheduler.allowed-failures`` (1 on the local cluster; the scheduler's own setting on a remote one),
  then the future fails with ``KilledWorker``: that drive is failed, the others go on. A worker holds one task at a
  time (``worker-saturation`` 1.0 on the local cluster; set it so on a remote scheduler), so that a drive waiting
  behind a dying one on the same worker is not counted among the deaths.
- ``ray``: Ray tasks (``max_retries=0``, one CPU each) on the cluster at ``calibrate.scheduler`` (``ray://host:10001``
  or ``auto``), or on a local Ray of ``jobs`` CPUs; a task whose worker dies fails with ``WorkerCrashedError``: that
  drive is failed, the others go on. Ray is the ``ray`` extra.
- ``threading``: threads of this process (a crash of the process ends the batch).

Data: a task gets the drive as an absolute path (a remote worker must see the drives at the same path, e.g. on a
shared mount) and the models by value (bytes, sent once to every dask worker or put once in Ray's object store); it
writes its report and overlays into a temporary folder of its own and returns them as bytes, which the caller writes
under OUT as soon as that drive ends (:func:`write_outputs`): no worker needs the caller's working directory or output
folder, and a batch never holds every drive's images at once.
"""

from __future__ import annotations

import logging
import os
import re
import tempfile
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import as_completed as futures_completed
from dataclasses import dataclass, replace
from pathlib import Path

import torch

from pipeline.calibrate.drive_work import ModelBytes, calibrate_one
from pipeline.calibrate.user_inputs import CalibrationError, DriveOptions
from pipeline.config import CalibrateConfig, field_choices
from pipeline.core.atomic_files import write_bytes_atomic
from pipeline.errors import CalibpipeError, ConfigError, first_line

__all__ = ["BACKENDS", "DriveTask", "SCHEDULER_TIMEOUT_S", "run_drive_task", "run_tasks",
           "write_outputs"]

BACKENDS = field_choices(CalibrateConfig, "backend")  # calibrate.backend's values
SCHEDULER_TIMEOUT_S = 4.0  # a dask scheduler that does not answer within this is an error
# The local dask cluster's scheduler: a task survives one worker death (rescheduled once), and a worker holds one task
# at a time, so that a drive queued behind a dying one on the same worker is never counted among its victims.
LOCAL_DASK_CONFIG = {"distributed.scheduler.allowed-failures": 1, "distributed.scheduler.worker-saturation": 1.0}

# tcp://HOST:PORT or HOST:PORT (a name, an IPv4 address or a bracketed IPv6 one); other schemes are refused by name
_DASK_ADDRESS = re.compile(r"^(?:(?P<scheme>[a-z][a-z0-9+.-]*)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[^\s:/\[\]]+):"
                           r"(?P<port>[0-9]{1,6})$")

log = logging.getLogger("calibpipe")


@dataclass(frozen=True)
class DriveTask:
    """One drive of a batch: ``drive`` absolute, ``report_name`` the report's file name (overlays are named after it),
    ``models`` the chain's model files widest first, by path or by value (empty: the refinement alone), ``tf_name``
    the ``--write-tf`` file written beside the report (none: not written)."""

    drive: str
    report_name: str
    models: tuple[Path | ModelBytes, ...]
    settings: CalibrateConfig
    options: DriveOptions
    tf_name: str | None = None
    tf_with_initial: bool = False


def run_drive_task(task: DriveTask) -> dict:
    """Calibrate one drive in a temporary folder (in a worker); its summary row, with ``files``: the overlays and the
    tf file by name and bytes, the report last. A user error or a bug fails the row, never the batch."""
    with tempfile.TemporaryDirectory(prefix="calibpipe-drive-") as folder:
        report_path = Path(folder) / task.report_name
        tf_path = Path(folder) / task.tf_name if task.tf_name is not None else None
        try:
            report = calibrate_one(Path(task.drive), report_path, list(task.models), task.settings, task.options,
                                   tf_path, task.tf_with_initial)
        except CalibpipeError as exc:
            return {"drive": task.drive, "status": "failed", "error": str(exc)}
        except Exception as exc:  # a bug must not stop the other drives either; keep its traceback for -v
            return {"drive": task.drive, "status": "failed", "error": f"internal error: {type(exc).__name__}: {exc}",
                    "traceback": traceback.format_exc()}
        names = sorted(p.name for p in Path(folder).iterdir() if p.name != task.report_name)
        files = {name: (Path(folder) / name).read_bytes() for name in [*names, task.report_name]}
    return {"drive": task.drive, "status": "ok", "accepted": report["quality"]["accepted"],
            "correction": report["correction"], "uncertainty": report["uncertainty"],
            "warnings": len(report["warnings"]), "files": files}


def write_outputs(folder: Path, files: dict[str, bytes]) -> None:
    """Write a task's files into ``folder`` atomically, in the order given (the report last: a report that exists is
    complete)."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, data in files.items():
        write_bytes_atomic(folder / name, data)


Deliver = Callable[[int, dict], dict]  # (task index, row as the task returned it) -> the row to keep


def run_tasks(tasks: Sequence[DriveTask], settings: CalibrateConfig, deliver: Deliver,
              run: Callable[[DriveTask], dict] = run_drive_task) -> list[dict]:
    """Every task's row, in the order given. Each row goes through ``deliver`` as soon as its task ends (the caller
    writes the files and drops their bytes there, so a batch never holds them all). ``run`` is the per-drive function
    (module-level, so that workers import it)."""
    jobs = max(1, min(settings.jobs, len(tasks)))
    if settings.backend == "dask":
        rows = _run_dask(tasks, jobs, settings.scheduler, run, deliver)
    elif settings.backend == "ray":
        rows = _run_ray(tasks, jobs, settings.scheduler, run, deliver)
    elif settings.backend == "threading":
        with ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="calibpipe-drive") as pool:
            futures = {pool.submit(run, task): i for i, task in enumerate(tasks)}
            rows = {futures[f]: deliver(futures[f], f.result()) for f in futures_completed(futures)}
    elif settings.backend != "loky":
        raise CalibrationError(f"calibrate.backend: {settings.backend!r} is not a backend (expected one of "
                               f"{', '.join(BACKENDS)})")
    elif jobs == 1:
        rows = {i: deliver(i, run(task)) for i, task in enumerate(tasks)}
    else:
        rows = _run_loky(tasks, jobs, run, deliver)
    return [rows[i] for i in range(len(tasks))]


def _died(task: DriveTask, exc: BaseException) -> dict:
    why = first_line(exc)
    return {"drive": task.drive, "status": "failed",
            "error": f"{task.drive}: the worker process died while calibrating this drive ({type(exc).__name__}: "
                     f"{why})"}


def _thread_limits(jobs: int) -> dict[str, str]:
    """The OpenMP/BLAS thread counts of a worker, the cores shared out among ``jobs`` (as joblib does)."""
    from joblib import cpu_count

    threads = str(max(1, cpu_count() // jobs))
    return {name: threads for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}


def _run_loky(tasks: Sequence[DriveTask], jobs: int, run: Callable[[DriveTask], dict],
              deliver: Deliver) -> dict[int, dict]:
    from joblib.externals.loky.process_executor import BrokenProcessPool, ProcessPoolExecutor

    rows: dict[int, dict] = {}
    pending = list(range(len(tasks)))
    while pending:
        with ProcessPoolExecutor(max_workers=min(jobs, len(pending)), env=_thread_limits(jobs)) as pool:
            futures = {pool.submit(run, tasks[i]): i for i in pending}
            for future in futures_completed(futures):
                try:
                    rows[futures[future]] = deliver(futures[future], future.result())
                except BrokenProcessPool:
                    pass  # this drive or one beside it killed its worker; sorted out below
        unfinished = [i for i in pending if i not in rows]
        suspects, pending = unfinished[:jobs], unfinished[jobs:]
        if unfinished:
            log.warning("calibrate: a worker process died; %d drive(s) that may have killed it run again alone",
                        len(suspects))
        for i in suspects:
            with ProcessPoolExecutor(max_workers=1, env=_thread_limits(jobs)) as alone:
                try:
                    rows[i] = deliver(i, alone.submit(run, tasks[i]).result())
                except BrokenProcessPool as exc:
                    rows[i] = deliver(i, _died(tasks[i], exc))
    return rows


def _worker_environ(jobs: int) -> dict[str, str | None]:
    """The environment a local dask worker is spawned with (``distributed.nanny.pre-spawn-environ``): loky's thread
    limits, and glibc's malloc at its defaults. Dask's own default sets ``MALLOC_TRIM_THRESHOLD_=65536``, which also
    turns off glibc's adaptive mmap threshold, so that every array over 128 KiB is a fresh mmap whose pages fault in
    again: a drive ran about three times slower on such a worker (the scoring's OpenCV and numpy arrays the most).
    ``None`` unsets a variable there (one set in the caller's environment still passes on to the worker)."""
    return {**_thread_limits(jobs), "MALLOC_TRIM_THRESHOLD_": None}


def _dask_client(scheduler: str | None, jobs: int):
    import dask
    from distributed import Client, LocalCluster

    if scheduler is None:
        environ = _worker_environ(jobs)
        saved = {name: os.environ.get(name) for name in environ}  # the nanny writes them into this process's environ
        try:
            with dask.config.set({**LOCAL_DASK_CONFIG, "distributed.nanny.pre-spawn-environ": environ}):
                cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True, dashboard_address=":0",
                                       silence_logs=logging.ERROR)
        finally:
            for name, value in saved.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value
        return Client(cluster), cluster
    _probe_scheduler(scheduler)
    return Client(scheduler, timeout=SCHEDULER_TIMEOUT_S), None


def check_dask_address(address: str) -> None:
    """Refuse, as a :class:`ConfigError` in one line, a ``calibrate.scheduler`` that is not ``tcp://HOST:PORT`` (or
    ``HOST:PORT``, which dask reads as tcp): another transport (``ucx``, ``tls``, ``ws``, ``inproc``: calibrate passes
    none of the settings they need) or a malformed address."""
    match = _DASK_ADDRESS.match(address)
    if match is None:
        raise ConfigError(f"calibrate.scheduler {address}: not a dask scheduler address (expected tcp://HOST:PORT, "
                          "e.g. tcp://10.0.0.5:8786)")
    scheme = match["scheme"]
    if scheme not in (None, "tcp"):
        raise ConfigError(f"calibrate.scheduler {address}: the {scheme}:// transport is not supported by calibrate "
                          "(use tcp://HOST:PORT)")
    if not 1 <= int(match["port"]) <= 65535:
        raise ConfigError(f"calibrate.scheduler {address}: port {int(match['port'])} is out of range (1 to 65535)")


def _probe_scheduler(address: str) -> None:
    """Ask the scheduler who it is, within :data:`SCHEDULER_TIMEOUT_S`; a one-line error otherwise, which says
    whether nothing answered in time or something answered that does not speak dask's protocol. (``Client``'s own
    timeout does not cover a port that accepts and never answers: it waits forever.)"""
    import asyncio

    from distributed.core import rpc

    async def identity() -> dict:
        async with rpc(address) as scheduler:
            return await scheduler.identity()

    check_dask_address(address)
    try:
        answer = asyncio.run(asyncio.wait_for(identity(), SCHEDULER_TIMEOUT_S))
    except (OSError, TimeoutError) as exc:
        raise CalibrationError(f"calibrate.scheduler {address}: no dask scheduler answered within "
                               f"{SCHEDULER_TIMEOUT_S:g} s ({first_line(exc)})") from None
    except Exception as exc:  # dask's framing read another server's bytes (an SSH banner) as a message length
        raise CalibrationError(f"calibrate.scheduler {address}: something answered that does not speak dask's "
                               f"protocol; is this the scheduler's port? ({type(exc).__name__})") from None
    if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
        raise CalibrationError(f"calibrate.scheduler {address}: answered, but is not a dask scheduler "
                               f"({answer.get('type') if isinstance(answer, dict) else type(answer).__name__})")


def _run_dask(tasks: Sequence[DriveTask], jobs: int, scheduler: str | None, run: Callable[[DriveTask], dict],
              deliver: Deliver) -> dict[int, dict]:
    from distributed import as_completed

    client, cluster = _dask_client(scheduler, jobs)
    try:
        shared = _scatter_models(client, tasks)
        futures = {client.submit(_with_models, run, task, shared[task.models], pure=False, retries=0,
                                 key=f"calibrate-{i}-{Path(task.drive).stem}"): i
                   for i, task in enumerate(tasks)}
        rows: dict[int, dict] = {}
        for future in as_completed(futures):
            i = futures[future]
            rows[i] = deliver(i, future.result() if future.status == "finished"
                              else _died(tasks[i], future.exception()))
        return rows
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _scatter_models(client, tasks: Sequence[DriveTask]) -> dict:
    """Each distinct model list sent once to every worker, as :class:`ModelBytes`."""
    return _shared_models(tasks, lambda payload: client.scatter(payload, broadcast=True))


def _shared_models(tasks: Sequence[DriveTask], share: Callable[[tuple[ModelBytes, ...]], object]) -> dict:
    """Each distinct model list of the tasks as bytes, passed once through ``share`` (an empty list as it is)."""
    shared = {}
    for task in tasks:
        if task.models not in shared:
            payload = tuple(_as_bytes(model) for model in task.models)
            shared[task.models] = share(payload) if payload else payload
    return shared


def _run_ray(tasks: Sequence[DriveTask], jobs: int, address: str | None, run: Callable[[DriveTask], dict],
             deliver: Deliver) -> dict[int, dict]:
    try:
        import ray
    except ImportError:
        raise CalibrationError("calibrate.backend ray: ray is not installed (pip install 'calibpipe[ray]')") from None
    started = not ray.is_initialized()
    if started:
        try:
            ray.init(address=address, num_cpus=None if address else jobs, include_dashboard=False,
                     log_to_driver=False, logging_level=logging.ERROR)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise CalibrationError(f"calibrate.scheduler {address}: cannot join the Ray cluster "
                                   f"({first_line(exc)})") from None
    try:
        shared = _shared_models(tasks, ray.put)
        remote = ray.remote(num_cpus=1, max_retries=0)(_with_models)
        refs = {remote.remote(run, task, shared[task.models]): i for i, task in enumerate(tasks)}
        rows: dict[int, dict] = {}
        waiting = list(refs)
        while waiting:
            done, waiting = ray.wait(waiting, num_returns=1)
            i = refs[done[0]]
            try:
                row = ray.get(done[0])
            except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                    ray.exceptions.LocalRayletDiedError) as exc:
                row = _died(tasks[i], exc)
            rows[i] = deliver(i, row)
        return rows
    finally:
        if started:
            ray.shutdown()


def _as_bytes(model: Path | ModelBytes) -> ModelBytes:
    return model if isinstance(model, ModelBytes) else ModelBytes(str(model), Path(model).read_bytes())


def _with_models(run: Callable[[DriveTask], dict], task: DriveTask, models: tuple[ModelBytes, ...]) -> dict:
    """On a dask worker: the task with its models by value, torch pinned to the task's threads (1 by default)."""
    torch.set_num_threads(task.settings.threads or 1)
    return run(replace(task, models=tuple(models), settings=replace(task.settings, threads=task.settings.threads or 1)))

