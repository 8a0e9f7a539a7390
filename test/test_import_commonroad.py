"""tgn import commonroad: a scenario built with commonroad-io's own classes, written as 2020a XML,
imported into a map + input bag and read back through the node's decoders."""
import json
import math
import os

import numpy as np
import pytest
from commonroad.common.common_lanelet import LaneletType, LineMarking, StopLine
from commonroad.common.common_scenario import ScenarioID
from commonroad.common.file_writer import CommonRoadFileWriter, OverwriteExistingFile
from commonroad.common.util import FileFormat
from commonroad.geometry.obstacle_shapes.rect_obstacle_shape import RectObstacleShape
from commonroad.planning.planning_problem import PlanningProblemSet
from commonroad.prediction.prediction import TrajectoryPrediction
from commonroad.scenario.lanelet import Lanelet, LaneletNetwork
from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
from commonroad.scenario.scenario import Scenario
from commonroad.scenario.state import ExtendedPMState, InitialState
from commonroad.scenario.traffic_light import (TrafficLight, TrafficLightCycle, TrafficLightCycleElement,
                                               TrafficLightDirection, TrafficLightState)
from commonroad.scenario.traffic_sign import TrafficSign, TrafficSignElement, TrafficSignIDUsa
from commonroad.scenario.trajectory import Trajectory

from msg_adapters.bag import BagReader
from msg_adapters.objects import decode_odometry
from msg_adapters.scenario import TOPIC_OBJECTS, read_scenario
from tgn_ros.importers.commonroad import CommonRoadImportError, import_commonroad
from tgn_ros.importers.commonroad_map import convert_map
from tgn_ros.importers.commonroad_scenario import light_states
from tgn_ros.importers.ngsim import import_ngsim, ngsim_splits, obstacle_starts, shared_vehicles
from tgn_ros.jobs import import_data
from tgn_ros.scene.map_format import load_map
from tgn_ros.types import ElementKind, LightState

DT = 0.1
T0 = 1e9
# light 100 (all directions): red 10 steps, red_yellow 5, green 20, yellow 5 (cycle of 40 steps)
CYCLE_ALL = [(TrafficLightState.RED, 10), (TrafficLightState.RED_YELLOW, 5), (TrafficLightState.GREEN, 20),
             (TrafficLightState.YELLOW, 5)]
# light 101 (left turn only): green 10, inactive 30, starting at step 5
CYCLE_LEFT = [(TrafficLightState.GREEN, 10), (TrafficLightState.INACTIVE, 30)]


def _lanelet(lid, left, right, pred=(), succ=(), kind=LaneletType.URBAN, marks=(LineMarking.SOLID, LineMarking.DASHED),
             stop_line=None):
    left, right = np.asarray(left, float), np.asarray(right, float)
    return Lanelet(left, 0.5 * (left + right), right, lid, list(pred), list(succ),
                   line_marking_left_vertices=marks[0], line_marking_right_vertices=marks[1],
                   lanelet_type={kind}, stop_line=stop_line)


def _arc(cx, cy, r, a0, a1, n=7):
    a = np.linspace(a0, a1, n)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


