"""``calibpipe calibrate`` as a user runs it: one drive, a batch, and no trained models."""

from __future__ import annotations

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
