"""``calibpipe calibrate`` as a user runs it: one drive, a batch, no trained models, outputs refused before any work,
``--out`` on a folder, a link and an existing report, and a batch into a folder in use."""

from __future__ import annotations

import json
import os

import pytest

from pipeline.cli import main
from tests.calibrate.drives import rewrite_drive


def test_cli_single_drive_and_batch(drive, models, tmp_path, capsys):
    path, _ = drive
    main(["-q", "--set", "calibrate.min_frames=3", "--set", "calibrate.min_points_in_view=50", "--set",
          "calibrate.threads=1", "calibrate", str(path), "--out", str(tmp_path / "one.json"), "--models", str(models)])
    assert (tmp_path / "one.json").is_file() and "report:" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        main(
            [
                "-q",
                "calibrate",
                str(path),
                str(rewrite_drive(path, tmp_path / "copy.mcap")),
                "--out",
                str(tmp_path / "two.json"),
                "--models",
                str(models),
            ]
        )
    assert exit_info.value.code == 2
    assert capsys.readouterr().err == "error: 2 drives: use --out-dir DIR for one report per drive\n"
    with pytest.raises(SystemExit) as exit_info:
        main(["-q", "calibrate", str(path), "--out", str(tmp_path / "x.json"), "--models", str(tmp_path)])
    assert exit_info.value.code == 1
    assert capsys.readouterr().err.strip().startswith("error: --models") and not (tmp_path / "x.json").exists()
    with pytest.raises(SystemExit) as exit_info:
        main(["-q", "calibrate", str(path), "--out-dir", str(tmp_path / "many"), "--models", str(models),
              "--start-stage", "wide"])
    assert exit_info.value.code == 1 and not (tmp_path / "many").exists()
    assert capsys.readouterr().err == ("error: calibrate.start_stage: no model of the range 'wide' (the models are of: "
                                       "50cm_5deg, 20cm_2deg)\n")


def test_cli_without_trained_models_says_what_to_run(drive, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["-q", "--config", "tiny", "--workdir", str(tmp_path / "work"), "calibrate", str(drive[0]), "--out",
              str(tmp_path / "r.json")])
    assert exit_info.value.code == 1
    err = capsys.readouterr().err
    assert "is not trained for this config" in err and "calibpipe train --all-stages" in err
    assert "--no-chain to refine the initial guess on the drive alone" in err


def test_cli_no_chain_refines_the_initial_guess_alone(drive, tmp_path, capsys):
    path, _ = drive
    small = ["--set", "calibrate.min_frames=3", "--set", "calibrate.min_points_in_view=50"]
    main(["-q", *small, "calibrate", str(path), "--out", str(tmp_path / "r.json"), "--no-chain"])
    assert (tmp_path / "r.json").is_file() and "report:" in capsys.readouterr().out
    refused = [
        ([*small, "calibrate", str(path), "--no-chain", "--models", str(tmp_path)],
         "--no-chain runs no models: leave out --models and --start-stage"),
        ([*small, "--set", "calibrate.refine.enabled=false", "calibrate", str(path), "--no-chain"],
         "--no-chain refines the initial guess, but calibrate.refine.enabled is false"),
    ]
    for argv, message in refused:
        with pytest.raises(SystemExit) as exit_info:
            main(["-q", *argv, "--out", str(tmp_path / "x.json")])
        assert exit_info.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


FAST = ["-q", "--set", "calibrate.min_frames=3", "--set", "calibrate.min_points_in_view=50", "--set",
        "calibrate.threads=1", "--set", "calibrate.refine.enabled=false"]