def _network():
    """Approach 1 (x 0..50, stop line at x = 48) -> straight 2, left turn 3, right turn 4; a
    sidewalk 5; a side road 6 with a stop sign, ending on nothing."""
    stop = StopLine(np.array([48.0, 0.0]), np.array([48.0, 3.5]), LineMarking.SOLID)
    l1 = _lanelet(1, [[0, 3.5], [25, 3.5], [50, 3.5]], [[0, 0], [25, 0], [50, 0]], succ=[2, 3, 4], stop_line=stop)
    l2 = _lanelet(2, [[50, 3.5], [80, 3.5]], [[50, 0], [80, 0]], pred=[1])
    # left turn around (50, 13.5): radius 10 (left bound) / 13.5 (right bound), heading 0 -> +90 deg
    l3 = _lanelet(3, _arc(50, 13.5, 10.0, -math.pi / 2, 0.0), _arc(50, 13.5, 13.5, -math.pi / 2, 0.0), pred=[1],
                  marks=(LineMarking.NO_MARKING, LineMarking.NO_MARKING))
    # right turn around (50, -10): radius 13.5 (left bound) / 10 (right bound), heading 0 -> -90 deg
    l4 = _lanelet(4, _arc(50, -10, 13.5, math.pi / 2, 0.0), _arc(50, -10, 10.0, math.pi / 2, 0.0), pred=[1],
                  marks=(LineMarking.CURB, LineMarking.CURB))
    l5 = _lanelet(5, [[0, 6.0], [50, 6.0]], [[0, 3.5], [50, 3.5]], kind=LaneletType.SIDEWALK)
    l6 = _lanelet(6, [[0, -20], [30, -20]], [[0, -23.5], [30, -23.5]])
    net = LaneletNetwork.create_from_lanelet_list([l1, l2, l3, l4, l5, l6])
    net.add_traffic_light(TrafficLight(100, np.array([49.0, -2.0]), TrafficLightCycle(
        [TrafficLightCycleElement(s, d) for s, d in CYCLE_ALL]), direction=TrafficLightDirection.ALL), {1})
    net.add_traffic_light(TrafficLight(101, np.array([49.0, -2.0]), TrafficLightCycle(
        [TrafficLightCycleElement(s, d) for s, d in CYCLE_LEFT], time_offset=5),
        direction=TrafficLightDirection.LEFT), {1})
    net.add_traffic_sign(TrafficSign(200, [TrafficSignElement(TrafficSignIDUsa.STOP)], {6}, np.array([30.0, -25.0])),
                         {6})
    net.add_traffic_sign(TrafficSign(201, [TrafficSignElement(TrafficSignIDUsa.MAX_SPEED, ["13.4"])], {1},
                                     np.array([5.0, -2.0])), {1})
    return net


def _obstacle(oid, kind, first_step, positions, orientations, speeds, length=4.5, width=1.8):
    shape = RectObstacleShape(width=width, length=length)
    p0 = np.asarray(positions[0], float)
    init = InitialState(time_step=first_step, position=p0, orientation=float(orientations[0]),
                        velocity=float(speeds[0]), acceleration=0.0, yaw_rate=0.0, slip_angle=0.0)
    states = [ExtendedPMState(time_step=first_step + k, position=np.asarray(p, float), velocity=float(v),
                              orientation=float(o), acceleration=0.0)
              for k, (p, o, v) in enumerate(zip(positions, orientations, speeds)) if k > 0]
    return DynamicObstacle(oid, kind, shape, init, TrajectoryPrediction(Trajectory(first_step + 1, states), shape))


def _car(oid=7, heading=0.0):
    """A car along lanelet 1 at 10 m/s for 50 steps; ``heading`` is what the file says."""
    xs = [(5.0 + 1.0 * k, 1.75) for k in range(50)]
    return _obstacle(oid, ObstacleType.CAR, 0, xs, [heading] * 50, [10.0] * 50)


def _truck():
    """A truck on a diagonal at 5 m/s from step 10 to step 30 (ends before the scenario does)."""
    a = math.radians(30.0)
    xs = [(10.0 + 0.5 * k * math.cos(a), -30.0 + 0.5 * k * math.sin(a)) for k in range(21)]
    return _obstacle(8, ObstacleType.TRUCK, 10, xs, [a] * 21, [5.0] * 21, length=12.0, width=2.5)


def _write(tmp_path, obstacles, map_name="Lanker", name="scenario.xml", map_id=1, configuration_id=1):
    sc = Scenario(DT, ScenarioID(country_id="USA", map_name=map_name, map_id=map_id,
                                 configuration_id=configuration_id, obstacle_behavior="T", prediction_id=1))
    sc.add_objects(_network())
    for o in obstacles:
        sc.add_objects(o)
    path = str(tmp_path / name)
    CommonRoadFileWriter(sc, PlanningProblemSet(), "tgn_ros test", "tgn_ros", "hand-made", set(),
                         file_format=FileFormat.XML).write_to_file(path, OverwriteExistingFile.ALWAYS)
    return path


def _state(cycle, offset, step):
    total = sum(d for _, d in cycle)
    k = (step - offset) % total
    for s, d in cycle:
        if k < d:
            return {TrafficLightState.RED: LightState.RED, TrafficLightState.RED_YELLOW: LightState.RED,
                    TrafficLightState.GREEN: LightState.GREEN, TrafficLightState.YELLOW: LightState.YELLOW,
                    TrafficLightState.INACTIVE: LightState.UNKNOWN}[s]
        k -= d
    raise AssertionError


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cr")
    xml = _write(tmp, [_car(), _truck()])
    out = tmp / "out"
    return import_commonroad(xml, str(out), split="val"), out


