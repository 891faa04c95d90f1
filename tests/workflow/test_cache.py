"""The stage cache: keys, hits, atomic commits, locking, status, --force and --dry-run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline.config import Config, config_from_dict, load_config
from pipeline.workflow.cache import KEY_DIGITS, MANIFEST
from pipeline.workflow.runner import Pipeline, canonical_json
from tests.workflow.stage_fixtures import toy_specs

FIXTURE_SCRIPT = Path(__file__).parent / "stage_fixtures.py"


def make(tmp_path: Path, config: Config | None = None, mode: str = "fast") -> tuple[Pipeline, Path]:
    config = config or Config()
    log_path = tmp_path / "work.log"
    return Pipeline(config, tmp_path / "work", toy_specs(config, log_path, mode)), log_path


def work_done(log_path: Path) -> list[str]:
    return log_path.read_text().split() if log_path.exists() else []


def test_canonical_json_ignores_key_order() -> None:
    assert canonical_json({"b": 1, "a": {"d": 2.5, "c": [1, 2]}}) == '{"a":{"c":[1,2],"d":2.5},"b":1}'


def test_same_config_same_key_whatever_the_yaml_formatting(tmp_path: Path) -> None:
    one = tmp_path / "one.yaml"
    two = tmp_path / "two.yaml"
    one.write_text("synth:\n  seed: 3\n  frames: 10\ningest:\n  jobs: 4\n")
    two.write_text("# a comment\ningest: {jobs: 4}   # inline\nsynth:\n    frames: 10\n    seed: 3\n")
    keys_one = {n: make(tmp_path, load_config(one))[0].key(n) for n in "abc"}
    keys_two = {n: make(tmp_path, load_config(two))[0].key(n) for n in "abc"}
    assert keys_one == keys_two
    assert all(len(k) == 64 for k in keys_one.values())


def test_changed_field_changes_its_stage_and_everything_downstream(tmp_path: Path) -> None:
    base = {n: make(tmp_path)[0].key(n) for n in "abc"}
    frames = {n: make(tmp_path, config_from_dict({"synth": {"frames": 7}}))[0].key(n) for n in "abc"}
    assert all(frames[n] != base[n] for n in "abc")
    # ingest.jobs is read by b (and c through it); ingest.split_seed only by c
    jobs = {n: make(tmp_path, config_from_dict({"ingest": {"jobs": 5}}))[0].key(n) for n in "abc"}
    assert jobs["a"] == base["a"] and jobs["b"] != base["b"] and jobs["c"] != base["c"]
    seed = {n: make(tmp_path, config_from_dict({"ingest": {"split_seed": 9}}))[0].key(n) for n in "abc"}
    assert seed["a"] == base["a"] and seed["b"] == base["b"] and seed["c"] != base["c"]
    # a field no stage reads changes nothing
    lr = {n: make(tmp_path, config_from_dict({"train": {"lr": 0.1}}))[0].key(n) for n in "abc"}
    assert lr == base


def test_run_writes_outputs_and_a_complete_manifest(tmp_path: Path) -> None:
    pipeline, log_path = make(tmp_path)
    outputs = pipeline.run(["c"])
    assert (outputs["c"] / "value.txt").read_text() == "200+b+c"
    assert work_done(log_path) == ["a", "b", "c"]
    manifest = json.loads((outputs["b"] / MANIFEST).read_text())
    assert manifest["stage"] == "b" and manifest["key"] == pipeline.key("b")
    assert manifest["upstream"] == {"a": pipeline.key("a")}
    assert manifest["config"]["ingest.jobs"] == 2
    for field in ("version", "inputs", "versions", "started", "ended", "host", "result", "warnings"):
        assert field in manifest
    assert manifest["versions"]["numpy"]
    assert outputs["a"].name == pipeline.key("a")[:KEY_DIGITS]
    assert not list((tmp_path / "work" / "a").glob("*.partial"))


def test_rerun_is_a_hit_that_does_no_work_and_says_so(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    pipeline, log_path = make(tmp_path)
    pipeline.run(["c"])
    caplog.set_level("INFO", logger="calibpipe")
    again, _ = make(tmp_path)
    again.run(["c"])
    assert work_done(log_path) == ["a", "b", "c"]
    assert "c: cached" in caplog.text and "nothing to do" in caplog.text


def test_force_recomputes_only_the_forced_stage(tmp_path: Path) -> None:
    pipeline, log_path = make(tmp_path)
    pipeline.run(["c"])
    first = json.loads((pipeline.entry_dir("b") / MANIFEST).read_text())["ended"]
    pipeline.run(["b"], force=["b"])
    assert work_done(log_path) == ["a", "b", "c", "b"]
    assert json.loads((pipeline.entry_dir("b") / MANIFEST).read_text())["ended"] > first
    assert not [p for p in (tmp_path / "work" / "b").iterdir() if "retired" in p.name or "partial" in p.name]


def test_dry_run_changes_nothing(tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level("INFO", logger="calibpipe")
    pipeline, log_path = make(tmp_path)
    assert pipeline.run(["c"], dry_run=True) == {}
    assert not (tmp_path / "work").exists() and work_done(log_path) == []
    assert "a: would run (missing)" in caplog.text
    pipeline.run(["a"])
    caplog.clear()
    stale, _ = make(tmp_path, config_from_dict({"ingest": {"jobs": 3}}))
    stale.run(["c"], dry_run=True)
    assert "a: cached, would not run" in caplog.text
    assert "b: would run (stale (ingest.jobs))" not in caplog.text  # b never ran: missing, not stale
    assert "b: would run (missing)" in caplog.text


def test_status_reports_cached_missing_and_stale_with_the_changed_keys(tmp_path: Path) -> None:
    pipeline, _ = make(tmp_path)
    assert [s for _, s, _ in pipeline.status()] == ["missing", "missing", "missing"]
    pipeline.run(["c"])
    assert [s for _, s, _ in make(tmp_path)[0].status()] == ["cached", "cached", "cached"]
    changed, _ = make(tmp_path, config_from_dict({"synth": {"frames": 9, "seed": 4}, "ingest": {"split_seed": 2}}))
    rows = {name: state for name, state, _ in changed.status()}
    assert rows["a"] == "stale (synth.frames, synth.seed)"
    assert rows["b"] == "stale (upstream a)"
    assert rows["c"] == "stale (ingest.split_seed, upstream b)"


def test_an_entry_whose_output_was_deleted_is_missing_and_recomputed(tmp_path: Path,
                                                                     caplog: pytest.LogCaptureFixture) -> None:
    pipeline, log_path = make(tmp_path)
    pipeline.run(["c"])
    manifest = json.loads((pipeline.entry_dir("a") / MANIFEST).read_text())
    assert manifest["outputs"] == ["part000.txt", "value.txt"]  # what the run left, recorded at the commit
    (pipeline.entry_dir("a") / "value.txt").unlink()  # the manifest stays
    again, _ = make(tmp_path)
    assert again.hit("a") is None
    assert [s for _, s, _ in again.status()] == ["missing (value.txt not found)", "cached", "cached"]
    caplog.set_level("INFO", logger="calibpipe")
    again.run(["c"])
    assert work_done(log_path) == ["a", "b", "c", "a"]  # same key: b and c are still hits
    assert "a: running (missing (value.txt not found))" in caplog.text
    assert (again.entry_dir("a") / "value.txt").read_text() == "200"
    assert [s for _, s, _ in make(tmp_path)[0].status()] == ["cached", "cached", "cached"]


def test_declared_outputs_are_required_also_by_a_manifest_that_does_not_list_them(tmp_path: Path) -> None:
    import dataclasses

    pipeline, _ = make(tmp_path)
    pipeline.run(["a"])
    path = pipeline.entry_dir("a") / MANIFEST
    manifest = json.loads(path.read_text())
    del manifest["outputs"]  # as written before manifests listed their outputs
    path.write_text(json.dumps(manifest))
    config = Config()
    specs = toy_specs(config, tmp_path / "work.log")
    declared = [dataclasses.replace(specs[0], outputs=("value.txt", "result.zarr"))] + specs[1:]
    assert Pipeline(config, tmp_path / "work", specs).hit("a") is not None
    assert Pipeline(config, tmp_path / "work", declared).status()[0][1] == "missing (result.zarr not found)"


def _start(tmp_path: Path, mode: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    return subprocess.Popen(
        [sys.executable, str(FIXTURE_SCRIPT), str(tmp_path / "work"), str(tmp_path / "work.log"), mode],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True,
    )


def _wait_for_parts(log_path: Path, count: int, timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sum(1 for w in work_done(log_path) if w.startswith("a-part")) >= count:
            return
        time.sleep(0.01)
    raise AssertionError(f"worker did not write {count} parts in {timeout} s")


@pytest.mark.parametrize("kill_after_parts", [1, 25])
def test_sigkill_leaves_no_false_hit_and_the_rerun_succeeds(tmp_path: Path, kill_after_parts: int) -> None:
    proc = _start(tmp_path, "slow")
    _wait_for_parts(tmp_path / "work.log", kill_after_parts)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    pipeline, log_path = make(tmp_path, mode="slow")
    assert pipeline.hit("a") is None
    assert not pipeline.entry_dir("a").exists()
    assert pipeline.cache.partial("a", pipeline.key("a")).exists()  # the debris is there, but is no hit
    assert [s for _, s, _ in pipeline.status()][0] == "missing"
    pipeline.run(["c"])
    assert len(list(pipeline.entry_dir("a").glob("part*.txt"))) == 50
    assert (pipeline.entry_dir("c") / "value.txt").read_text() == "200+b+c"


def test_resumable_stage_continues_after_sigkill(tmp_path: Path) -> None:
    proc = _start(tmp_path, "resumable")
    _wait_for_parts(tmp_path / "work.log", 20)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    done_before = sum(1 for w in work_done(tmp_path / "work.log") if w.startswith("a-part"))
    pipeline, log_path = make(tmp_path, mode="resumable")
    pipeline.run(["a"])
    manifest = pipeline.hit("a")
    assert manifest["result"]["skipped"] >= done_before - 1  # the part being written at the kill is redone
    assert manifest["result"]["skipped"] >= 19
    assert len(list(pipeline.entry_dir("a").glob("part*.txt"))) == 50


def test_two_processes_on_one_key_compute_it_once(tmp_path: Path) -> None:
    first = _start(tmp_path, "sleep")
    time.sleep(0.3)
    second = _start(tmp_path, "sleep")
    out_first, _ = first.communicate(timeout=60)
    out_second, _ = second.communicate(timeout=60)
    assert first.returncode == 0 and second.returncode == 0, out_first + out_second
    assert work_done(tmp_path / "work.log").count("a") == 1
    assert work_done(tmp_path / "work.log").count("c") == 1
    assert "waiting" in out_first + out_second
    assert "computed by another process meanwhile" in out_first + out_second


def test_regression_check_passes_fails_and_names_missing_metrics(tmp_path: Path) -> None:
    from pipeline.errors import InputError
    from pipeline.workflow.regression import check_thresholds

    pipeline, _ = make(tmp_path)
    pipeline.run(["a"])
    (pipeline.entry_dir("a") / "metrics.json").write_text('{"chain": {"mean": {"rotation_deg": 0.8}}, "axes": [1, 2]}')
    check = {"stage": "a", "file": "metrics.json", "metric": "chain.mean.rotation_deg"}
    assert check_thresholds(pipeline, [{**check, "max": 1.0}]) == []
    assert check_thresholds(pipeline, [{**check, "max": 0.5}]) == [
        "a/metrics.json:chain.mean.rotation_deg = 0.8 > max 0.5"
    ]
    assert check_thresholds(pipeline, [{**check, "metric": "axes.1", "min": 3}]) == [
        "a/metrics.json:axes.1 = 2 < min 3"
    ]
    with pytest.raises(InputError, match="no metric chain.median"):
        check_thresholds(pipeline, [{**check, "metric": "chain.median.x", "max": 1}])
    with pytest.raises(InputError, match="stage b has no cached output"):
        check_thresholds(pipeline, [{**check, "stage": "b", "max": 1}])
    relative = {**check, "metric": "axes.0", "relative_to": "axes.1"}  # 1 / 2
    assert check_thresholds(pipeline, [{**relative, "max": 0.5}]) == []
    assert check_thresholds(pipeline, [{**relative, "max": 0.4}]) == ["a/metrics.json:axes.0 / axes.1 = 0.5 > max 0.4"]
    with pytest.raises(InputError, match="no metric axes.5"):
        check_thresholds(pipeline, [{**relative, "relative_to": "axes.5", "max": 1}])
    with pytest.raises(InputError, match="metric chain.mean is not a number"):
        check_thresholds(pipeline, [{**relative, "relative_to": "chain.mean", "max": 1}])
