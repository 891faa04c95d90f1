"""``config show --doc``: each resolved value with its help and where it came from."""

from __future__ import annotations

from pathlib import Path

from pipeline.cli import main
from pipeline.config import resolve_config
from pipeline.config.doc import field_lines, render_doc


def test_field_lines_walk_sections_and_list_items() -> None:
    config, _ = resolve_config(None)
    rows = {key: (value, text) for key, value, text in field_lines(config)}
    assert rows["synth.seed"] == (0, "RNG seed of the synthetic world; the same seed writes the same bytes")
    assert rows["stages.4.name"][0] == "10cm_1deg" and "stages.5.name" not in rows
    assert rows["train.pretrain"] == ([], rows["train.pretrain"][1])  # an empty list of sections is one line
    assert len(rows) == len(field_lines(config))


def test_doc_lines_give_value_source_and_help(tmp_path: Path, capsys) -> None:
    child = tmp_path / "child.yaml"
    child.write_text("base: tiny\nsynth: {frames: 7}\n")
    main(["--config", str(child), "--set", "train.lr=0.01", "config", "show", "--doc"])
    lines = {line.split(":", 1)[0]: line for line in capsys.readouterr().out.splitlines()}
    assert lines["synth.frames"].split("  # ") == ["synth.frames: 7".ljust(len(lines["synth.frames"].split("  # ")[0])),
                                                   f"[file {child}] camera frames per sequence"]
    assert lines["synth.width"].endswith("# [base tiny] rendered image width, pixels (intrinsics scale from "
                                         "RELLIS-3D's 1920)")
    assert lines["train.lr"].startswith("train.lr: 0.01 ") and "# [--set] Adam learning rate" in lines["train.lr"]
    assert "# [default] " in lines["synth.seed"]


def test_render_doc_has_one_line_per_field() -> None:
    config, sources = resolve_config(None)
    assert len(render_doc(config, sources).splitlines()) == len(field_lines(config))
