"""The on-disk stage cache: one folder per (stage, key), committed atomically, with a provenance manifest.

Layout under the work directory::

    <workdir>/<folder>/<key16>/              a finished output (a *hit*), always holding manifest.json
    <workdir>/<folder>/<key16>.partial/      work in progress (never a hit; resumable stages continue it)
    <workdir>/<folder>/<key16>.lock          an advisory lock (fcntl.flock) held while computing

``key16`` is the first 16 hex digits of the stage key (the manifest holds the full SHA-256). A stage writes
into ``.partial``; ``manifest.json`` is written last, then the folder is renamed into place, so a process killed
at any point (SIGKILL included) leaves no false hit. The lock makes two processes asking for the same key compute
it once: the second waits, then finds the hit. Locks are released by the kernel when a process dies.

The manifest lists the entry's ``outputs`` (top-level names; :func:`entry_outputs`). An entry whose manifest is in
place but one of those outputs is gone (a deleted ``store.zarr``) is no hit either (:func:`missing_outputs`): it shows
as ``missing`` and is computed again. Manifests written before they listed outputs are checked against the outputs
their stage declares, if any.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from pipeline.core.atomic_files import write_json_atomic
from pipeline.core.file_lock import exclusive_lock

MANIFEST = "manifest.json"
KEY_DIGITS = 16


def read_manifest(entry: Path) -> dict | None:
    """The manifest of a cache entry, or None when there is none or it is unreadable."""
    try:
        with open(entry / MANIFEST) as f:
            data = json.load(f)
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def entry_outputs(folder: Path) -> list[str]:
    """The top-level names a run left in its output folder, the manifest aside, sorted: what the manifest records as
    the entry's ``outputs`` when its stage declares none."""
    return sorted(p.name for p in folder.iterdir() if p.name != MANIFEST)


def missing_outputs(entry: Path, manifest: dict, declared: Iterable[str] = ()) -> list[str]:
    """The outputs of a finished entry that are not there: those its manifest lists and those its stage declares
    (each once, in that order). An empty list when everything is in place."""
    listed = manifest.get("outputs")
    names = [n for n in listed if isinstance(n, str)] if isinstance(listed, list) else []
    return [n for n in dict.fromkeys([*names, *declared]) if not (entry / n).exists()]


class StageCache:
    """Entries of one work directory. All paths are derived from ``(folder, key)``."""

    def __init__(self, workdir: str | Path) -> None:
        self.workdir = Path(workdir)

    def entry(self, folder: str, key: str) -> Path:
        return self.workdir / folder / key[:KEY_DIGITS]

    def partial(self, folder: str, key: str) -> Path:
        return self.workdir / folder / f"{key[:KEY_DIGITS]}.partial"

    def manifest(self, folder: str, key: str) -> dict | None:
        """The manifest of the entry for ``key``, or None when it has none (or one of another key); its outputs may
        be gone (:meth:`hit` checks them)."""
        manifest = read_manifest(self.entry(folder, key))
        if manifest is None or manifest.get("key") != key:
            return None
        return manifest

    def hit(self, folder: str, key: str, declared: Iterable[str] = ()) -> dict | None:
        """The manifest of a finished entry for ``key``, or None: a folder without a valid manifest is no hit, nor
        one that lacks an output its manifest lists or its stage declares (``declared``)."""
        manifest = self.manifest(folder, key)
        if manifest is None or missing_outputs(self.entry(folder, key), manifest, declared):
            return None
        return manifest

    @contextlib.contextmanager
    def lock(self, folder: str, key: str, on_wait: Any = None) -> Iterator[None]:
        """Hold the entry's lock (:func:`~pipeline.core.file_lock.exclusive_lock`); ``on_wait()`` is called once if
        another process holds it."""
        with exclusive_lock(self.workdir / folder / f"{key[:KEY_DIGITS]}.lock", on_wait):
            yield

    def prepare_partial(self, folder: str, key: str, resume: bool) -> Path:
        """The ``.partial`` folder to compute into (call with the lock held); emptied unless ``resume``."""
        partial = self.partial(folder, key)
        if partial.exists() and not resume:
            shutil.rmtree(partial)
        partial.mkdir(parents=True, exist_ok=True)
        (partial / MANIFEST).unlink(missing_ok=True)
        return partial

    def commit(self, folder: str, key: str, manifest: dict) -> Path:
        """Write the manifest into ``.partial`` and rename it into place, replacing an older entry (``--force``)."""
        partial = self.partial(folder, key)
        write_json_atomic(partial / MANIFEST, manifest)
        entry = self.entry(folder, key)
        if entry.exists():
            retired = entry.with_name(f"{entry.name}.retired-{os.getpid()}")
            os.rename(entry, retired)
            os.rename(partial, entry)
            shutil.rmtree(retired, ignore_errors=True)
        else:
            os.rename(partial, entry)
        return entry

    def manifests(self, folder: str) -> list[dict]:
        """All finished manifests under ``folder``, newest (by end time) first."""
        root = self.workdir / folder
        found = []
        if root.is_dir():
            for entry in root.iterdir():
                if entry.is_dir() and len(entry.name) == KEY_DIGITS:
                    manifest = read_manifest(entry)
                    if manifest is not None:
                        found.append(manifest)
        found.sort(key=lambda m: str(m.get("ended", "")), reverse=True)
        return found
