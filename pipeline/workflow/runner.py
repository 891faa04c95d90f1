"""Stages, their cache keys, and running them in dependency order through the stage cache.

A :class:`StageSpec` declares what a stage reads: ``config`` (only the config sections it uses, as plain data),
``upstream`` (the stages whose outputs it consumes) and, optionally, ``inputs`` (a fingerprint of external files).
Its key is::

    sha256(canonical_json({stage, version, config, upstream: {name: key}, inputs}))

``canonical_json`` sorts keys and fixes separators, so the key depends on the values of the configuration only,
never on YAML key order, comments or formatting. A change to a field a stage reads changes its key and, through
``upstream``, the keys of every stage downstream; a field it does not read leaves it alone. ``version`` is a
per-stage integer bumped by developers whenever the stage's code changes what it writes: that is how code
changes invalidate cached outputs (calibpipe's own version is recorded in the manifest but not hashed, so a
release that does not touch a stage keeps its cache).

A hit needs the entry's outputs as well as its manifest: ``outputs`` (the files and folders a stage writes, relative to
its entry) when the spec declares them, else every top-level name the run left, recorded in the manifest at the
commit. A stage whose output was deleted with its manifest kept shows ``missing (<name> not found)`` and runs again.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import logging
import os
import platform
import socket
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from pipeline.config import Config
from pipeline.errors import StageError
from pipeline.learn import distributed
from pipeline.workflow.cache import KEY_DIGITS, StageCache, entry_outputs, missing_outputs
from pipeline.workflow.stage_config import declared_sections, stage_config

log = logging.getLogger("calibpipe")

TRACKED_PACKAGES = ("calibpipe", "numpy", "torch", "zarr", "mcap", "mcap-ros2-support", "opencv-python-headless")


def canonical_json(value: Any) -> str:
    """Deterministic JSON: sorted keys, no whitespace, no NaN."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


@dataclass
class StageRun:
    """What a stage's ``run`` receives."""

    name: str  # the stage's name
    key: str  # its full cache key
    out_dir: Path  # the folder to write outputs into (the entry's .partial; resumable stages may find work in it)
    config: Config  # the resolved config, less the sections its key does not hold (stage_config)
    upstream: dict[str, Path]  # finished output folder of each upstream stage
    warnings: list[str] = field(default_factory=list)  # recorded in the manifest and printed

    def warn(self, message: str) -> None:
        self.warnings.append(message)
        log.warning("warning: %s: %s", self.name, message)


@dataclass(frozen=True)
class StageSpec:
    """A stage of the pipeline graph."""

    name: str  # unique name, e.g. "synth" or "train.50cm_5deg"
    folder: str  # cache folder under the workdir, e.g. "train"
    version: int  # code version: bump when the stage's outputs change for the same inputs
    config: dict  # the config values this stage reads, as plain data (hashed into the key)
    run: Callable[[StageRun], dict | None]  # computes the outputs; returns a summary for the manifest
    upstream: tuple[str, ...] = ()  # stages whose outputs this one reads
    inputs: Callable[[], dict] | None = None  # fingerprint of external inputs (e.g. source file paths and sizes)
    outputs: tuple[str, ...] = ()  # what it writes, relative to its entry (a hit needs each); () = all the run left
    reads: tuple[str, ...] = ()  # config sections it reads whose values its key holds in another form (derived)
    resumable: bool = False  # keep a crashed run's partial folder so run() can continue it
    distributed: bool = False  # under torchrun every rank runs it together; rank 0 alone writes (learn/distributed.py)
    description: str = ""  # one line for --help and status


@dataclass(frozen=True)
class PlanItem:
    name: str
    action: str  # "cached" or "run"
    reason: str  # why it runs: missing, stale (...), forced


def _package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in TRACKED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def _flatten(value: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(value, dict):
        out: dict[str, Any] = {}
        for k, v in value.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: value}


def _outputs_written(spec: StageSpec, out_dir: Path) -> list[str]:
    """The outputs the manifest records: the declared ones (StageError if the run left one unwritten: the entry
    would never be a hit), else every top-level name in ``out_dir``."""
    if not spec.outputs:
        return entry_outputs(out_dir)
    unwritten = [name for name in spec.outputs if not (out_dir / name).exists()]
    if unwritten:
        raise StageError(f"{spec.name}: the run did not write {', '.join(unwritten)} (declared in its outputs)")
    return list(spec.outputs)


