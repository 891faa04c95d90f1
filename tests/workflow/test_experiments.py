"""``calibpipe experiment``: the paper's variants as overrides, the tables, and a dry run through the CLI."""

from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.config import load_config
from pipeline.workflow.experiment_runs import experiment_table
from pipeline.workflow.experiments import EXPERIMENTS, equal_sample_overrides, rows_of

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_variants_are_valid_overrides_of_the_paper_setup():
    assert [r.label for r in rows_of("scl")] == ["original", "MP", "MPSCL"]
    assert [r.label for r in rows_of("interpolation")] == ["none", "linear", "avgpool", "maxpool", "nearest"]
    for name in EXPERIMENTS:
        for row in rows_of(name):
            load_config(None, row.overrides)  # every override names a real field with a valid value
    original, mp, mpscl = (load_config(None, r.overrides) for r in rows_of("scl"))
    assert (original.precompute.interpolation, original.scl.enabled) == ("none", False)
    assert (mp.precompute.interpolation, mp.scl.enabled) == ("maxpool", False)
    assert (mpscl.precompute.interpolation, mpscl.scl.enabled) == ("maxpool", True)
    assert [load_config(None, r.overrides).precompute.subsample_rate for r in rows_of("subsample")] == [1, 2, 4, 8]


def _summary(value: float) -> dict:
    axis = {"mean": value}
    return {"translation_cm": {a: axis for a in "xyz"}, "rotation_deg": {a: axis for a in ("roll", "pitch", "yaw")},
            "mean_translation_cm": value, "mean_rotation_deg": value}


def test_tables_put_each_variant_beside_the_baseline():
    config = load_config(Path(__file__).resolve().parents[2] / "configs" / "tiny.yaml")
    metrics = {"single": {s.name: {"baseline": _summary(9.0), "model": _summary(1.0 + i)}
                          for i, s in enumerate(config.stages)},
               "chain": {"baseline": _summary(9.0), **{f"after_{s.name}": _summary(2.0) for s in config.stages}}}
    scl = experiment_table("scl", [("MP", config, metrics), ("MPSCL", config, metrics)])
    assert scl.count("| no correction | 9.00 |") == 2 and "| MPSCL | 2.00 | 2.00 |" in scl  # second range
    chain = experiment_table("subsample", [("rate 2", config, metrics)])
    assert "| rate 2 | 2.00 |" in chain and "Chain from the 50cm_5deg" in chain
    single = experiment_table("interpolation", [("maxpool", config, metrics)])
    assert "## 50cm_5deg" in single and "## 20cm_2deg" not in single


def test_dry_run_lists_every_variant(tmp_path, capsys):
    main(["--config", "tiny", "--workdir", str(tmp_path), "experiment", "interpolation", "--dry-run"])
    err = capsys.readouterr().err
    for mode in ("none", "linear", "avgpool", "maxpool", "nearest"):
        assert f"interpolation: {mode} (precompute.interpolation={mode}, scl.enabled=false)" in err
    assert not (tmp_path / "experiments").exists()


def test_equal_samples_divide_range_epochs_by_b_squared_and_phase_epochs_by_b():
    config = load_config(CONFIGS / "cpu-offsets.yaml", ["train.scl_batch_size=2", "train.lr_milestones=[1, 2, 19]",
                                                        "stages.0.lr_milestones=null"])
    assert equal_sample_overrides(config) == (
        "train.lr_milestones=[1, 1, 10]",  # the phases' schedule: / b, rounded up, repeats kept
        "stages.0.epochs=15", "stages.0.lr_milestones=[1, 1, 5]",  # train's schedule, / b^2
        "stages.1.epochs=10", "stages.1.lr_milestones=[5, 8]",  # the range's own [20, 30] / b^2
        "stages.2.epochs=10", "stages.2.lr_milestones=[5, 8]",
        "train.pretrain.0.epochs=30", "train.pretrain.1.epochs=20")
    scaled = load_config(CONFIGS / "cpu-offsets.yaml", ["train.scl_batch_size=2", *equal_sample_overrides(config)])
    assert sum(s.epochs for s in scaled.stages) * 4 == sum(s.epochs for s in config.stages)  # 140 epochs -> 35
    late = load_config(CONFIGS / "cpu-offsets.yaml", ["train.scl_batch_size=2", "stages.2.lr_milestones=[38, 39]"])
    assert "stages.2.lr_milestones=[9, 9]" in equal_sample_overrides(late)  # kept below the 10 epochs, so both fire
    tiny = load_config(CONFIGS / "tiny.yaml", ["stages.1.epochs=3"])  # 3 epochs at b = 2: at least one epoch is left
    assert equal_sample_overrides(tiny) == ("train.lr_milestones=[]", "stages.0.epochs=4", "stages.0.lr_milestones=[]",
                                            "stages.1.epochs=1", "stages.1.lr_milestones=[]")


def test_dry_run_with_equal_samples_scales_only_the_scl_variant(tmp_path, capsys):
    main(["--config", "tiny", "--workdir", str(tmp_path), "experiment", "scl", "--equal-samples", "--dry-run"])
    err = capsys.readouterr().err
    assert "scl: MP (precompute.interpolation=maxpool, scl.enabled=false)\n" in err
    assert ("scl: MPSCL, equal samples (precompute.interpolation=maxpool, scl.enabled=true, train.lr_milestones=[], "
            "stages.0.epochs=4, stages.0.lr_milestones=[], stages.1.epochs=2, stages.1.lr_milestones=[])") in err


def test_equal_samples_needs_a_variant_with_scl(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["--config", "tiny", "--workdir", str(tmp_path), "experiment", "interpolation", "--equal-samples"])
    assert (
        info.value.code == 2
        and "--equal-samples: no variant of 'interpolation' trains with SCL" in capsys.readouterr().err
    )


def test_unknown_experiment_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as info:
        main(["experiment", "table9"])
    assert info.value.code == 2 and "interpolation" in capsys.readouterr().err
