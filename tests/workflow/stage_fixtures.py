"""Small stages for testing the cache and the runner without the real pipeline.

``toy_specs(config, log_path)`` builds a chain ``a -> b -> c``: ``a`` reads ``synth``, ``b`` reads ``dataset``
and ``ingest.jobs`` reads nothing else; ``c`` reads ``ingest``. Every run appends its stage name to
``log_path`` so tests can count the work done. Run as a script it executes one pipeline run in its own
process (used by the SIGKILL and lock tests)::

    python tests/stage_fixtures.py WORKDIR LOG_PATH MODE

MODE ``slow`` makes stage ``a`` write 50 files with a pause after each, ``resumable`` does the same but keeps
the partial folder and skips files already written, ``sleep`` pauses 1.5 s inside ``a``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from pipeline.config import Config, to_plain
from pipeline.workflow.runner import Pipeline, StageRun, StageSpec


def _append(log_path: Path, line: str) -> None:
    with open(log_path, "a") as f:
        f.write(line + "\n")


def toy_specs(config: Config, log_path: Path, mode: str = "fast") -> list[StageSpec]:
    def run_a(run: StageRun) -> dict:
        _append(log_path, "a")
        if mode == "sleep":
            time.sleep(1.5)
        count = 50 if mode in ("slow", "resumable") else 1
        skipped = 0
        for i in range(count):
            part = run.out_dir / f"part{i:03d}.txt"
            if mode == "resumable" and part.exists():
                skipped += 1
                continue
            part.write_text(f"{config.synth.seed} {i}\n")
            if mode in ("slow", "resumable"):
                _append(log_path, f"a-part{i}")
                time.sleep(0.02)
        (run.out_dir / "value.txt").write_text(str(config.synth.frames))
        return {"files": count, "skipped": skipped}

    def run_b(run: StageRun) -> dict:
        _append(log_path, "b")
        upstream = (run.upstream["a"] / "value.txt").read_text()
        (run.out_dir / "value.txt").write_text(upstream + "+b")
        return {}

    def run_c(run: StageRun) -> dict:
        _append(log_path, "c")
        (run.out_dir / "value.txt").write_text((run.upstream["b"] / "value.txt").read_text() + "+c")
        return {}

    return [
        StageSpec("a", "a", 1, {"synth": to_plain(config.synth)}, run_a, resumable=mode == "resumable"),
        StageSpec("b", "b", 1, {"dataset": to_plain(config.dataset), "ingest.jobs": config.ingest.jobs}, run_b, ("a",)),
        StageSpec("c", "c", 1, {"ingest": to_plain(config.ingest)}, run_c, ("b",)),
    ]


def main(argv: list[str]) -> None:
    import logging

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    workdir, log_path, mode = Path(argv[0]), Path(argv[1]), argv[2]
    config = Config()
    Pipeline(config, workdir, toy_specs(config, log_path, mode)).run(["c"])


if __name__ == "__main__":
    main(sys.argv[1:])
