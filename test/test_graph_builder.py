"""GraphBuilder rules (paper 3.1 / App. A) with hand-computed scenes."""
import math

import numpy as np
import pytest

from tgn_ros.scene.builtin_scene import LIGHT_IDS, builtin_map, example_snapshot, grid_map, random_snapshot
from tgn_ros.config import GraphSpec, PipelineConfig, RasterSpec
from tgn_ros.scene.graph_builder import GraphBuilder
from tgn_ros.scene.map_format import ControlRegion, MapData, TrafficElement
from tgn_ros.types import ActorHistories, ElementKind, LightState, NodeType, SceneSnapshot

COARSE = RasterSpec(resolution=1.0)   # 40x40 rasters: fast, rules do not depend on it


def cfg(raster=COARSE, **graph):
    return PipelineConfig(raster=raster, graph=GraphSpec(**graph))


def actors(rows, stamp=0.0, T=5):
    """rows: (track_id, class, x, y, yaw[, speed along yaw]) -> stationary/constant-speed histories."""
    a = len(rows)
    pos = np.zeros((a, T, 2))
    vel = np.zeros((a, T, 2))
    yaw = np.zeros(a)
    for i, r in enumerate(rows):
        tid, cls, x, y, h = r[:5]
        v = r[5] if len(r) > 5 else 0.0
        d = np.array([math.cos(h), math.sin(h)])
        back = 0.5 * v * np.arange(T - 1, -1, -1)
        pos[i] = np.array([x, y]) - back[:, None] * d
        vel[i] = v * d
        yaw[i] = h
    return ActorHistories(stamp, [r[0] for r in rows], [r[1] for r in rows], pos, vel,
                          np.ones((a, T), bool), yaw, np.tile([4.5, 1.8], (a, 1)))


def element(eid, kind, pos, end):
    return TrafficElement(eid, kind, np.asarray(pos, float),
                          [ControlRegion(np.asarray(pos, float), np.asarray(end, float))])


def sign_map(*elements):
    return MapData("t", "map", [], [], list(elements))


def edge_set(b):
    return set(map(tuple, b.edge_index.T.tolist()))


def test_element_actor_edge_threshold_is_strict_25m():
    m = sign_map(element(7, ElementKind.STOP_SIGN, (0.0, 0.0), (0.0, 10.0)))
    gb = GraphBuilder(m, cfg())
    near = gb.build(SceneSnapshot(0.0, actors([("a", "car", 24.9, 0.0, 0.0)])))
    assert near.node_ids == ["a", "element:7"]
    assert edge_set(near) == {(1, 0), (0, 1)}
    far = gb.build(SceneSnapshot(0.0, actors([("a", "car", 25.1, 0.0, 0.0)])))
    assert far.node_ids == ["a"] and far.num_edges == 0          # element connected to nobody: dropped
    both = gb.build(SceneSnapshot(0.0, actors([("far", "car", 0.0, 25.1, 0.0), ("near", "car", -24.9, 0.0, 0.0)])))
    assert both.node_ids == ["far", "near", "element:7"]
    assert edge_set(both) == {(0, 1), (1, 0), (2, 1), (1, 2)}
    # exactly 25 m is not "less than 25 m"
    exact = gb.build(SceneSnapshot(0.0, actors([("a", "car", 15.0, 20.0, 0.0)])))
    assert exact.node_ids == ["a"]


def test_all_ordered_actor_pairs_no_self_loops():
    gb = GraphBuilder(sign_map(), cfg())
    b = gb.build(SceneSnapshot(0.0, actors([(f"v{i}", "car", 5.0 * i, 0.0, 0.0) for i in range(4)])))
    assert b.num_edges == 12
    assert edge_set(b) == {(i, j) for i in range(4) for j in range(4) if i != j}
    # documented order: source-major
    assert b.edge_index[:, :3].T.tolist() == [[0, 1], [0, 2], [0, 3]]


def test_ego_radius_filter_300m():
    rows = [("x", "car", 0.0, 299.0, 0.0), ("ego", "car", 0.0, 0.0, 0.0), ("y", "car", 301.0, 0.0, 0.0)]
    gb = GraphBuilder(sign_map(), cfg())
    b = gb.build(SceneSnapshot(0.0, actors(rows), ego_id="ego"))
    assert b.node_ids == ["x", "ego"]
    assert b.meta["dropped"]["ego_radius"] == 1 and b.meta["ego_found"]
    np.testing.assert_array_equal(gb.last_actor_index, [0, 1])
    # no ego id, or an ego id not in the scene: no distance filter
    assert gb.build(SceneSnapshot(0.0, actors(rows))).node_ids == ["x", "ego", "y"]
    b = gb.build(SceneSnapshot(0.0, actors(rows), ego_id="nobody"))
    assert b.node_ids == ["x", "ego", "y"] and not b.meta["ego_found"]