def test_files_and_info(imported):
    doc, out = imported
    sid = "USA_Lanker-1_1_T-1"
    assert doc["bag"] == os.path.join(str(out), f"{sid}.mcap")
    assert sorted(os.listdir(out)) == sorted([f"{sid}.mcap", f"{sid}.mcap.info.json", f"{sid}.map.json.gz"])
    with open(doc["bag"] + ".info.json") as f:
        info = json.load(f)
    assert info["dataset"] == "NGSIM (CommonRoad)" and info["location"] == "Lankershim"
    assert info["split"] == "val" and info["map_file"] == f"{sid}.map.json.gz"
    assert info["tracks"] == 2 and info["rows"] == 50 + 21 and info["signals"] is True
    assert info["warnings"] == [] and doc["warnings"] == []
    assert info["start_stamp_ns"] == int(T0 * 1e9)


def test_map_lanes(imported):
    _, out = imported
    m = load_map(str(out / "USA_Lanker-1_1_T-1.map.json.gz"))
    lanes = {l.id: l for l in m.lanes}
    assert sorted(lanes) == ["1", "2", "3", "4", "5", "6"]
    assert [l.id for l in m.lanes if not l.allows_vehicles] == ["5"]  # the sidewalk
    np.testing.assert_allclose(lanes["1"].centerline, [[0, 1.75], [25, 1.75], [50, 1.75]])
    np.testing.assert_allclose(lanes["1"].left_boundary[-1], [50, 3.5])
    assert (lanes["1"].left_is_marker, lanes["1"].right_is_marker) == (True, True)  # solid / dashed
    assert (lanes["3"].left_is_marker, lanes["4"].right_is_marker) == (False, False)  # no marking / curb
    # turn only after the branching of lanelet 1, from the heading change
    assert (lanes["1"].turn, lanes["2"].turn, lanes["3"].turn, lanes["4"].turn, lanes["6"].turn) == \
        (None, "straight", "left", "right", None)
    assert sorted(r.turn for r in m.turn_regions) == ["left", "right"]


def test_map_lane_graph_speed_limit_and_side(imported):
    _, out = imported
    m = load_map(str(out / "USA_Lanker-1_1_T-1.map.json.gz"))
    lanes = m.lane_by_id()
    assert m.lane_graph == "source" and m.driving_side == "right"  # USA
    assert lanes["1"].successors == ["2", "3", "4"] and lanes["3"].predecessors == ["1"]
    assert lanes["1"].speed_limit == pytest.approx(13.4) and lanes["2"].speed_limit is None  # MAX_SPEED sign 201
    assert [w.id for w in m.walkways] == ["5"] and m.crosswalks == []


def test_adjacent_lanelets_crosswalk_and_left_hand_country():
    a = _lanelet(1, [[0, 3.5], [50, 3.5]], [[0, 0], [50, 0]], marks=(LineMarking.DASHED, LineMarking.SOLID))
    b = _lanelet(2, [[0, 7.0], [50, 7.0]], [[0, 3.5], [50, 3.5]], marks=(LineMarking.DASHED, LineMarking.SOLID))
    a.adj_left, a.adj_left_same_direction = 2, True
    b.adj_right, b.adj_right_same_direction = 1, True
    cw = _lanelet(3, [[60, 0], [60, 7]], [[63, 0], [63, 7]], kind=LaneletType.CROSSWALK)
    sc = Scenario(DT, ScenarioID(country_id="JPN", map_name="Test", map_id=1))
    sc.add_objects(LaneletNetwork.create_from_lanelet_list([a, b, cw]))
    m, _, _ = convert_map("test.xml", sc)
    lanes = m.lane_by_id()
    assert m.driving_side == "left"
    assert lanes["1"].left.lane == "2" and lanes["1"].left.lane_change        # dashed
    assert lanes["2"].right.lane == "1" and not lanes["2"].right.lane_change  # its own right bound is solid
    assert lanes["1"].right is None
    (c,) = m.crosswalks
    assert c.id == "3" and not lanes["3"].allows_vehicles and c.light_id is None
    np.testing.assert_allclose(c.centerline[:, 0], 61.5)


