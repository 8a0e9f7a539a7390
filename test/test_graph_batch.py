"""GraphBatch collate of built scenes, and the map file format (round trip and named errors)."""
import gzip
import json
import math

import numpy as np
import pytest

from tgn_ros.scene.builtin_scene import builtin_map, example_snapshot
from tgn_ros.config import PipelineConfig, RasterSpec
from tgn_ros.scene.graph_batch import collate
from tgn_ros.scene.graph_builder import GraphBuilder
from tgn_ros.scene.map_format import MapFormatError, load_map, map_from_dict, save_map
from tgn_ros.types import ActorHistories, SceneSnapshot


def _scene(track_ids, stamp):
    a = len(track_ids)
    pos = np.zeros((a, 5, 2))
    pos[:, :, 0] = np.arange(a)[:, None] * 5.0
    return SceneSnapshot(stamp, ActorHistories(stamp, list(track_ids), ["car"] * a, pos, np.zeros((a, 5, 2)),
                                               np.ones((a, 5), bool), np.zeros(a), np.tile([4.5, 1.8], (a, 1))))


@pytest.fixture(scope="module")
def builder():
    return GraphBuilder(builtin_map(), PipelineConfig(raster=RasterSpec(resolution=1.0)))


def test_collate_three_scenes_offsets_edges_and_scenes(builder):
    # scene sizes 2, 3, 1 actors far from every element -> 2, 6, 0 edges
    scenes = [_scene(["a0", "a1"], 1.0), _scene(["b0", "b1", "b2"], 2.0), _scene(["c0"], 3.0)]
    for s in scenes:  # move them away from the map's elements (all near y = 0): y = -90
        s.actors.positions[:, :, 1] = -90.0
        s.actors.positions[:, :, 0] += 30.0
    parts = [builder.build(s) for s in scenes]
    assert [p.num_nodes for p in parts] == [2, 3, 1] and [p.num_edges for p in parts] == [2, 6, 0]
    b = collate(parts)
    b.validate()
    assert b.num_nodes == 6 and b.num_edges == 8 and b.num_scenes == 3
    assert b.node_scene.tolist() == [0, 0, 1, 1, 1, 2]
    assert b.scene_sizes.tolist() == [2, 3, 1] and b.scene_stamps.tolist() == [1.0, 2.0, 3.0]
    assert b.node_ids == ["a0", "a1", "b0", "b1", "b2", "c0"]
    # scene 0 edges unchanged, scene 1 edges offset by 2
    assert b.edge_index[:, :2].T.tolist() == [[0, 1], [1, 0]]
    assert b.edge_index[:, 2:].T.tolist() == [[2, 3], [2, 4], [3, 2], [3, 4], [4, 2], [4, 3]]
    assert b.rasters.shape == (6, 7, 40, 40) and b.past_states.shape == (6, 5, 6)
    t = b.to_tensors()
    assert tuple(t["edge_index"].shape) == (2, 8) and str(t["rasters"].dtype) == "torch.uint8"


def test_collate_with_an_empty_scene_between(builder):
    full = builder.build(example_snapshot(0.0))
    empty = builder.build(SceneSnapshot(1.0, ActorHistories.empty(1.0)))
    b = collate([full, empty, full])
    b.validate()
    n = full.num_nodes
    assert b.scene_sizes.tolist() == [n, 0, n]
    assert b.node_scene.tolist() == [0] * n + [2] * n
    np.testing.assert_array_equal(b.edge_index[:, full.num_edges:], full.edge_index + n)


def test_map_round_trip_json_and_gz(tmp_path):
    m = builtin_map()
    for name in ("m.json", "m.json.gz"):
        path = str(tmp_path / name)
        save_map(m, path)
        m2 = load_map(path)
        assert m2.source_path == path and m2.name == m.name
        assert [l.id for l in m2.lanes] == [l.id for l in m.lanes]
        for a, b in zip(m.lanes, m2.lanes):
            np.testing.assert_allclose(a.centerline, b.centerline, atol=1e-3)
            np.testing.assert_allclose(a.left_boundary, b.left_boundary, atol=1e-3)
            assert (a.allows_vehicles, a.left_is_marker, a.right_is_marker, a.turn) == \
                   (b.allows_vehicles, b.left_is_marker, b.right_is_marker, b.turn)
        assert [(e.id, e.kind) for e in m2.elements] == [(e.id, e.kind) for e in m.elements]
        for a, b in zip(m.elements, m2.elements):
            d = a.heading - b.heading   # +pi and -pi are the same heading
            assert abs(math.atan2(math.sin(d), math.cos(d))) < 1e-3
        assert len(m2.turn_regions) == len(m.turn_regions) == 16
    # a map loaded from disk rasterizes like the one in memory
    spec = RasterSpec(resolution=1.0)
    poses = np.array([[-26.0, -1.75, 0.0], [58.25, 18.0, -math.pi / 2]])
    from tgn_ros.scene.rasterizer import MapRasterizer
    np.testing.assert_array_equal(MapRasterizer(m, spec).crop(poses), MapRasterizer(m2, spec).crop(poses))


def _broken(tmp_path, edit, name="broken.json"):
    doc = builtin_map().to_dict()
    edit(doc)
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return str(path)


@pytest.mark.parametrize("edit,field", [
    (lambda d: d["lanes"][3].pop("centerline"), r"lanes\[3\]\.centerline: missing"),
    (lambda d: d["lanes"][2].__setitem__("left_boundary", [[0, 0]]), r"lanes\[2\]\.left_boundary: needs at least 2"),
    (lambda d: d["lanes"][1].__setitem__("id", d["lanes"][0]["id"]), r"lanes\[1\]\.id: duplicate"),
    (lambda d: d["elements"][0].__setitem__("kind", "speed_bump"), r"elements\[0\]\.kind"),
    (lambda d: d["elements"][2]["control_regions"][0].pop("end"), r"elements\[2\]\.control_regions\[0\]\.end"),
    (lambda d: d["turn_regions"][0].__setitem__("turn", "u"), r"turn_regions\[0\]\.turn"),
    (lambda d: d.__setitem__("version", 3), r"field version"),
    (lambda d: d.__setitem__("format", "osm"), r"field format"),
])
def test_map_load_errors_name_file_and_field(tmp_path, edit, field):
    path = _broken(tmp_path, edit)
    with pytest.raises(MapFormatError, match=field) as exc:
        load_map(path)
    assert "broken.json" in str(exc.value)


def test_map_load_unreadable_and_missing(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(MapFormatError, match="bad.json.*not readable as JSON"):
        load_map(str(bad))
    gz = tmp_path / "trunc.json.gz"
    gz.write_bytes(gzip.compress(b'{"format": "tgn_map"')[:-6])
    with pytest.raises(MapFormatError, match="trunc.json.gz"):
        load_map(str(gz))
    with pytest.raises(MapFormatError, match="does not exist"):
        load_map(str(tmp_path / "nope.json"))
    with pytest.raises(MapFormatError, match="<root>"):
        map_from_dict([1, 2])