def test_max_actors_keeps_nearest_to_ego_in_input_order():
    rows = [("d40", "car", 40.0, 0.0, 0.0), ("d10", "car", 0.0, 10.0, 0.0), ("ego", "car", 0.0, 0.0, 0.0),
            ("d30", "car", -30.0, 0.0, 0.0), ("d20", "car", 0.0, -20.0, 0.0)]
    gb = GraphBuilder(sign_map(), cfg(max_actors=3))
    b = gb.build(SceneSnapshot(0.0, actors(rows), ego_id="ego"))
    assert b.node_ids == ["d10", "ego", "d20"] and b.meta["dropped"]["max_actors"] == 2
    np.testing.assert_array_equal(b.meta["actor_index"], [1, 2, 4])


def test_vehicle_classes_only_and_actor_index():
    rows = [("p", "pedestrian", 0.0, 0.0, 0.0), ("c", "Car", 1.0, 0.0, 0.0), ("b", "bicycle", 2.0, 0.0, 0.0),
            ("t", "truck", 3.0, 0.0, 0.0)]
    gb = GraphBuilder(sign_map(), cfg())
    snap = SceneSnapshot(0.0, actors(rows))
    b = gb.build(snap)
    assert b.node_ids == ["c", "t"] and b.meta["non_vehicles"] == 2
    sel = snap.actors.select(gb.last_actor_index)
    assert sel.track_ids == b.node_ids[: b.meta["num_actors"]]


def test_nonfinite_and_unobserved_current_state_are_counted_drops():
    act = actors([("ok", "car", 0.0, 0.0, 0.0), ("nan", "car", 1.0, 0.0, 0.0), ("old", "car", 2.0, 0.0, 0.0)])
    act.positions[1, -1, 0] = np.nan
    act.mask[2, -1] = False
    act.velocities[0, 1] = np.inf                     # one bad past state of a kept actor
    b = GraphBuilder(sign_map(), cfg()).build(SceneSnapshot(0.0, act))
    assert b.node_ids == ["ok"]
    assert b.meta["dropped"]["nonfinite"] == 1 and b.meta["dropped"]["no_current_state"] == 1
    assert b.meta["nonfinite_states"] == 1
    assert b.past_states[0, 1].tolist() == [0.0] * 6 and np.isfinite(b.past_states).all()


def test_light_node_type_follows_state():
    lights = [element(i, ElementKind.TRAFFIC_LIGHT, (5.0 * i, 0.0), (5.0 * i, 10.0)) for i in (1, 2, 3, 4, 5)]
    m = sign_map(*lights, element(8, ElementKind.YIELD_SIGN, (0.0, 5.0), (0.0, 15.0)))
    gb = GraphBuilder(m, cfg())
    states = {1: LightState.RED, 2: LightState.GREEN, 3: LightState.YELLOW, 4: LightState.UNKNOWN, 5: 17}
    b = gb.build(SceneSnapshot(0.0, actors([("a", "car", 10.0, 0.0, 0.0)]), light_states=states))
    assert b.node_ids == ["a"] + [f"element:{i}" for i in (1, 2, 3, 4, 5, 8)]
    assert b.node_types.argmax(axis=1).tolist() == [
        NodeType.VEHICLE, NodeType.RED_LIGHT, NodeType.GREEN_LIGHT, NodeType.YELLOW_LIGHT,
        NodeType.UNKNOWN_LIGHT, NodeType.UNKNOWN_LIGHT, NodeType.YIELD_SIGN]
    assert b.meta["bad_light_states"] == 1                 # 17 is no LightState
    assert (b.node_types.sum(axis=1) == 1).all()
    b2 = gb.build(SceneSnapshot(0.0, actors([("a", "car", 10.0, 0.0, 0.0)])))  # no states at all
    assert b2.node_types[1:6].argmax(axis=1).tolist() == [NodeType.UNKNOWN_LIGHT] * 5
    np.testing.assert_array_equal(b.element_ids, [-1, 1, 2, 3, 4, 5, 8])
    assert b.is_actor.tolist() == [True] + [False] * 6


