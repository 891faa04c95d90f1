"""calibpipe's library: geometry, camera models, datasets and the Zarr store, drives, the model, the stage cache,
configuration and the CLI. See README.md for the conventions (frames, units, quaternion order)."""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("calibpipe")
except _metadata.PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