def _refused(argv: list[str], capsys) -> tuple[int, str]:
    """The exit code and the one line of stderr of a command that fails."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: ") and "Traceback" not in err, err
    return exit_info.value.code, err.strip()


def test_cli_refuses_a_write_tf_over_its_own_outputs_before_any_work(drive, tmp_path, capsys):
    path, _ = drive
    empty = tmp_path / "no-models"  # were the models looked for first, this would fail with exit 1
    empty.mkdir()
    (tmp_path / "folder.mcap").mkdir()
    taken = tmp_path / "taken"
    (taken / path.stem / "tf.mcap").mkdir(parents=True)
    report, out_dir = tmp_path / "r.json", tmp_path / "batch"
    cases = [
        (["--out", str(report), "--write-tf", str(report)], f"--write-tf {report}: is the report --out writes"),
        (["--out", str(report), "--write-tf", str(tmp_path / "sub" / ".." / "r.json")], "is the report --out writes"),
        (["--out", str(report), "--write-tf", str(tmp_path / "r_overlay_1.png")], "is one of the overlay images"),
        (["--out", str(report), "--write-tf", str(tmp_path / "folder.mcap")], "is a folder"),
        (["--out", str(report), "--write-tf", str(path)], "is the drive being calibrated"),
        (["--out", str(path)], f"--out {path}: is the drive being calibrated"),
        (["--out-dir", str(out_dir), "--write-tf", "report.json"], "--write-tf report.json: is the name of each "
                                                                   "drive's report.json"),
        (["--out-dir", str(out_dir), "--write-tf", "report_edges_0.png"], "or its overlays"),
        (["--out-dir", str(out_dir), "--write-tf", "x/tf.mcap"], "in a batch it is a file name"),
        (["--out-dir", str(taken), "--write-tf", "tf.mcap"], f"{taken / path.stem / 'tf.mcap'} is a folder"),
    ]
    for options, message in cases:
        code, err = _refused([*FAST, "calibrate", str(path), "--models", str(empty), *options], capsys)
        assert code == 2 and message in err, (options, err)
    assert not report.exists() and not out_dir.exists() and path.stat().st_size > 0
    assert sorted(p.name for p in taken.iterdir()) == [path.stem]  # no summary, no lock: nothing ran


def test_cli_out_on_a_folder_a_link_and_an_existing_report(drive, models, tmp_path, capsys):
    path, _ = drive
    run = [*FAST, "calibrate", str(path), "--models", str(models), "--out"]
    (tmp_path / "folder.json").mkdir()
    code, err = _refused([*run, str(tmp_path / "folder.json")], capsys)
    assert code == 2 and "--out" in err and "folder.json" in err
    target = tmp_path / "elsewhere" / "kept.json"
    target.parent.mkdir()
    target.write_text("precious")
    (tmp_path / "link.json").symlink_to(target)
    main([*run, str(tmp_path / "link.json")])
    assert not (tmp_path / "link.json").is_symlink() and json.loads((tmp_path / "link.json").read_text())["result"]
    assert target.read_text() == "precious" and sorted(p.name for p in target.parent.iterdir()) == ["kept.json"]
    report = tmp_path / "r.json"
    main([*run, str(report)])
    old = tmp_path / "old.json"
    os.link(report, old)  # the same file under another name: an atomic replacement leaves it as it was
    before = old.read_text()
    main([*run, str(report)])
    assert old.read_text() == before and report.stat().st_ino != old.stat().st_ino
    assert json.loads(report.read_text())["result"]
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]
    capsys.readouterr()


def test_cli_a_second_batch_into_a_folder_in_use_says_so_in_one_line(drive, models, tmp_path, capsys):
    from pipeline.calibrate.batch import LOCK
    from pipeline.core.file_lock import exclusive_lock

    out_dir = tmp_path / "busy"
    with exclusive_lock(out_dir / LOCK):  # what a running batch holds
        code, err = _refused([*FAST, "calibrate", str(drive[0]), "--models", str(models), "--out-dir", str(out_dir)],
                             capsys)
    assert code == 1 and err == (f"error: {out_dir}: another calibrate batch is writing into this folder (wait "
                                 "until it ends, or give another --out-dir)")
    assert sorted(p.name for p in out_dir.iterdir()) == [LOCK]


def test_cli_options_are_held_to_their_config_keys_bounds(drive, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["calibrate", str(drive[0]), "--out-dir", str(tmp_path / "out"), "--no-chain", "--jobs", "20000"])
    assert info.value.code == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "error: calibrate.jobs: expected an integer with 1 <= value <= 10000, got 20000"]
    assert not (tmp_path / "out").exists()