def test_past_states_in_node_frame():
    h = math.radians(30.0)
    act = actors([("a", "car", 100.0, 50.0, h, 10.0), ("b", "car", 0.0, 0.0, math.pi / 2)])
    # b heads north but moves east at 3 m/s (to its right): node velocity (+3, 0)
    act.velocities[1] = [3.0, 0.0]
    act.positions[1] = np.array([0.0, 0.0]) - np.outer(0.5 * np.arange(4, -1, -1), [3.0, 0.0])
    act.mask[1, :2] = False                                 # two padded states
    act.positions[1, :2] = 123.0                            # garbage in padded slots
    b = GraphBuilder(sign_map(), cfg()).build(SceneSnapshot(0.0, act))
    ps = b.past_states
    assert ps.shape == (2, 5, 6) and ps.dtype == np.float32
    k = np.arange(4, -1, -1)
    np.testing.assert_allclose(ps[0, :, 0:2], np.stack([np.zeros(5), -5.0 * k], axis=1), atol=1e-5)
    np.testing.assert_allclose(ps[0, :, 2:4], np.tile([0.0, 10.0], (5, 1)), atol=1e-5)
    np.testing.assert_array_equal(ps[0, :, 4:6], 1.0)
    np.testing.assert_allclose(ps[1, 2:, 0:2], [[-3.0, 0.0], [-1.5, 0.0], [0.0, 0.0]], atol=1e-5)
    np.testing.assert_allclose(ps[1, 2:, 2:4], np.tile([3.0, 0.0], (3, 1)), atol=1e-5)
    np.testing.assert_array_equal(ps[1, :2], 0.0)           # padded: zeros, mask 0
    np.testing.assert_array_equal(ps[1, 2:, 4:6], 1.0)
    np.testing.assert_allclose(b.node_poses, [[100.0, 50.0, h], [0.0, 0.0, math.pi / 2]], rtol=1e-6)


def test_element_nodes_pose_and_states():
    m = sign_map(element(3, ElementKind.STOP_SIGN, (10.0, 0.0), (10.0, -10.0)))
    b = GraphBuilder(m, cfg()).build(SceneSnapshot(0.0, actors([("a", "car", 0.0, 0.0, 0.0)])))
    np.testing.assert_allclose(b.node_poses[1], [10.0, 0.0, -math.pi / 2], atol=1e-6)
    np.testing.assert_array_equal(b.past_states[1, :, :4], 0.0)
    np.testing.assert_array_equal(b.past_states[1, :, 4:], 1.0)
    np.testing.assert_allclose(b.actor_sizes, [[4.5, 1.8], [0.0, 0.0]], rtol=1e-6)


@pytest.mark.parametrize("raster", [COARSE, RasterSpec(resolution=1.0, elements_in_raster=True)])
def test_empty_scene(raster):
    gb = GraphBuilder(builtin_map(), cfg(raster))
    for act in (ActorHistories.empty(3.0), actors([("p", "pedestrian", 0.0, 0.0, 0.0)], stamp=3.0)):
        b = gb.build(SceneSnapshot(3.0, act, {1: LightState.RED}, ego_id="ego"))
        b.validate()
        assert b.num_nodes == 0 and b.num_edges == 0
        assert b.node_types.shape == (0, 7) and b.node_poses.shape == (0, 3)
        assert b.past_states.shape == (0, 5, 6)
        assert b.rasters.shape == (0, raster.channels, 40, 40) and b.rasters.dtype == np.uint8
        assert b.edge_index.shape == (2, 0) and b.edge_index.dtype == np.int64
        assert b.scene_sizes.tolist() == [0] and b.scene_stamps.tolist() == [3.0]
        assert b.node_ids == [] and gb.last_actor_index.shape == (0,)


def test_single_actor_has_no_edges():
    b = GraphBuilder(sign_map(), cfg()).build(SceneSnapshot(0.0, actors([("a", "car", 0.0, 0.0, 0.0)])))
    assert b.num_nodes == 1 and b.edge_index.shape == (2, 0)


def test_elements_in_raster_mode():
    spec = RasterSpec(elements_in_raster=True)
    gb = GraphBuilder(builtin_map(), cfg(spec))
    snap = example_snapshot(0.0)
    b = gb.build(snap)
    b.validate()
    assert b.is_actor.all() and b.num_nodes == 6          # elements are not nodes
    assert (b.node_types.argmax(axis=1) == NodeType.VEHICLE).all()
    assert b.num_edges == 30                               # actor pairs only
    assert b.rasters.shape == (6, 13, 200, 200)
    # car_2 waits 2 m before light 2 (RED): the red disc is 2 m ahead, on its centreline:
    # row (30 - 2) / 0.2 - 0.5 = 139.5, col 99.5
    car2 = b.node_ids.index("car_2")
    assert b.rasters[car2, 9, 139:141, 99:101].all()
    # ego sees light 1 (GREEN) 18 m ahead: row (30 - 18) / 0.2 - 0.5 = 59.5
    ego = b.node_ids.index("ego")
    assert b.rasters[ego, 10, 59:61, 99:101].all()
    assert not b.rasters[:, 11].any()                      # no yellow light in the scene