def test_map_elements_and_control_regions(imported):
    _, out = imported
    m = load_map(str(out / "USA_Lanker-1_1_T-1.map.json.gz"))
    els = m.element_by_id()
    # lights 100 (all directions) and 101 (left arrow) of one approach are one element; the
    # speed-limit sign 201 is no element
    assert sorted(els) == [100, 200]
    lanes = {l.id: l for l in m.lanes}
    every = els[100]
    assert every.kind == ElementKind.TRAFFIC_LIGHT
    assert "traffic lights 100 (all), 101 (left)" in every.source and "state from 100" in every.source
    # start at the stop line (x = 48, between the centreline's points at x = 25 and 50)
    np.testing.assert_allclose(every.position, [48.0, 1.75])
    assert all(np.allclose(c.start, [48.0, 1.75]) for c in every.control_regions)
    ends = sorted(tuple(np.round(c.end, 3)) for c in every.control_regions)  # 101's region is one of them
    assert ends == sorted(tuple(np.round(lanes[i].centerline[-1], 3)) for i in ("2", "3", "4"))
    stop = els[200]
    assert stop.kind == ElementKind.STOP_SIGN
    np.testing.assert_allclose(stop.control_regions[0].start, [30.0, -21.75])
    np.testing.assert_allclose(stop.control_regions[0].end, [40.0, -21.75])  # no successor: 10 m on


def test_bag_tracks_stamps_and_lights(imported):
    doc, _ = imported
    rec = read_scenario(doc["bag"])
    assert sorted(rec.tracks) == ["7", "8"]
    t7, xy7 = rec.tracks["7"]
    np.testing.assert_allclose(t7, T0 + DT * np.arange(50), atol=1e-6)
    np.testing.assert_allclose(xy7[:, 0], 5.0 + np.arange(50), atol=1e-3)
    t8, xy8 = rec.tracks["8"]
    np.testing.assert_allclose(t8, T0 + DT * np.arange(10, 31), atol=1e-6)
    np.testing.assert_allclose(xy8[0], [10.0, -30.0], atol=1e-3)
    # the truck's track ends at step 31 (a DELETE in the first frame without it)
    ends = [(t, it.track_id) for t, kind, items in rec.events if kind == "objects" for it in items
            if type(it).__name__ == "TrackEnd"]
    assert ends == [(pytest.approx(T0 + 3.1, abs=1e-6), "8")]
    objs = [it for _, kind, items in rec.events if kind == "objects" for it in items
            if type(it).__name__ == "ObjectObservation"]
    truck = next(o for o in objs if o.track_id == "8")
    assert truck.object_class == "truck" and truck.length == pytest.approx(12.0) and truck.width == pytest.approx(2.5)
    assert truck.yaw == pytest.approx(math.radians(30.0), abs=1e-3)
    assert len(rec.true_lights) == 50
    for t, states in rec.true_lights:
        step = int(round((t - T0) / DT))
        assert states == {100: _state(CYCLE_ALL, 0, step)}, step  # the through light's state
    assert {s[100] for _, s in rec.true_lights} == {LightState.RED, LightState.GREEN, LightState.YELLOW}
    lights_in = [ev for ev in rec.events if ev[1] == "lights"]
    assert len(lights_in) == 50


def test_approach_state_follows_the_through_light_and_lights_apart_stay_apart():
    net = _network()
    # a right arrow on the same approach, always green: with the left arrow green too, a
    # majority over the three lights would read GREEN while the through light is red
    net.add_traffic_light(TrafficLight(102, np.array([49.0, -2.0]), TrafficLightCycle(
        [TrafficLightCycleElement(TrafficLightState.GREEN, 40)]), direction=TrafficLightDirection.RIGHT), {1})
    # a light of another approach (lanelet 6, 20 m away)
    net.add_traffic_light(TrafficLight(103, np.array([30.0, -25.0]), TrafficLightCycle(
        [TrafficLightCycleElement(TrafficLightState.GREEN, 40)]), direction=TrafficLightDirection.ALL), {6})
    sc = Scenario(DT, ScenarioID(country_id="USA", map_name="Lanker", map_id=1))
    sc.add_objects(net)
    m, _, state_of = convert_map("test.xml", sc)
    assert state_of == {100: [100], 103: [103]}
    assert sorted(m.element_by_id()) == [100, 103, 200]
    for step in range(5, 10):  # 100 red, 101 (left) green, 102 (right) green
        assert light_states(sc, state_of, step) == {100: LightState.RED, 103: LightState.GREEN}
    # an approach with turn arrows only reads the majority of its lights
    assert light_states(sc, {101: [101, 102]}, 7) == {101: LightState.GREEN}


