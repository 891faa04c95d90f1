"""Config files: presets that name a ``base:``, lists replaced whole, the errors for an unknown base and a cycle,
and where each value came from."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.config import find_config, load_config, preset_names, resolve_config
from pipeline.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_a_file_gives_only_what_differs_from_its_base(tmp_path: Path) -> None:
    child = write(tmp_path / "child.yaml", "base: tiny\nsynth: {frames: 7}\ntrain: {lr: 2.0e-3}\n")
    tiny, config = load_config(find_config("tiny")), load_config(child)
    assert config.synth.frames == 7 and config.synth.width == tiny.synth.width == 320
    assert config.train.lr == 2e-3 and config.train.batch_size == tiny.train.batch_size == 16
    assert config.stages == tiny.stages


def test_a_list_is_replaced_whole_and_bases_chain(tmp_path: Path) -> None:
    middle = write(tmp_path / "middle.yaml", "base: tiny\nstages:\n  - {name: only, max_translation_m: 0.1, "
                                             "max_rotation_deg: 1.0, epochs: 2}\n")
    child = write(tmp_path / "child.yaml", "base: middle.yaml\nmodel: {dropout: 0.5}\n")  # relative to child.yaml
    config = load_config(child)
    assert [s.name for s in config.stages] == ["only"] and config.stages[0].translation_axes == ("x", "y", "z")
    assert config.model.dropout == 0.5 and config.model.width_multiplier == 0.25  # from tiny, two bases up
    assert load_config(middle).model.dropout == 0.0


def test_the_shipped_presets_inherit() -> None:
    offsets, bench, tiny = (load_config(find_config(name)) for name in ("cpu-offsets", "cpu-bench", "tiny"))
    assert offsets.synth == bench.synth and bench.synth.sequences == 10 and bench.synth.width == 384 != tiny.synth.width
    assert offsets.model.width_multiplier == tiny.model.width_multiplier and offsets.model.decoder_context == "lidar"
    assert (offsets.train.lr_gamma, bench.train.lr_gamma, offsets.train.scl_batch_size) == (0.5, 0.3, 4)
    assert "regression" not in preset_names() and {"default", "tiny", "cpu-bench", "cpu-offsets"} <= set(preset_names())


def test_an_unknown_base_and_a_cycle_are_one_line_errors(tmp_path: Path) -> None:
    unknown = write(tmp_path / "unknown.yaml", "base: no-such-preset\n")
    with pytest.raises(ConfigError, match=r"unknown.yaml: base: no-such-preset: no such file \(built-in configs: "
                                          r"cpu-bench, cpu-bench-learn, cpu-learn, cpu-offsets, default, gpu, kitti, "
                                          r"tiny\)$"):
        load_config(unknown)
    write(tmp_path / "a.yaml", "base: b.yaml\n")
    write(tmp_path / "b.yaml", "base: a.yaml\n")
    cycle = r"b.yaml: base: a.yaml makes a cycle of bases \(a.yaml -> b.yaml -> a.yaml\)"
    with pytest.raises(ConfigError, match=cycle):
        load_config(tmp_path / "a.yaml")
    with pytest.raises(ConfigError, match=r"base: expected the name of a preset or a config file, got \[1\]"):
        load_config(write(tmp_path / "bad.yaml", "base: [1]\n"))


def test_the_cli_prints_the_base_error_in_one_line(tmp_path: Path) -> None:
    write(tmp_path / "x.yaml", "base: nowhere\n")
    done = subprocess.run([sys.executable, "-m", "pipeline", "--config", "x.yaml", "config", "show"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.splitlines() == ["error: x.yaml: base: nowhere: no such file (built-in configs: cpu-bench, "
                                        "cpu-bench-learn, cpu-learn, cpu-offsets, default, gpu, kitti, tiny)"]


def test_sources_name_default_base_file_and_set(tmp_path: Path) -> None:
    child = write(tmp_path / "child.yaml", "base: tiny\nsynth: {frames: 7}\n")
    _, sources = resolve_config(child, ["train.lr=0.01", "stages.1.epochs=9"])
    assert [layer.label for layer in sources.layers] == ["base tiny", f"file {child}"]
    assert sources.source_of("synth.frames") == f"file {child}"
    assert sources.source_of("synth.width") == "base tiny"
    assert sources.source_of("synth.seed") == "default"
    assert sources.source_of("train.lr") == "--set" and sources.source_of("stages.1.epochs") == "--set"
    assert sources.source_of("stages.0.epochs") == "base tiny"
    assert sources.source_of("stages.1.translation_axes") == "default"  # tiny's items leave it out


def test_a_replaced_list_leaves_out_what_its_items_do_not_give(tmp_path: Path) -> None:
    write(tmp_path / "b.yaml", "stages: [{name: a, epochs: 7}, {name: b, epochs: 8}]\n")
    child = write(tmp_path / "c.yaml", "base: b.yaml\nstages: [{name: a}]\n")
    config, sources = resolve_config(child)
    assert [(s.name, s.epochs) for s in config.stages] == [("a", 120)]
    assert sources.source_of("stages.0.name") == f"file {child}" and sources.source_of("stages.0.epochs") == "default"
    _, sources = resolve_config(child, ["stages.0={name: z}"])
    assert sources.source_of("stages.0.name") == "--set" and sources.source_of("stages.0.epochs") == "default"
    _, sources = resolve_config(child, ["train.lr_gamma=0.2"])
    assert sources.source_of("train.lr_gamma") == "--set" and sources.source_of("train.lr") == "default"


def test_an_empty_section_keeps_the_base_and_odd_yaml_is_a_config_error(tmp_path: Path) -> None:
    empty = write(tmp_path / "empty.yaml", "base: tiny\ntrain:\n  # lr: 1.0\n")
    config, sources = resolve_config(empty)
    assert config.train.batch_size == 16 and sources.source_of("train.batch_size") == "base tiny"
    dated = write(tmp_path / "dated.yaml", "base: tiny\ntrain: {lr: 2024-01-01}\n")
    with pytest.raises(ConfigError, match=r"dated.yaml: train.lr: expected a positive float, got "
                                          r"datetime.date\(2024, 1, 1\)"):
        load_config(dated)


def test_an_error_in_a_base_names_the_base(tmp_path: Path) -> None:
    write(tmp_path / "bad.yaml", "train: {lr: fast}\n")
    child = write(tmp_path / "child.yaml", "base: bad.yaml\nsynth: {frames: 3}\n")
    with pytest.raises(ConfigError, match=r"^\S*bad.yaml: train.lr: expected a positive float, got \"fast\"$"):
        load_config(child)


def test_config_lookup_prefers_a_path_then_the_working_directory_then_the_presets(tmp_path: Path,
                                                                                   monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "configs").mkdir()
    write(tmp_path / "configs" / "tiny.yaml", "synth: {frames: 5}\n")
    assert find_config("tiny") == Path("configs") / "tiny.yaml"  # the working directory's, as before
    child = write(tmp_path / "child.yaml", "base: tiny\n")
    assert load_config(child).synth.frames == 5  # a base is the preset, wherever one runs from