def test_builtin_example_scene_hand_counted():
    gb = GraphBuilder(builtin_map(), PipelineConfig())
    b = gb.build(example_snapshot(5.0))
    b.validate()
    assert b.node_ids == ["ego", "car_1", "car_2", "car_3", "truck_4", "car_5", "element:1", "element:2",
                          "element:3", "element:4", "element:10", "element:11"]
    # light 1 eastbound GREEN, 2 northbound RED, 3 westbound GREEN, 4 southbound absent -> UNKNOWN
    assert b.node_types.argmax(axis=1).tolist() == [0] * 6 + [
        NodeType.GREEN_LIGHT, NodeType.RED_LIGHT, NodeType.GREEN_LIGHT, NodeType.UNKNOWN_LIGHT,
        NodeType.STOP_SIGN, NodeType.YIELD_SIGN]
    assert LIGHT_IDS == {"east": 1, "north": 2, "west": 3, "south": 4}
    # element-actor pairs < 25 m: ego-1 (18 m), car_1-3 (20 m), car_2 (1.75,-10) to 1 (12.8 m),
    # 2 (2 m), 3 (13.3 m), 4 (18.3 m), truck_4-10 (12 m), car_5-11 (10 m): 8 pairs
    # car_3 (-1.75, 48) is 40 m from light 4: connected to no element
    assert b.num_edges == 6 * 5 + 2 * 8
    es = edge_set(b)
    assert (6, 0) in es and (0, 6) in es and (10, 4) in es and (11, 5) in es and (9, 2) in es
    assert not any((e, 3) in es for e in range(6, 12))
    # the ego drives on its lane: vehicle motion path under it, rows around the node row
    # (30 / 0.2 - 0.5 = 149.5), centre columns 99, 100
    assert b.rasters[0, 6, 140:160, 99:101].all()
    assert b.rasters.shape == (12, 7, 200, 200)


def test_64_vehicles_16_elements_vectorized_counts():
    gm = grid_map(2, 2)
    gb = GraphBuilder(gm, cfg())
    snap = random_snapshot(gm, 64, seed=1)
    b = gb.build(snap)
    b.validate()
    a = b.meta["num_actors"]
    assert a == 64 and b.meta["num_elements"] == 16 and b.num_nodes == 80
    src, dst = b.edge_index
    assert not np.any(src == dst) and b.edge_index.dtype == np.int64
    assert len(edge_set(b)) == b.num_edges                  # no duplicates
    # element-actor edges match a brute-force distance check
    brute = {(i, j) for i in range(a, 80) for j in range(a)
             if np.hypot(*(snap.actors.positions[gb.last_actor_index[j], -1] - gm.elements[
                 [e.id for e in gm.elements].index(b.element_ids[i])].position)) < 25.0}
    got = {(i, j) for i, j in zip(src.tolist(), dst.tolist()) if i >= a}
    assert got == brute and b.num_edges == 64 * 63 + 2 * len(brute)


def test_history_length_mismatch_is_a_clear_error():
    act = actors([("a", "car", 0.0, 0.0, 0.0)], T=4)
    with pytest.raises(ValueError, match="history length"):
        GraphBuilder(sign_map(), cfg()).build(SceneSnapshot(0.0, act))


def test_demo_and_bench_jobs_run(tmp_path, capsys):
    from tgn_ros.bench import graph as bench_graph
    from tgn_ros.jobs import demo_scene

    assert demo_scene.main(["--out", str(tmp_path), "--resolution", "1.0"]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["map.png", "raster_ego.png", "raster_element_2.png"]
    out = capsys.readouterr().out
    assert "nodes: 12 = VEHICLE 6" in out and "edges: 46 = 30 actor->actor + 8 element->actor" in out
    assert bench_graph.main(["--reps", "2", "--resolutions", "1.0", "--big-grid", "0", "--cv-threads", "0"]) == 0
    out = capsys.readouterr().out
    assert "40x40" in out and "   80  4278" in out
