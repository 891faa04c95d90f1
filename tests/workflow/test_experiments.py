"""``calibpipe experiment``: the paper's tables as variants, over seeds, beside the paper's figures."""

import json
import time
from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.config import load_config, to_plain
from pipeline.workflow.experiment_runs import results_folder, run_experiment, training_seconds
from pipeline.workflow.experiment_tables import aggregate, differences
from pipeline.workflow.experiments import EXPERIMENTS, Experiment, Row, equal_sample_overrides
from pipeline.workflow.paper_figures import paper_table
from pipeline.workflow.runner import StageSpec

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _labels(name: str) -> list[str]:
    return [row.label for row in EXPERIMENTS[name].rows]


def test_each_experiment_is_the_paper_table_of_its_number():
    assert {name: e.table for name, e in EXPERIMENTS.items()} == {
        "channels": 2, "interpolation": 3, "scl": 4, "chain": 5, "subsample": 6}
    assert _labels("scl") == ["original", "MP", "MPSCL"]
    assert _labels("interpolation") == ["original", "linear", "avgpool", "maxpool", "nearest"]
    assert _labels("chain") == ["LCCNet", "MPSCL"]
    for experiment in EXPERIMENTS.values():
        for row in experiment.rows:
            load_config(None, row.overrides)  # every override names a real field with a valid value
    original, mp, mpscl = (load_config(None, r.overrides) for r in EXPERIMENTS["scl"].rows)
    assert (original.precompute.interpolation, original.scl.enabled) == ("none", False)
    assert (mp.precompute.interpolation, mp.scl.enabled) == ("maxpool", False)
    assert (mpscl.precompute.interpolation, mpscl.scl.enabled) == ("maxpool", True)
    ouster, velodyne = (load_config(None, r.overrides) for r in EXPERIMENTS["channels"].rows)
    assert (ouster.dataset.lidar, velodyne.dataset.lidar) == ("os1", "vel")
    assert ouster.precompute.interpolation == "none" and not ouster.scl.enabled  # the original model on both
    subsample = [load_config(None, r.overrides) for r in EXPERIMENTS["subsample"].rows]
    assert [(c.precompute.subsample_rate, c.scl.enabled) for c in subsample] == [
        (1, False), (1, True), (2, False), (2, True), (4, False), (4, True), (8, False), (8, True)]
    for name, experiment in EXPERIMENTS.items():  # every comparison names two rows
        assert all({a, b} <= set(_labels(name)) for a, b in experiment.comparisons)


def test_every_row_has_its_paper_row_and_the_transcription_adds_up():
    paper_ranges = [(150.0, 20.0), (100.0, 10.0), (50.0, 5.0), (20.0, 2.0), (10.0, 1.0)]
    for row in EXPERIMENTS["scl"].rows:
        assert all(paper_table("scl").find(row.paper_row, span) for span in paper_ranges)
    for row in EXPERIMENTS["interpolation"].rows:
        assert paper_table("interpolation").find(row.paper_row, (150.0, 20.0)) is not None
    for name in ("channels", "chain"):
        assert all(paper_table(name).find(row.paper_row) for row in EXPERIMENTS[name].rows)
    rates = {row.rate: paper_table("subsample").find(row.paper_row, rate=row.rate)
             for row in EXPERIMENTS["subsample"].rows}
    assert rates[1] is None and all(rates[r] for r in (2, 4, 8))  # the paper has no rate-1 column
    for row in paper_table("chain").rows:  # Table 5 prints its averages: they agree with its axes
        f = row.figures
        assert abs(f["mean_cm"] - (f["x"] + f["y"] + f["z"]) / 3) <= 0.01
        assert abs(f["mean_deg"] - (f["roll"] + f["pitch"] + f["yaw"]) / 3) <= 0.01
    lccnet_32 = paper_table("channels").find("32").figures  # the paper reuses Table 2's 32-beam row in Table 5
    assert lccnet_32 == {c: v for c, v in paper_table("chain").find("LCCNet").figures.items() if c in lccnet_32}
    assert paper_table("scl").find("MPSCL", (50.0, 5.0)).figures == {"mean_cm": 3.17, "mean_deg": 0.25}


