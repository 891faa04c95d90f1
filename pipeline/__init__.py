"""calibpipe's library, one subpackage per layer; a module imports only from its own layer or lower ones.

Lowest first: :mod:`pipeline.errors` < :mod:`pipeline.core` (geometry, cameras, depth, SE(3) statistics) <
:mod:`pipeline.io` (MCAP, ROS 2 messages, RELLIS-3D files) < :mod:`pipeline.config` < :mod:`pipeline.data` (datasets,
the store, ingest, precompute) < :mod:`pipeline.synth` < :mod:`pipeline.learn` (the model, training, evaluation) <
:mod:`pipeline.calibrate` (a drive's calibration) < :mod:`pipeline.workflow` (cache, runner, experiments) <
:mod:`stages` < :mod:`pipeline.cli`. Conventions (frames, units, quaternion order): :mod:`pipeline.core.geometry`
and the README.
"""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("calibpipe")
except _metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
