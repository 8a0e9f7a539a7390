"""Map format v2 (lane graph, crosswalks, driving side), the v1 inference and the lane-graph queries,
on small maps made here."""
import logging
import math

import numpy as np
import pytest

from tgn_ros.scene.builtin_scene import builtin_map, offset_polyline
from tgn_ros.scene.lane_graph import LaneGraph, project_to_polyline, resample_every
from tgn_ros.scene.map_format import (Lane, MapData, MapFormatError, Neighbour, infer_driving_side, load_map,
                                      map_from_dict, save_map)


def _lane(lid, pts, width=3.5, vehicles=True):
    c = np.asarray(pts, float)
    return Lane(lid, c, offset_polyline(c, width / 2), offset_polyline(c, -width / 2), vehicles, True, True)


def _fork_map():
    """a: (0,0)->(50,0); b straight on to (100,0); c bends left to (90,40); d: 60 deg off (not joined)."""
    arc = np.array([[50 + 40 * math.sin(t), 40 - 40 * math.cos(t)] for t in np.linspace(0, math.pi / 2, 20)])
    lanes = [_lane("a", [[0, 0], [50, 0]]), _lane("b", [[50, 0], [100, 0]]), _lane("c", arc),
             _lane("d", [[50.5, 0], [50.5 + 25, 43.3]])]
    return MapData("fork", "map", lanes=lanes)


def _v1_doc(m):
    doc = m.to_dict()
    doc["version"] = 1
    for k in ("driving_side", "lane_graph", "crosswalks", "walkways"):
        doc.pop(k)
    for l in doc["lanes"]:
        for k in ("successors", "predecessors", "left", "right", "speed_limit", "allows_bicycles"):
            l.pop(k)
    return doc


def test_v1_map_loads_with_the_graph_inferred_and_says_so(caplog):
    with caplog.at_level(logging.INFO, logger="tgn_ros.scene.map_format"):
        m = map_from_dict(_v1_doc(_fork_map()), "fork_v1.json")
    lanes = m.lane_by_id()
    assert m.lane_graph == "inferred"
    assert sorted(lanes["a"].successors) == ["b", "c"]          # within 1 m and 30 deg
    assert lanes["b"].predecessors == ["a"] and lanes["c"].predecessors == ["a"]
    assert "d" not in lanes["a"].successors                      # 0.5 m off but 60 deg
    assert any("lane graph inferred" in r.getMessage() and "fork_v1.json" in r.getMessage() for r in caplog.records)


def test_v1_neighbours_inferred_beside_in_the_same_direction():
    lanes = [_lane("r", [[0, 0], [100, 0]]), _lane("l", [[0, 3.5], [100, 3.5]]),
             _lane("opp", [[100, 7.0], [0, 7.0]])]
    m = map_from_dict(_v1_doc(MapData("two", "map", lanes=lanes)))
    by = m.lane_by_id()
    assert by["r"].left == Neighbour("l", True) and by["r"].right is None
    assert by["l"].right == Neighbour("r", True) and by["l"].left is None  # the opposing lane is no neighbour
    assert m.driving_side == "right"


def test_v2_round_trip_keeps_graph_crosswalks_and_side(tmp_path):
    m = builtin_map()
    m.lanes[0].speed_limit = 13.9
    m.lanes[0].left = Neighbour(m.lanes[1].id, False)
    p = str(tmp_path / "b.json.gz")
    save_map(m, p)
    back = load_map(p)
    assert back.lane_graph == "source" and back.driving_side == "right"
    for a, b in zip(m.lanes, back.lanes):
        assert (a.successors, a.predecessors, a.left, a.right) == (b.successors, b.predecessors, b.left, b.right)
    assert back.lanes[0].speed_limit == pytest.approx(13.9)
    assert [c.id for c in back.crosswalks] == ["J0_west_crossing"]
    np.testing.assert_allclose(back.crosswalks[0].centerline, m.crosswalks[0].centerline, atol=1e-3)


@pytest.mark.parametrize("edit, field", [
    (lambda d: d["lanes"][0].update(successors=["nope"]), "lanes[0].successors"),
    (lambda d: d["lanes"][0].update(left={"lane": "nope", "lane_change": True}), "lanes[0].left.lane"),
    (lambda d: d["lanes"][0].update(speed_limit=-3), "lanes[0].speed_limit"),
    (lambda d: d.update(driving_side="middle"), "driving_side"),
    (lambda d: d.update(crosswalks=[{"id": "c", "centerline": [[0, 0], [1, 0]], "polygon": [[0, 0], [1, 0], [1, 1]],
                                     "light_id": 99}]), "crosswalks[0].light_id"),
])
def test_bad_v2_fields_name_the_field(edit, field):
    doc = _fork_map().to_dict()
    edit(doc)
    with pytest.raises(MapFormatError, match=field.replace("[", r"\[").replace("]", r"\]")):
        map_from_dict(doc, "bad.json")