def _summary(t: float, r: float) -> dict:
    return {"translation_cm": {a: {"mean": t} for a in "xyz"},
            "rotation_deg": {a: {"mean": r} for a in ("roll", "pitch", "yaw")},
            "mean_translation_cm": t, "mean_rotation_deg": r}


def test_aggregate_gives_mean_and_spread_and_a_difference_must_exceed_the_larger_spread():
    a = aggregate([_summary(10.0, 1.0), _summary(12.0, 1.0), _summary(14.0, 1.6)])
    assert a["x"] == (12.0, 4.0) and a["mean_cm"] == (12.0, 4.0)
    assert a["roll"][0] == pytest.approx(1.2) and a["roll"][1] == pytest.approx(0.6)
    b = aggregate([_summary(17.0, 2.0), _summary(17.5, 2.0), _summary(18.0, 2.0)])
    verdicts = differences(a, b, seeds=3)
    assert verdicts["x"] == "lower"  # 5.5 apart, more than a's spread of 4.0
    assert differences(a, aggregate([_summary(16.0, 1.0)] * 3), 3)["x"] == "within the spread"  # 4.0 apart: not more
    assert verdicts["roll"] == "lower" and differences(b, a, 3)["roll"] == "higher"  # 0.8 apart, spreads 0.6 and 0
    assert differences(a, b, seeds=1) == {}  # one seed: no spread, nothing called
    assert aggregate([_summary(1.0, 1.0), {**_summary(1.0, 1.0), "mean_translation_cm": None}])["mean_cm"] is None


def _toy_specs(config, log):
    """train (one per range) and evaluate stages whose figures are made from the config: a seed adds 1 cm to every
    translation figure, SCL divides them by 4, each range's model scores its translation limit in cm / 10; the Ouster
    keeps 6 test frames, whose no-correction error is 1 cm larger."""
    def train(name):
        def run(stage):
            log.append((name, config.train.seed, config.scl.enabled))
            time.sleep(0.05)  # a training takes time: the record gives it to 0.1 s
        return run

    def evaluate(stage):
        scale = (0.25 if config.scl.enabled else 1.0)
        model = {s.name: _summary((s.max_translation_m * 10 + config.train.seed) * scale, 0.1) for s in config.stages}
        ouster = config.dataset.lidar == "os1"
        baseline = _summary(51.0 if ouster else 50.0, 5.0)
        metrics = {"frames": 6 if ouster else 7,
                   "single": {n: {"baseline": baseline, "model": m} for n, m in model.items()},
                   "chain": {"baseline": baseline, f"after_{config.stages[-1].name}": model[config.stages[-1].name]}}
        (stage.out_dir / "metrics.json").write_text(json.dumps(metrics))

    trains = [StageSpec(f"train.{s.name}", "train", 1, {"stage": to_plain(s), "train": to_plain(config.train),
                                                         "scl": to_plain(config.scl)}, train(s.name))
              for s in config.stages]
    evaluate_key = {"stages": [to_plain(s) for s in config.stages], "lidar": config.dataset.lidar}
    return trains + [StageSpec("evaluate", "evaluate", 1, evaluate_key, evaluate, tuple(t.name for t in trains))]


