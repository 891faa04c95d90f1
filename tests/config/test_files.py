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


def run_cli(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=60)


@pytest.mark.parametrize("tag", ["!!python/object/apply:os.system", "!!python/object/new:os.system",
                                 "!!python/name:os.system", "!!python/module:os"])
def test_python_tags_are_refused_and_never_run(tmp_path: Path, tag: str) -> None:
    marker = tmp_path / "ran"
    write(tmp_path / "evil.yaml", f"train: {{lr: {tag} ['touch {marker}']}}\n")
    done = run_cli(["--config", "evil.yaml", "config", "show"], tmp_path)
    assert done.returncode == 2 and not marker.exists() and done.stdout == ""
    assert done.stderr.splitlines() == ["error: evil.yaml: not valid YAML at line 1"]
    done = run_cli(["--set", f"train.lr={tag} ['touch {marker}']", "config", "show"], tmp_path)
    assert done.returncode == 2 and not marker.exists() and len(done.stderr.splitlines()) == 1
    assert done.stderr.startswith("error: train.lr: expected a positive float, got \"!!python/")


def test_binary_in_a_config_file_is_refused_in_one_line(tmp_path: Path) -> None:
    write(tmp_path / "bin.yaml", "dataset: {root: !!binary L2V0Yy9wYXNzd2Q=}\n")
    done = run_cli(["--config", "bin.yaml", "config", "show"], tmp_path)
    assert done.returncode == 2
    assert done.stderr.splitlines() == ["error: bin.yaml: dataset.root: expected a string or null, got b'/etc/passwd'"]


def test_a_base_that_is_not_a_config_is_refused_without_its_content(tmp_path: Path) -> None:
    (tmp_path / "etc").mkdir()
    write(tmp_path / "etc" / "hostname", "secret-host-name\n")
    (tmp_path / "a" / "b").mkdir(parents=True)
    child = write(tmp_path / "a" / "b" / "child.yaml", "base: ../../etc/hostname\n")
    with pytest.raises(ConfigError) as info:
        load_config(child)
    assert str(info.value) == f"{child.parent / '../../etc/hostname'}: expected a mapping of config sections, got str"
    assert "secret" not in str(info.value)
    if Path("/etc/passwd").is_file():
        write(tmp_path / "passwd.yaml", "base: /etc/passwd\n")
        done = run_cli(["--config", "passwd.yaml", "config", "show"], tmp_path)
        assert done.returncode == 2 and len(done.stderr.splitlines()) == 1 and done.stdout == ""
        assert done.stderr.startswith("error: /etc/passwd: ") and "root" not in done.stderr


def test_bases_that_are_lists_or_come_back_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r'base: expected the name of a preset or a config file, got \["tiny", '
                                          r'"gpu"\]$'):
        load_config(write(tmp_path / "list.yaml", "base: [tiny, gpu]\n"))
    with pytest.raises(ConfigError, match=r"self.yaml: base: self.yaml makes a cycle of bases \(self.yaml -> "
                                          r"self.yaml\)$"):
        load_config(write(tmp_path / "self.yaml", "base: self.yaml\n"))
    write(tmp_path / "one.yaml", "base: two\n")
    write(tmp_path / "two.yaml", "base: three.yaml\n")
    write(tmp_path / "three.yaml", "base: one.yaml\n")
    with pytest.raises(ConfigError, match=r"makes a cycle of bases \(one.yaml -> two.yaml -> three.yaml -> "
                                          r"one.yaml\)$"):
        load_config(tmp_path / "one.yaml")


@pytest.mark.parametrize(
    ("assignment", "message"),
    [
        ("__class__=1", "--set __class__: unknown key __class__ (expected one of: synth, dataset,"),
        ("train.__dict__=1", "--set train.__dict__: unknown key train.__dict__ (expected one of: batch_size,"),
        ("stages.0.__class__=1", "--set stages.0.__class__: unknown key stages.0.__class__ (expected one of: name,"),
        ("train.lr.__class__=1", "--set train.lr.__class__: unknown key train.lr.__class__ (expected one of: no "
                                 "sub-keys)"),
        ("stages.5.epochs=1", "--set stages.5.epochs: index 5 out of range (the list has 5 items)"),
        ("stages.99999999999999999999.epochs=1", "--set stages.99999999999999999999.epochs: index "
                                                 "99999999999999999999 out of range (the list has 5 items)"),
        ("stages.-1.epochs=1", "--set stages.-1.epochs: stages.-1 must be a list index"),
        ("stages.x.epochs=1", "--set stages.x.epochs: stages.x must be a list index"),
        ("dataset.sequences.0=a", "--set dataset.sequences.0: index 0 out of range (the list has 0 items)"),
        ("train..lr=1", "--set train..lr=1: expected key.path=value"),
        (".lr=1", "--set .lr=1: expected key.path=value"),
        ("train.=1", "--set train.=1: expected key.path=value"),
        ("=1", "--set =1: expected key.path=value"),
        ("train.lr", "--set train.lr: expected key.path=value"),
    ],
)
def test_odd_set_keys_are_one_line_errors(assignment: str, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(None, [assignment])
    assert str(info.value).startswith(message) and "\n" not in str(info.value)


def test_a_bad_set_value_is_not_blamed_on_the_config_file(tmp_path: Path) -> None:
    child = write(tmp_path / "child.yaml", "base: tiny\ntrain: {lr: fast}\n")
    with pytest.raises(ConfigError, match=r'^\S*child.yaml: train.lr: expected a positive float, got "fast"$'):
        load_config(child)
    with pytest.raises(ConfigError, match=r'^train.lr: expected a positive float, got "slow"$'):
        load_config(child, ["train.lr=slow"])
    with pytest.raises(ConfigError, match=r"^stages.1: expected a mapping, got null$"):
        load_config(child, ["stages=[{name: a}, null]"])
    with pytest.raises(ConfigError, match=r"^stages.0.lr_milestones.1: expected an integer with 0 <= value <= "
                                          r"10000000, got -3$"):
        load_config(child, ["stages.0.lr_milestones=[5, -3]"])
