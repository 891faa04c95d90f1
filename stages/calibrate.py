"""Stage ``calibrate``: the synthetic drives calibrated with the trained chain and scored against their truth (``make
demo``, nightly CI). ``calibpipe calibrate DRIVE...`` on a user's own drives is a command, not a stage
(:mod:`pipeline.cli.calibrate`); it finds the models through :func:`trained_model_files`.

The stage (``<workdir>/calibrate/<key>/``) reads ``calibrate`` (except ``jobs``, ``backend``, ``scheduler``,
``threads``, which do not change results, and ``refine.objective`` at its default, so that entries made before it
existed stay valid) and its upstream ``synth`` and every ``train.<range>``. It calibrates
every drive of the synthetic world into ``reports/`` (:func:`pipeline.calibrate.batch.calibrate_batch`) and, since
those drives come with their truth, writes ``truth.json``: per drive the initial and final errors against the true
extrinsic (:func:`pipeline.calibrate.truth.truth_row`); ``metrics.json`` (also the manifest summary) holds their means
over the drives (mean absolute error over the three axes, initial and final).

Each synthetic drive is its own rig (its own mounting and truth), so the batch is told that each is its own vehicle,
``rig_NN`` (the summary's ``fleet.vehicle_from`` says ``given``), as a fleet's drives would be laid out. Read from the
synth folder they lie in, the drives would be one vehicle with as many mountings, and the summary would flag a drift
that never happened.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.calibrate.batch import calibrate_batch
from pipeline.calibrate.truth import truth_metrics, truth_row
from pipeline.calibrate.user_inputs import DriveOptions
from pipeline.config import Config, keyed_plain
from pipeline.core.atomic_files import write_json_atomic
from pipeline.errors import StageError
from pipeline.learn.model_file import MODEL_FILE
from pipeline.workflow.runner import Pipeline, StageRun, StageSpec
from stages.train import stage_name

VERSION = 9  # 2: held axes named, spread check skips them; 3: thin overlays, edge views; 4: cross-validated gate;
# 5: the refinement on the drive (calibrate.refine); 6: the report's ros section carries the tf edge's matrices;
# 7: summary.json groups the drives by vehicle (fleet), summary.html; 8: each synthetic drive its own vehicle;
# 9: views counted from motion, every axis judged on its own, held offsets in the turns' uncertainty (issue 29)
UNHASHED = ("jobs", "backend", "scheduler", "threads")


def trained_model_files(pipeline: Pipeline, config: Config) -> list[Path]:
    """``model.pt`` of every range of the config, from the cache; an error naming what to run when one is missing."""
    files = []
    for stage in config.stages:
        name = stage_name(stage.name)
        if pipeline.hit(name) is None:
            raise StageError(f"{name} is not trained for this config under {pipeline.cache.workdir}: run "
                             "`calibpipe train --all-stages` (same --config/--set/--workdir), pass --models DIR, or "
                             "--no-chain to refine the initial guess on the drive alone")
        files.append(pipeline.entry_dir(name) / MODEL_FILE)
    return files


def run(stage: StageRun) -> dict:
    config = stage.config
    drives = sorted((stage.upstream["synth"] / "drives").glob("*.mcap"))
    if not drives:
        raise StageError("calibrate: the synthetic world has no drives (synth.drives is 0)")
    models = [stage.upstream[stage_name(s.name)] / MODEL_FILE for s in config.stages]
    reports = stage.out_dir / "reports"
    rigs = [drive.stem.replace("drive", "rig", 1) for drive in drives]
    summary = calibrate_batch(drives, reports, models, config.calibrate, DriveOptions(), vehicles=rigs)
    failed = [result["error"] for result in summary["results"] if result["status"] != "ok"]
    if failed:
        raise StageError(f"calibrate: {failed[0]}")
    rows = [truth_row(reports / result["report"], drive.with_suffix(".truth.json"))
            for drive, result in zip(drives, summary["results"])]
    write_json_atomic(stage.out_dir / "truth.json", {"drives": rows})
    metrics = truth_metrics(rows, summary["accepted"])
    write_json_atomic(stage.out_dir / "metrics.json", metrics)
    return metrics


def specs(config: Config) -> list[StageSpec]:
    settings = {k: v for k, v in keyed_plain(config.calibrate).items() if k not in UNHASHED}
    return [StageSpec(
        name="calibrate",
        folder="calibrate",
        version=VERSION,
        config={"calibrate": settings},
        run=run,
        upstream=("synth", *(stage_name(s.name) for s in config.stages)),
        description="calibrate the synthetic drives and score them against their truth",
    )]