def test_seeds_train_every_variant_and_the_table_puts_mean_and_spread_beside_the_paper(tmp_path):
    log, lines = [], []
    table = run_experiment("chain", CONFIGS / "tiny.yaml", (), tmp_path, False, False,
                           lambda config: _toy_specs(config, log), seeds=3, announce=lines.append)
    assert lines[0] == "chain: LCCNet, seed 0 (precompute.interpolation=none, scl.enabled=false)" and len(lines) == 6
    assert sorted((seed, scl) for name, seed, scl in log if name == "20cm_2deg") == [
        (0, False), (0, True), (1, False), (1, True), (2, False), (2, True)]  # every seed its own training
    assert table == tmp_path / "experiments" / "tiny" / "chain.md"  # beside other configs' tables, never over them
    record = json.loads(table.with_suffix(".json").read_text())
    assert record["seeds"] == [0, 1, 2] and record["table"] == 5 and record["config"].endswith("tiny.yaml")
    section = "Chain from the 50cm_5deg perturbations, after 20cm_2deg"
    lccnet, mpscl = (row["figures"][section] for row in record["rows"])
    assert lccnet["x"] == {"mean": pytest.approx(3.0), "spread": pytest.approx(2.0)}  # 2 + seed 0, 1, 2
    assert mpscl["x"] == {"mean": pytest.approx(0.75), "spread": pytest.approx(0.5)}
    assert record["differences"][section]["MPSCL against LCCNet"]["x"] == "lower"  # 2.25 apart, spreads 2.0, 0.5
    assert record["differences"][section]["MPSCL against LCCNet"]["roll"] == "within the spread"  # both 0.1
    assert all(run["training_s"] > 0 for run in record["rows"][0]["runs"])  # the toy training sleeps
    text = table.read_text()
    assert "| LCCNet | 3.00 ± 2.00 | 3.00 ± 2.00 | 3.00 ± 2.00 | 3.00 ± 2.00 | 0.10 ± 0.00 |" in text
    assert "| paper: MPSCL | 0.23 | 0.45 | 0.30 | 0.33 | 0.14 | 0.13 | 0.17 | 0.15 |" in text
    assert "| no correction | 50.00 |" in text and "synthetic RELLIS-3D world (100 sequences" in text
    assert ("- MPSCL against LCCNet: lower on x, y, z, mean (cm); within the spread on roll, pitch, yaw, mean (°)."
            in text)
    log.clear()
    run_experiment("chain", CONFIGS / "tiny.yaml", (), tmp_path, False, False, lambda c: _toy_specs(c, log), seeds=3,
                   announce=lines.append)
    assert log == []  # a rerun finds every variant and seed cached


def test_the_interpolation_table_trains_the_widest_range_alone_beside_the_paper_at_its_range(tmp_path):
    log = []
    table = run_experiment("interpolation", CONFIGS / "tiny.yaml", (), tmp_path, False, False,
                           lambda config: _toy_specs(config, log), announce=lambda line: None)
    assert {name for name, _, _ in log} == {"50cm_5deg"}  # tiny's second range is never trained
    text = table.read_text()
    assert "## 50cm_5deg, single stage" in text and "20cm_2deg" not in text
    assert "| paper: max pooling (150 cm / 20°) | — | — | — | 40.84 | — | — | — | 3.34 |" in text
    assert "One seed: no spread, so no difference is called" in text


def test_rows_on_other_test_frames_get_their_own_no_correction_row(tmp_path):
    channels = run_experiment("channels", CONFIGS / "tiny.yaml", (), tmp_path, False, False,
                              lambda c: _toy_specs(c, []), announce=lambda line: None).read_text()
    assert "6 test frames (32 (Velodyne): 7)." in channels
    assert "| no correction (64 (Ouster)) | 51.00 |" in channels
    assert "| no correction (32 (Velodyne)) | 50.00 |" in channels
    chain = run_experiment("chain", CONFIGS / "tiny.yaml", (), tmp_path, False, False,
                           lambda c: _toy_specs(c, []), announce=lambda line: None).read_text()
    assert "7 test frames." in chain and chain.count("| no correction |") == chain.count("## ")  # one per section