def test_odometry_carries_velocity_along_heading(tmp_path):
    doc = import_commonroad(_write(tmp_path, [_truck()]), str(tmp_path / "out"), objects_type="odometry")
    assert doc["tracker_velocity"] is True
    msgs = [m for topic, m, _ in BagReader(doc["bag"]).messages(topics=[TOPIC_OBJECTS])]
    assert len(msgs) == 21
    obs = decode_odometry(msgs[0], "map").observations[0]
    a = math.radians(30.0)
    assert (obs.vx, obs.vy) == (pytest.approx(5.0 * math.cos(a), abs=1e-3), pytest.approx(5.0 * math.sin(a), abs=1e-3))


def test_heading_against_motion_is_an_error(tmp_path):
    xml = _write(tmp_path, [_car(heading=math.pi / 2)])
    with pytest.raises(CommonRoadImportError, match="orientation differs from the direction of motion by 90"):
        import_commonroad(xml, str(tmp_path / "out"))
    assert not os.path.exists(tmp_path / "out")


def test_obstacle_far_outside_the_map_is_a_warning(tmp_path):
    far = _obstacle(9, ObstacleType.CAR, 0, [(5000.0 + k, 0.0) for k in range(20)], [0.0] * 20, [10.0] * 20)
    doc = import_commonroad(_write(tmp_path, [_car(), far], map_name="Custom"), str(tmp_path / "out"))
    assert len(doc["warnings"]) == 1
    assert "lie more than 100 m outside the map" in doc["warnings"][0] and "28.6 %" in doc["warnings"][0]
    assert doc["dataset"] == "CommonRoad" and doc["location"] == "Custom" and "split" not in doc


def test_unreadable_file_is_an_error(tmp_path, capsys):
    bad = tmp_path / "broken.xml"
    bad.write_text("<commonRoad><lanelet id='1'><leftBound>")
    with pytest.raises(CommonRoadImportError, match="broken.xml.*not readable"):
        import_commonroad(str(bad), str(tmp_path / "out"))
    with pytest.raises(CommonRoadImportError, match="does not exist"):
        import_commonroad(str(tmp_path / "missing.xml"), str(tmp_path / "out"))
    assert not os.path.exists(tmp_path / "out")
    assert import_data.main(["commonroad", str(bad), "--out", str(tmp_path / "out")]) == 1
    assert "tgn import: error: CommonRoad scenario" in capsys.readouterr().err


def _car_at(oid, y, first_step=0):
    xs = [(5.0 + 1.0 * k, y) for k in range(30)]
    return _obstacle(oid, ObstacleType.CAR, first_step, xs, [0.0] * 30, [10.0] * 30)


@pytest.fixture()
def ngsim_root(tmp_path):
    """An NGSIM folder: one bsd3 scenario; unverified ones that copy it, copy each other, are new,
    or share a vehicle with a held-out (Lankershim-2) scenario."""
    root = tmp_path / "ngsim"
    bsd3 = root / "bsd3" / "scenarios"
    lanker = root / "unverified" / "scenarios" / "NGSIM" / "Lankershim"
    bsd3.mkdir(parents=True)
    lanker.mkdir(parents=True)
    _write(bsd3, [_car_at(301, 1.0), _car_at(302, 2.5)], map_id=1, configuration_id=4, name="USA_Lanker-1_4_T-1.xml")
    # the train scenario under another name, less one vehicle (another planning problem's ego)
    _write(lanker, [_car_at(302, 2.5)], map_id=1, configuration_id=5, name="USA_Lanker-1_5_T-1.xml")
    _write(lanker, [_car_at(303, 4.0, first_step=5), _car_at(304, 5.5, first_step=5)], map_id=1, configuration_id=6,
           name="USA_Lanker-1_6_T-1.xml")
    _write(lanker, [_car_at(304, 5.5, first_step=5)], map_id=1, configuration_id=7, name="USA_Lanker-1_7_T-1.xml")
    # a vehicle of the held-out USA_Lanker-2_1 in a train scenario, its clock counted from another start
    _write(lanker, [_car_at(305, 7.0, first_step=9), _car_at(306, 8.5)], map_id=1, configuration_id=8,
           name="USA_Lanker-1_8_T-1.xml")
    _write(lanker, [_car_at(305, 7.0, first_step=2)], map_id=2, configuration_id=1, name="USA_Lanker-2_1_T-1.xml")
    _write(lanker, [_car_at(307, 10.0)], map_id=2, configuration_id=2, name="USA_Lanker-2_2_T-1.xml")
    # shares USA_Lanker-2_1's vehicle: dealt with it, to val
    _write(lanker, [_car_at(305, 7.0, first_step=12), _car_at(308, 11.5)], map_id=2, configuration_id=3,
           name="USA_Lanker-2_3_T-1.xml")
    _write(lanker, [_car_at(309, 13.0)], map_id=2, configuration_id=4, name="USA_Lanker-2_4_T-1.xml")
    return root