def test_driving_side_inferred_from_where_the_opposing_lanes_lie():
    right = [_lane("e", [[0, -1.75], [100, -1.75]]), _lane("w", [[100, 1.75], [0, 1.75]])]
    left = [_lane("e", [[0, 1.75], [100, 1.75]]), _lane("w", [[100, -1.75], [0, -1.75]])]
    assert infer_driving_side(right) == "right" and infer_driving_side(left) == "left"
    assert infer_driving_side(builtin_map().lanes) == "right"
    assert infer_driving_side(right[:1], default="left") == "left"  # no opposing lane: the default


def test_builtin_map_graph_joins_roads_through_junctions():
    m = builtin_map()
    by = m.lane_by_id()
    assert m.lane_graph == "source"
    assert sorted(by["builtin_r2_0"].successors) == ["J0_east_left", "J0_east_right", "J0_east_straight"]
    assert by["J0_east_straight"].successors == ["builtin_r0_0"]
    assert not by["builtin_walk0"].successors and not by["builtin_walk0"].predecessors


def test_match_weights_and_yaw_gate():
    g = LaneGraph(_fork_map())
    hits = g.match(np.array([20.0, 0.5]), 0.0)
    assert [h.lane for h in hits] == ["a"]
    h = hits[0]
    assert h.s == pytest.approx(20.0) and h.offset == pytest.approx(0.5)
    assert h.weight == pytest.approx(1.0 / (0.5 / 0.5) ** 2)
    assert g.match(np.array([20.0, 0.0]), math.radians(50)) == []     # |dyaw| >= 0.785
    assert g.match(np.array([20.0, 3.2]), 0.0) == []                   # > 3 m from the centreline
    assert g.match(np.array([20.0, 0.0]), 0.0)[0].weight == pytest.approx(1e6)  # capped at 1 / 1e-6


def test_possible_paths_branch_and_stop_at_the_length():
    g = LaneGraph(_fork_map())
    assert sorted(g.possible_paths("a", 60.0)) == [("a", "b"), ("a", "c")]
    assert g.possible_paths("a", 40.0) == [("a",)]   # the first lane alone is long enough
    refs = g.reference_paths("a", 60.0, spacing=0.5)
    for r in refs:
        d = np.hypot(*np.diff(r.points, axis=0).T)
        assert np.all(d[:-1] == pytest.approx(0.5, abs=0.02)) and d[-1] <= 0.5 + 1e-6


def test_project_and_resample_hand_computed():
    s, off, dist, head = project_to_polyline(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]), np.array([11.0, 4.0]))
    assert (s, off, dist, head) == pytest.approx((14.0, -1.0, 1.0, math.pi / 2))  # east of northbound = right
    r = resample_every(np.array([[0.0, 0.0], [1.2, 0.0]]), 0.5)
    np.testing.assert_allclose(r[:, 0], [0.0, 0.5, 1.0, 1.2])


def test_shipped_demo_map_is_v2_with_the_graph_from_the_net():
    import gzip
    import json

    from tgn_ros.paths import DEFAULT_MAP, package_data_path

    path = package_data_path(DEFAULT_MAP)
    with gzip.open(path, "rt") as f:
        assert json.load(f)["version"] == 2
    m = load_map(path)
    assert m.lane_graph == "source" and m.driving_side == "right"
    by = m.lane_by_id()
    # every vehicle lane ending at a junction continues through one of the junction's internal lanes
    for l in m.lanes:
        if l.allows_vehicles and not l.id.startswith(":") and l.successors:
            assert all(s.startswith(":") and l.id in by[s].predecessors for s in l.successors)
    assert sum(len(l.successors) for l in m.lanes) == 72
    g = LaneGraph(m)
    lane = next(l for l in m.lanes if l.allows_vehicles and not l.id.startswith(":") and l.successors)
    mid = lane.centerline[len(lane.centerline) // 2 - 1: len(lane.centerline) // 2 + 1].mean(axis=0)
    d = lane.centerline[-1] - lane.centerline[0]
    assert g.match(mid, math.atan2(d[1], d[0]))[0].lane == lane.id
