"""Untrusted input files: a dataset shard that names anything but numpy arrays is refused without
running it; a map file whose JSON (after gzip) exceeds the size limit is refused before parsing."""
import gzip
import os
import pickle

import numpy as np
import pytest


class _Payload:
    """Unpickling this calls ``os.remove(target)`` (what a crafted shard could do)."""

    def __init__(self, target):
        self.target = target

    def __reduce__(self):
        return (os.remove, (self.target,))


def test_shards_round_trip_and_a_shard_naming_a_function_is_refused(tmp_path):
    from tgn_ros.training.dataset_shards import SHARD_FORMAT, read_shard, write_shard

    samples = [{"node_poses": np.arange(6, dtype=np.float32).reshape(2, 3), "node_ids": ["1", "element:2"],
                "stamp": 3.5, "raster_shape": (1, 2, 2), "is_actor": np.array([True, False])}]
    good = tmp_path / "good.pkl"
    write_shard(str(good), samples, {"bag": "x.mcap"})
    doc = read_shard(str(good))
    assert doc["meta"] == {"bag": "x.mcap"}
    np.testing.assert_array_equal(doc["samples"][0]["node_poses"], samples[0]["node_poses"])
    assert doc["samples"][0]["node_ids"] == ["1", "element:2"]

    victim = tmp_path / "victim.txt"
    victim.write_text("still here")
    bad = tmp_path / "bad.pkl"
    with open(bad, "wb") as f:
        pickle.dump({"format": SHARD_FORMAT, "meta": {}, "samples": [_Payload(str(victim))]}, f)
    with pytest.raises(ValueError) as info:
        read_shard(str(bad))
    assert str(bad) in str(info.value) and "remove" in str(info.value)
    assert victim.read_text() == "still here"  # nothing ran


def test_map_larger_than_the_limit_is_refused_before_parsing(tmp_path):
    from tgn_ros.scene.builtin_scene import builtin_map
    from tgn_ros.scene.map_format import MapFormatError, load_map, save_map

    path = tmp_path / "map.json.gz"
    save_map(builtin_map(), str(path))
    size = len(gzip.open(path, "rb").read())
    assert load_map(str(path), max_bytes=size).lanes  # exactly at the limit: loaded
    with pytest.raises(MapFormatError) as info:
        load_map(str(path), max_bytes=size - 1)
    assert str(path) in str(info.value) and "once decompressed" in str(info.value)
    bomb = tmp_path / "bomb.json.gz"  # 64 MiB of spaces in a ~64 KiB file
    with gzip.open(bomb, "wb") as f:
        f.write(b" " * (64 << 20))
    assert os.path.getsize(bomb) < 1 << 20
    with pytest.raises(MapFormatError, match="larger than"):
        load_map(str(bomb), max_bytes=32 << 20)
    plain = tmp_path / "map.json"
    save_map(builtin_map(), str(plain))
    with pytest.raises(MapFormatError, match="larger than"):
        load_map(str(plain), max_bytes=100)