def test_obstacle_starts_reads_where_and_when_each_obstacle_starts(ngsim_root):
    path = ngsim_root / "unverified" / "scenarios" / "NGSIM" / "Lankershim" / "USA_Lanker-1_6_T-1.xml"
    assert obstacle_starts(str(path)) == frozenset({(5.0, 4.0, 5), (5.0, 5.5, 5)})


def test_ngsim_splits_leave_out_copies_and_keep_every_vehicle_in_one_split(ngsim_root):
    lines = []
    splits = ngsim_splits(str(ngsim_root), log=lines.append)
    names = {k: [os.path.basename(p) for p in v] for k, v in splits.items()}
    # held out dealt alternately by number, USA_Lanker-2_3 together with USA_Lanker-2_1
    assert names == {"train": ["USA_Lanker-1_4_T-1.xml", "USA_Lanker-1_6_T-1.xml"],
                     "val": ["USA_Lanker-2_1_T-1.xml", "USA_Lanker-2_3_T-1.xml"],
                     "test": ["USA_Lanker-2_2_T-1.xml", "USA_Lanker-2_4_T-1.xml"]}
    assert any("USA_Lanker-1_5_T-1.xml left out, a copy of USA_Lanker-1_4_T-1.xml" in s for s in lines)
    assert any("USA_Lanker-1_7_T-1.xml left out, a copy of USA_Lanker-1_6_T-1.xml" in s for s in lines)
    assert any("USA_Lanker-1_8_T-1.xml left out, 1 of its vehicles are in val / test" in s for s in lines)


def test_shared_vehicles_needs_a_share_of_the_track():
    track = frozenset((k, 0) for k in range(20))
    assert shared_vehicles([track], [frozenset((k, 0) for k in range(10, 40))]) == 1
    assert shared_vehicles([track], [frozenset((k, 0) for k in range(17, 40))]) == 0  # 3 points
    assert shared_vehicles([track], [frozenset((k, 1) for k in range(20))]) == 0


def test_ngsim_reimport_removes_recordings_no_longer_in_the_split(ngsim_root, tmp_path):
    out = tmp_path / "out"
    val = out / "val"
    val.mkdir(parents=True)
    # an earlier import that held a scenario that now trains, and a bag of the user's own beside it
    for name, dataset in (("USA_Lanker-1_6_T-1", "NGSIM (CommonRoad)"), ("mine", "CommonRoad")):
        (val / f"{name}.mcap").write_bytes(b"")
        (val / f"{name}.map.json.gz").write_bytes(b"")
        (val / f"{name}.mcap.info.json").write_text(json.dumps(
            {"format": "tgn_imported_recording", "dataset": dataset, "map_file": f"{name}.map.json.gz"}))
    lines = []
    infos = import_ngsim(str(ngsim_root), str(out), splits=("val",), log=lines.append)
    assert [d["name"] for d in infos] == ["USA_Lanker-2_1_T-1", "USA_Lanker-2_3_T-1"]
    assert sorted(os.listdir(val)) == sorted([f"USA_Lanker-2_{k}_T-1{ext}" for k in (1, 3)
                                              for ext in (".mcap", ".mcap.info.json", ".map.json.gz")]
                                             + ["mine.mcap", "mine.mcap.info.json", "mine.map.json.gz"])
    assert any("removed USA_Lanker-1_6_T-1" in s for s in lines)