def test_the_scl_table_prints_the_paper_row_of_each_range(tmp_path):
    table = run_experiment("scl", CONFIGS / "tiny.yaml", (), tmp_path, False, False, lambda c: _toy_specs(c, []),
                           announce=lambda line: None)
    text = table.read_text()
    below = text.split("## 20cm_2deg, single stage")[1]
    assert "| paper: MPSCL | — | — | — | 1.75 | — | — | — | 0.18 |" in below and "3.17 | — | — | — | 0.25" not in below


def test_an_experiment_the_paper_has_no_table_of_prints_ours_alone_from_the_stage_it_names(tmp_path, monkeypatch):
    mpscl = Row("MPSCL", ("precompute.interpolation=maxpool", "scl.enabled=true"))
    monkeypatch.setitem(EXPERIMENTS, "ours", Experiment("ours", "MPSCL alone", "chain", (mpscl,), (), stage="score",
                                                        metrics="scores.json"))

    def specs(config):
        def score(stage):  # evaluate's figures on 5 frames, in a file of another name
            metrics = json.loads((stage.upstream["evaluate"] / "metrics.json").read_text())
            (stage.out_dir / "scores.json").write_text(json.dumps({**metrics, "frames": 5}))
        return [*_toy_specs(config, []), StageSpec("score", "score", 1, {}, score, ("evaluate",))]

    table = run_experiment("ours", CONFIGS / "tiny.yaml", (), tmp_path, False, False, specs, announce=lambda line: None)
    text = table.read_text()
    assert text.startswith("# `experiment ours`: MPSCL alone (the paper has no table of it)\n\nOurs: ")
    assert "5 test frames." in text and "| MPSCL | 0.50 | 0.50 | 0.50 | 0.50 | 0.10 |" in text  # (2 + 0) / 4
    assert "Paper:" not in text and "| paper" not in text
    record = json.loads(table.with_suffix(".json").read_text())
    assert record["table"] is None and record["paper"] == [] and record["rows"][0]["paper_row"] is None


def test_overrides_get_their_own_results_folder(tmp_path):
    a = results_folder(tmp_path, CONFIGS / "tiny.yaml", ("train.lr=0.002",))
    assert a.parent == tmp_path / "experiments" and a.name.startswith("tiny+") and len(a.name) == len("tiny+") + 8
    assert a != results_folder(tmp_path, CONFIGS / "tiny.yaml", ("train.lr=0.003",))
    assert results_folder(tmp_path, None, ()) == tmp_path / "experiments" / "default"
    for folder in ("a", "b"):  # a file of a preset's name is not the preset, nor the other file
        (tmp_path / folder).mkdir()
        (tmp_path / folder / "tiny.yaml").write_text("base: tiny\n")
    mine = [results_folder(tmp_path, tmp_path / f / "tiny.yaml", ()).name for f in ("a", "b")]
    assert all(m.startswith("tiny@") and len(m) == len("tiny@") + 8 for m in mine) and mine[0] != mine[1]


def test_training_seconds_are_the_train_manifests_durations(tmp_path):
    outputs = {}
    for name, seconds in (("train.a", 1.5), ("train.b", 2.25), ("evaluate", 9.0)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "manifest.json").write_text(json.dumps({"duration_s": seconds}))
        outputs[name] = tmp_path / name
    assert training_seconds(outputs) == 3.75


def test_seeds_must_be_positive(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["--config", "tiny", "--workdir", str(tmp_path), "experiment", "chain", "--seeds", "0"])
    assert info.value.code == 2 and "--seeds" in capsys.readouterr().err


def test_dry_run_lists_every_variant(tmp_path, capsys):
    main(["--config", "tiny", "--workdir", str(tmp_path), "experiment", "interpolation", "--dry-run"])
    err = capsys.readouterr().err
    for mode in ("none", "linear", "avgpool", "maxpool", "nearest"):
        label = "original" if mode == "none" else mode
        assert f"interpolation: {label} (precompute.interpolation={mode}, scl.enabled=false)" in err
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
