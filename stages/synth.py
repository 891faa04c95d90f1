"""Stage ``synth``: the synthetic world, written as a RELLIS-3D tree plus ROS 2 MCAP drives.

Reads the config section ``synth`` only; no upstream. Output (``<workdir>/synth/<key>/``)::

    Rellis-3D/<seq>/...            the RELLIS-3D layout and formats (see pipeline/synth/dataset.py)
    Rellis-3D/pt_{train,val,test}.lst
    drives/drive_NN.mcap           ROS 2 drives with an initial-guess extrinsic on /tf_static
    drives/drive_NN.truth.json     the true T_cam_lidar and the miscalibration applied to the initial guess
    truth.json                     the generator's ground truth per sequence (T_cam_lidar for both LiDARs)
"""

from __future__ import annotations

from pipeline.config import Config, keyed_plain
from pipeline.synth.dataset import default_jobs, write_world
from pipeline.workflow.runner import StageRun, StageSpec

VERSION = 1
DATASET_DIR = "Rellis-3D"  # the synthetic RELLIS-3D root inside the stage output


def run(stage: StageRun) -> dict:
    return write_world(stage.out_dir, stage.config.synth, jobs=default_jobs())


def synth_key(config: Config) -> dict:
    """The ``synth`` section as the key reads it (:func:`~pipeline.config.keyed_plain`)."""
    return keyed_plain(config.synth)


def specs(config: Config) -> list[StageSpec]:
    return [StageSpec(name="synth", folder="synth", version=VERSION, config={"synth": synth_key(config)}, run=run,
                      description="render the synthetic world: a RELLIS-3D tree and MCAP drives")]
