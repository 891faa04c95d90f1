"""The registry of dataset kinds: one entry per value ``dataset.kind`` allows, and the ingest key's extra material."""

from __future__ import annotations

import typing

from pipeline.config import Config, DatasetConfig, config_from_dict
from pipeline.data.sources import DATASET_KINDS


def test_every_kind_the_config_allows_is_registered_and_no_other():
    allowed = typing.get_args(typing.get_type_hints(DatasetConfig)["kind"])
    assert list(DATASET_KINDS) == list(allowed) and all(DATASET_KINDS[k].name == k for k in allowed)


def test_the_extra_key_material_of_each_kind():
    assert DATASET_KINDS["rellis3d"].key_material(Config()) == {}
    assert DATASET_KINDS["kitti_odometry"].key_material(Config()) == {"extrinsic": "exact"}  # older stores re-ingest
    folder = config_from_dict({"calibrate": {"fleet": {"vehicle_from": "folder", "metadata_key": "site"}}})
    assert DATASET_KINDS["mcap"].key_material(folder) == {"calibrate": {"fleet": {"vehicle_from": "folder"}}}
    metadata = config_from_dict({"calibrate": {"fleet": {"vehicle_from": "metadata", "metadata_key": "site"}}})
    assert DATASET_KINDS["mcap"].key_material(metadata) == {"calibrate": {"fleet": {"vehicle_from": "metadata",
                                                                                   "metadata_key": "site"}}}