def _now() -> str:
    return dt.datetime.now(dt.timezone.utc).isoformat(timespec="milliseconds")


class Pipeline:
    """The stage graph of one config and work directory."""

    def __init__(self, config: Config, workdir: str | Path, specs: Iterable[StageSpec]) -> None:
        self.config = config
        self.cache = StageCache(workdir)
        self.specs: dict[str, StageSpec] = {}
        for spec in specs:
            if spec.name in self.specs:
                raise ValueError(f"duplicate stage {spec.name}")
            missing = [u for u in spec.upstream if u not in self.specs]
            if missing:
                raise ValueError(f"stage {spec.name}: upstream {missing} must be declared before it")
            self.specs[spec.name] = spec
        self._keys: dict[str, str] = {}
        self._inputs: dict[str, dict] = {}

    # ---------------------------------------------------------------------------------------- keys
    def inputs(self, name: str) -> dict:
        if name not in self._inputs:
            spec = self.specs[name]
            self._inputs[name] = spec.inputs() if spec.inputs else {}
        return self._inputs[name]

    def key_material(self, name: str) -> dict:
        spec = self.specs[name]
        return {
            "stage": spec.name,
            "version": spec.version,
            "config": spec.config,
            "upstream": {u: self.key(u) for u in spec.upstream},
            "inputs": self.inputs(name),
        }

    def run_config(self, name: str) -> Config:
        """The config stage ``name``'s run receives: the sections its key or an upstream key names, the others
        guarded (:mod:`pipeline.workflow.stage_config`)."""
        closure = [self.specs[n] for n in self.closure([name])]
        sections = declared_sections(spec.config for spec in closure) | {s for spec in closure for s in spec.reads}
        return stage_config(self.config, name, sections)

    def key(self, name: str) -> str:
        if name not in self._keys:
            material = canonical_json(self.key_material(name))
            self._keys[name] = hashlib.sha256(material.encode()).hexdigest()
        return self._keys[name]

    def closure(self, targets: Iterable[str]) -> list[str]:
        """The targets and everything upstream of them, in dependency order."""
        wanted: set[str] = set()

        def visit(name: str) -> None:
            if name not in self.specs:
                raise StageError(f"unknown stage {name!r} (stages: {', '.join(self.specs)})")
            if name not in wanted:
                wanted.add(name)
                for u in self.specs[name].upstream:
                    visit(u)

        for t in targets:
            visit(t)
        return [n for n in self.specs if n in wanted]

    # -------------------------------------------------------------------------------- status/plan
    def entry_dir(self, name: str) -> Path:
        return self.cache.entry(self.specs[name].folder, self.key(name))

    def hit(self, name: str) -> dict | None:
        """The manifest of a finished entry for ``name``'s key with all its outputs in place, or None."""
        return self.cache.hit(self.specs[name].folder, self.key(name), self.specs[name].outputs)

    def state(self, name: str) -> str:
        """``cached``; ``missing (<output> not found)`` when the entry's manifest is in place but an output is gone;
        else :meth:`staleness`."""
        manifest = self.cache.manifest(self.specs[name].folder, self.key(name))
        if manifest is None:
            return self.staleness(name)
        gone = missing_outputs(self.entry_dir(name), manifest, self.specs[name].outputs)
        return f"missing ({', '.join(gone)} not found)" if gone else "cached"

    def newest_manifest(self, name: str) -> dict | None:
        for manifest in self.cache.manifests(self.specs[name].folder):
            if manifest.get("stage") == name:
                return manifest
        return None

    def staleness(self, name: str) -> str:
        """Why the newest earlier run of ``name`` is not a hit ("missing" if there is none)."""
        previous = self.newest_manifest(name)
        if previous is None:
            return "missing"
        now = self.key_material(name)
        reasons = []
        if previous.get("version") != now["version"]:
            reasons.append(f"code version {previous.get('version')} -> {now['version']}")
        old_cfg, new_cfg = _flatten(previous.get("config", {})), _flatten(now["config"])
        changed = sorted(k for k in old_cfg.keys() | new_cfg.keys() if old_cfg.get(k, None) != new_cfg.get(k, None))
        reasons.extend(changed)
        for u, key in now["upstream"].items():
            if previous.get("upstream", {}).get(u) != key:
                reasons.append(f"upstream {u}")
        if previous.get("inputs", {}) != now["inputs"]:
            reasons.append("input files")
        return f"stale ({', '.join(reasons) or 'key changed'})"

    def status(self) -> list[tuple[str, str, str]]:
        """``(stage, state, where)`` per stage: ``cached``, ``missing`` or ``stale (<what changed>)``."""
        rows = []
        for name in self.specs:
            state = self.state(name)
            rows.append((name, state, str(self.entry_dir(name)) if state == "cached" else ""))
        return rows

    def plan(self, targets: Iterable[str], force: Iterable[str] = ()) -> list[PlanItem]:
        force = set(force)
        items = []
        for name in self.closure(targets):
            state = "forced" if name in force else self.state(name)
            items.append(PlanItem(name, "cached", "") if state == "cached" else PlanItem(name, "run", state))
        return items

    # ------------------------------------------------------------------------------------- running
    def run(self, targets: Iterable[str], force: Iterable[str] = (), dry_run: bool = False) -> dict[str, Path]:
        """Bring ``targets`` (and what they need) up to date; returns each stage's output folder."""
        plan = self.plan(targets, force)
        if dry_run:
            for item in plan:
                if item.action == "cached":
                    log.info("%s: cached, would not run (%s)", item.name, self.entry_dir(item.name))
                else:
                    log.info("%s: would run (%s)", item.name, item.reason)
            return {}
        outputs: dict[str, Path] = {}
        for item in plan:
            outputs[item.name] = self._run_one(item, outputs)
        return outputs

    def _run_one(self, item: PlanItem, outputs: dict[str, Path]) -> Path:
        spec = self.specs[item.name]
        key = self.key(item.name)
        if item.action == "cached":
            manifest = self.hit(item.name)
            log.info("%s: cached (key %s, computed %s): nothing to do", spec.name, key[:KEY_DIGITS], manifest["ended"])
            return self.entry_dir(item.name)
        ctx = distributed.context(cuda=distributed.trains_on_cuda(self.config)) if spec.distributed else None
        if ctx is not None and ctx.enabled and not ctx.is_writer:
            return self._join_distributed(spec, key, outputs)

        def waiting() -> None:
            log.info("%s: another process is computing key %s; waiting for it", spec.name, key[:KEY_DIGITS])

        with self.cache.lock(spec.folder, key, on_wait=waiting):
            manifest = self.hit(item.name)
            if manifest is not None and item.reason != "forced":
                log.info("%s: computed by another process meanwhile (key %s); reusing it", spec.name, key[:KEY_DIGITS])
                return self.entry_dir(item.name)
            out_dir = self.cache.prepare_partial(spec.folder, key, resume=spec.resumable)
            if ctx is not None:
                distributed.barrier()  # the other ranks may now read the partial folder (a checkpoint to resume)
            log.info("%s: running (%s) -> %s", spec.name, item.reason, self.entry_dir(item.name))
            started, t0 = _now(), time.perf_counter()
            stage_run = StageRun(spec.name, key, out_dir, self.run_config(spec.name),
                                 {u: outputs[u] for u in spec.upstream})
            result = spec.run(stage_run) or {}
            manifest = {
                "stage": spec.name,
                "key": key,
                **{k: v for k, v in self.key_material(item.name).items() if k != "stage"},
                "outputs": _outputs_written(spec, out_dir),
                "result": result,
                "warnings": stage_run.warnings,
                "versions": _package_versions(),
                "started": started,
                "ended": _now(),
                "duration_s": round(time.perf_counter() - t0, 3),
                "host": socket.gethostname(),
                "pid": os.getpid(),
            }
            entry = self.cache.commit(spec.folder, key, manifest)
            if ctx is not None:
                distributed.barrier()  # committed: the other ranks may return
            log.info("%s: done in %.1f s", spec.name, manifest["duration_s"])
            return entry

    def _join_distributed(self, spec: StageSpec, key: str, outputs: dict[str, Path]) -> Path:
        """A rank other than 0 trains with rank 0 in its partial folder, writes nothing, returns after the commit."""
        distributed.barrier()
        stage_run = StageRun(spec.name, key, self.cache.partial(spec.folder, key), self.run_config(spec.name),
                             {u: outputs[u] for u in spec.upstream})
        spec.run(stage_run)
        distributed.barrier()
        return self.cache.entry(spec.folder, key)

