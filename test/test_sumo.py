"""SUMO data generation: hand-made net -> map, SUMO conversions, the ci preset bag, determinism.

The fixture ``test/data/sumo_tiny.{nod,edg}.xml`` is an east-west arterial (2 lanes per direction,
lane width 3.2 m, so 6.4 m per direction) crossed by three 1-lane-per-direction streets (3.2 m per
direction) at x = 0 (TL, signalized), 150 (ST, all-way stop), 300 (PR, priority, E-W major).  With
netconvert's corner radius of 6 m (``--default.junctions.radius 6``) the stop lines lie
6 + 3.2 = 9.2 m from the junction centre on the arterial and 6 + 6.4 = 12.4 m on the streets.
"""
import json
import math
import os
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from tgn_ros.scene.map_format import load_map
from tgn_ros.types import ElementKind, LightState

from tgn_ros.sumo.convert_map import convert_net, offset_polyline, parse_element_source
from tgn_ros.sumo.networks import CI_NETWORK, DEMO_NETWORK, NETWORKS, junction_types, netconvert_plain, networks_for_split
from tgn_ros.sumo.record import light_state_from_tls, sumo_angle_to_yaw, sumo_to_center
from tgn_ros.sumo.scenario import OcclusionSpec, ScenarioSpec, choose_ego, occlusion_episodes

DATA = Path(__file__).resolve().parent / "data"


def _segment_offsets(center, boundary):
    """Signed distance (left +) of boundary vertices k and k+1 from the line of centre segment k."""
    u = np.diff(center, axis=0)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    out = []
    for k in range(len(u)):
        for j in (k, k + 1):
            d = boundary[j] - center[k]
            out.append(u[k, 0] * d[1] - u[k, 1] * d[0])
    return np.array(out)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("net") / "sumo_tiny.net.xml"
    netconvert_plain(str(DATA / "sumo_tiny.nod.xml"), str(DATA / "sumo_tiny.edg.xml"), str(out))
    return convert_net(str(out), "sumo_tiny")


# ------------------------------------------------------------------------------ map conversion

def test_tiny_elements_counts_and_kinds(tiny):
    m = tiny.map
    assert m.name == "sumo_tiny" and m.frame_id == "map"
    kinds = Counter(e.kind for e in m.elements)
    # TL: one light per approach (4); ST: 4 stop signs; PR: yield only on the two minor approaches
    assert kinds == {ElementKind.TRAFFIC_LIGHT: 4, ElementKind.STOP_SIGN: 4, ElementKind.YIELD_SIGN: 2}
    assert sorted(e.id for e in m.elements) == list(range(1, 11))
    by_edge = {parse_element_source(e.source)["edge"]: e for e in m.elements}
    assert {k for k, e in by_edge.items() if e.kind == ElementKind.YIELD_SIGN} == {"N3_PR", "S3_PR"}
    assert {k for k, e in by_edge.items() if e.kind == ElementKind.TRAFFIC_LIGHT} == {"W_TL", "ST_TL", "N1_TL", "S1_TL"}
    assert {k for k, e in by_edge.items() if e.kind == ElementKind.STOP_SIGN} == {"TL_ST", "PR_ST", "N2_ST", "S2_ST"}


@pytest.mark.parametrize("edge, pos, heading_deg", [
    # arterial eastbound into TL: lanes at y = -4.8, -1.6 -> mean -3.2; stop line x = -9.2
    ("W_TL", (-9.2, -3.2), 0.0),
    ("ST_TL", (9.2, 3.2), 180.0),
    # street southbound into TL: lane at x = -1.6; stop line y = 12.4
    ("N1_TL", (-1.6, 12.4), -90.0),
    ("S1_TL", (1.6, -12.4), 90.0),
    ("TL_ST", (150 - 9.2, -3.2), 0.0),
    ("N3_PR", (300 - 1.6, 12.4), -90.0),
])
def test_tiny_element_positions_and_headings(tiny, edge, pos, heading_deg):
    e = next(e for e in tiny.map.elements if parse_element_source(e.source)["edge"] == edge)
    np.testing.assert_allclose(e.position, pos, atol=0.05)
    assert len(e.control_regions) == 3  # right, straight, left
    for cr in e.control_regions:
        np.testing.assert_allclose(cr.start, pos, atol=0.05)
    d = math.degrees(e.heading) - heading_deg
    assert abs((d + 180) % 360 - 180) < 5.0


def test_tiny_heading_hand_computed(tiny):
    """W_TL: regions from (-9.2, -3.2) to left exit (1.6, 12.4), straight (9.2, -3.2), right (-1.6, -12.4)."""
    e = next(e for e in tiny.map.elements if parse_element_source(e.source)["edge"] == "W_TL")
    ends = sorted(tuple(np.round(c.end, 2)) for c in e.control_regions)
    assert ends == sorted([(1.6, 12.4), (9.2, -3.2), (-1.6, -12.4)])
    vs = [np.subtract(t, (-9.2, -3.2)) for t in [(1.6, 12.4), (9.2, -3.2), (-1.6, -12.4)]]
    mean = np.mean([v / np.linalg.norm(v) for v in vs], axis=0)
    assert e.heading == pytest.approx(math.atan2(mean[1], mean[0]), abs=1e-3)
    assert math.degrees(e.heading) == pytest.approx(1.33, abs=0.05)


def test_tiny_light_links_partition_the_tls(tiny):
    links = [l for l in tiny.lights.values()]
    assert len(links) == 4 and {l.tls_id for l in links} == {"TL"}
    all_idx = sorted(i for l in links for i in l.links)
    assert all_idx == list(range(len(all_idx)))  # every tls link belongs to exactly one approach
    w = next(l for l in links if l.edge == "W_TL")
    assert len(w.links) == 4 and len(w.through) == 2  # 2 lanes: right, 2x straight, left
    src = parse_element_source(tiny.map.element_by_id()[w.element_id].source)
    assert src["links"] == w.links and src["tls"] == "TL"


def test_tiny_lanes_widths_and_markers(tiny):
    lanes = {l.id: l for l in tiny.map.lanes}
    normal = [l for l in lanes.values() if not l.id.startswith(":")]
    assert len(normal) == 8 * 2 + 12 * 1  # 8 arterial edges x 2 lanes + 12 street edges x 1 lane
    assert all(l.allows_vehicles for l in lanes.values())
    for l in lanes.values():  # each boundary segment runs parallel to its centreline segment, 1.6 m off
        assert len(l.left_boundary) == len(l.right_boundary) == len(l.centerline)
        np.testing.assert_allclose(_segment_offsets(l.centerline, l.left_boundary), 1.6, atol=1e-6)
        np.testing.assert_allclose(_segment_offsets(l.centerline, l.right_boundary), -1.6, atol=1e-6)
    for l in normal:  # straight lanes: boundary vertices are exactly 3.2 m apart
        np.testing.assert_allclose(np.linalg.norm(l.left_boundary - l.right_boundary, axis=1), 3.2, atol=1e-6)
    w0, w1, n1 = lanes["W_TL_0"], lanes["W_TL_1"], lanes["N1_TL_0"]
    np.testing.assert_allclose(w0.centerline[:, 1], -4.8)
    np.testing.assert_allclose(w0.left_boundary[:, 1], -3.2)   # left of eastbound = north
    np.testing.assert_allclose(w0.right_boundary[:, 1], -6.4)
    np.testing.assert_allclose(w1.left_boundary[:, 1], 0.0)
    np.testing.assert_allclose(n1.left_boundary[:, 0], 0.0)    # left of southbound = east
    assert (w0.left_is_marker, w0.right_is_marker) == (True, False)   # shared with lane 1 / road edge
    assert (w1.left_is_marker, w1.right_is_marker) == (False, True)   # centre line / shared with lane 0
    assert (n1.left_is_marker, n1.right_is_marker) == (False, False)
    assert all(l.turn is None for l in normal)
    internal = [l for l in lanes.values() if l.id.startswith(":")]
    assert internal and all(not l.left_is_marker and not l.right_is_marker for l in internal)
    assert {l.turn for l in internal} == {"left", "right", "straight"}


def test_tiny_turn_regions(tiny):
    turning = [l for l in tiny.map.lanes if l.turn in ("left", "right")]
    regions = tiny.map.turn_regions
    assert len(regions) == len(turning)
    assert Counter(r.turn for r in regions) == Counter(l.turn for l in turning)
    for r, l in zip(regions, turning):
        assert len(r.polygon) == 2 * len(l.centerline)
        np.testing.assert_allclose(r.polygon[0], l.left_boundary[0])
    # every junction-internal left turn lies inside a junction (within 15 m of a junction centre)
    for l in turning:
        c = l.centerline.mean(axis=0)
        assert min(abs(c[0] - x) for x in (0, 150, 300)) < 15 and abs(c[1]) < 15


def test_tiny_map_roundtrip(tiny, tmp_path):
    from tgn_ros.scene.map_format import save_map

    p = str(tmp_path / "m.map.json.gz")
    save_map(tiny.map, p)
    m = load_map(p)
    assert len(m.lanes) == len(tiny.map.lanes) and len(m.elements) == 10
    assert m.light_ids() == sorted(tiny.lights)


def test_tiny_lane_graph_from_the_connections(tiny):
    lanes = {l.id: l for l in tiny.map.lanes}
    assert tiny.map.lane_graph == "source" and tiny.map.driving_side == "right"
    w0, w1 = lanes["W_TL_0"], lanes["W_TL_1"]
    # eastbound into TL: every successor is one of TL's internal lanes, and those lead on to roads
    assert w0.successors and all(s.startswith(":TL_") for s in w0.successors)
    for s in w0.successors:
        assert "W_TL_0" in lanes[s].predecessors
        ends = [n for n in lanes[s].successors if not n.startswith(":")] or \
               [n for m in lanes[s].successors for n in lanes[m].successors]
        assert ends and all(not n.startswith(":") for n in ends)
    assert lanes["TL_ST_0"].predecessors and all(p.startswith(":TL_") for p in lanes["TL_ST_0"].predecessors)
    # the two eastbound lanes are each other's neighbours (lane 1 is left of lane 0), lane change allowed
    assert (w0.left.lane, w0.left.lane_change, w0.right) == ("W_TL_1", True, None)
    assert (w1.right.lane, w1.right.lane_change, w1.left) == ("W_TL_0", True, None)
    assert all(l.left is None and l.right is None for l in lanes.values() if l.id.startswith(":"))
    assert w0.speed_limit == pytest.approx(13.89, abs=0.01)


def test_lefthand_net_with_crossings(tmp_path):
    out = netconvert_plain(str(DATA / "sumo_tiny.nod.xml"), str(DATA / "sumo_tiny.edg.xml"),
                           str(tmp_path / "lh.net.xml"),
                           extra=("--lefthand", "true", "--sidewalks.guess", "true", "--crossings.guess", "true"))
    m = convert_net(out, "lh").map
    lanes = {l.id: l for l in m.lanes}
    assert m.driving_side == "left"
    # westbound E_PR: lane 0 is the sidewalk on the left kerb, lanes 1 / 2 the road, 2 right of 1
    assert not lanes["E_PR_0"].allows_vehicles and lanes["E_PR_1"].allows_vehicles
    assert lanes["E_PR_1"].left is None  # the sidewalk is no neighbour of a road lane
    assert lanes["E_PR_1"].right.lane == "E_PR_2" and lanes["E_PR_2"].left.lane == "E_PR_1"
    assert lanes["E_PR_2"].centerline[0, 1] > lanes["E_PR_1"].centerline[0, 1]  # right of westbound = north
    assert m.crosswalks and m.walkways
    for c in m.crosswalks:
        assert c.id in lanes and not lanes[c.id].allows_vehicles and len(c.polygon) >= 4
    # the driving side inferred from the lanes alone agrees with the net's flag
    from tgn_ros.scene.map_format import infer_driving_side
    assert infer_driving_side(m.lanes) == "left"


def test_offset_polyline_hand_computed():
    pts = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])  # east then north (a left corner)
    left = offset_polyline(pts, 1.0)
    np.testing.assert_allclose(left, [[0, 1], [9, 1], [9, 10]], atol=1e-9)
    right = offset_polyline(pts, -1.0)
    np.testing.assert_allclose(right, [[0, -1], [11, -1], [11, 10]], atol=1e-9)


def test_convert_missing_file_names_it(tmp_path):
    with pytest.raises(ValueError, match="nope.net.xml"):
        convert_net(str(tmp_path / "nope.net.xml"))


# ------------------------------------------------------------------------------ conversions

@pytest.mark.parametrize("angle, yaw", [(0, math.pi / 2), (90, 0.0), (180, -math.pi / 2), (270, -math.pi),
                                        (45, math.pi / 4), (-90, -math.pi)])
def test_sumo_angle_to_yaw(angle, yaw):
    assert sumo_angle_to_yaw(angle) == pytest.approx(yaw, abs=1e-12)


def test_front_bumper_to_centre_hand_computed():
    assert sumo_to_center(10.0, 0.0, 90.0, 4.0) == pytest.approx((8.0, 0.0, 0.0))          # heading east
    assert sumo_to_center(0.0, 10.0, 0.0, 5.0) == pytest.approx((0.0, 7.5, math.pi / 2))   # heading north
    x, y, yaw = sumo_to_center(0.0, 0.0, 225.0, 2 * math.sqrt(2))                          # heading south-west
    assert (x, y) == pytest.approx((1.0, 1.0)) and yaw == pytest.approx(-3 * math.pi / 4)


def test_light_state_from_tls():
    G, Y, R, U = LightState.GREEN, LightState.YELLOW, LightState.RED, LightState.UNKNOWN
    assert light_state_from_tls("GGgr", [0, 1, 2]) == G
    assert light_state_from_tls("yyyy", [1, 2]) == Y
    assert light_state_from_tls("rRus", [0, 1, 2, 3]) == R
    assert light_state_from_tls("oO", [0, 1]) == U
    # protected left green, through red: the through movement decides
    assert light_state_from_tls("rrrG", [0, 1, 2, 3], through=[1, 2]) == R
    assert light_state_from_tls("rGGr", [0, 1, 2, 3], through=[1, 2]) == G
    # tie without through links -> the more restrictive state
    assert light_state_from_tls("Gr", [0, 1]) == R
    assert light_state_from_tls("Gy", [0, 1]) == Y
    assert light_state_from_tls("G", []) == U
    assert light_state_from_tls("G", [5]) == U  # index outside the state string


def test_occlusion_and_ego_are_seeded():
    spec = ScenarioSpec("ci_tiny", "high", 3, duration=40.0, occlusion=OcclusionSpec(0.3, 10.0))
    eps = occlusion_episodes(spec, [4, 1, 3, 2, 5, 6, 7], 1000)
    assert len(eps) == 4 and [s for s, _ in eps] == [1000 + k * 10 ** 10 for k in range(4)]
    assert all(len(ids) == 2 for _, ids in eps)  # round(0.3 * 7)
    assert eps == occlusion_episodes(spec, [1, 2, 3, 4, 5, 6, 7], 1000)
    assert occlusion_episodes(ScenarioSpec("ci_tiny", "high", 3, occlusion=OcclusionSpec(0.01, 0)), [1, 2], 0)[0][1] \
        .__len__() == 1  # at least one hidden light when fraction > 0
    assert occlusion_episodes(ScenarioSpec("ci_tiny", "high", 3, occlusion=OcclusionSpec(0.0, 0)), [1, 2], 0) == [(0, [])]
    life = {"1": 40.0, "2": 5.0, "3": 25.0, "4": 39.0}
    ego = choose_ego(spec, life)
    assert ego in {"1", "3", "4"} and ego == choose_ego(spec, dict(reversed(list(life.items()))))
    assert choose_ego(spec, {"1": 2.0, "2": 3.0}) == "2"  # nobody long enough -> longest


# ------------------------------------------------------------------------------ registry

def test_registry_split_by_network_and_mixed_types(tmp_path):
    tr, va, te = (networks_for_split(s) for s in ("train", "val", "test"))
    assert (len(tr), len(va), len(te)) == (12, 2, 3)
    names = [s.name for s in tr + va + te]
    assert len(set(names)) == len(names) and len({s.seed for s in tr + va + te}) == len(names)
    assert {s.generator for s in tr} == {"grid", "spider", "rand"}
    assert CI_NETWORK.name in NETWORKS and DEMO_NETWORK.name in NETWORKS


def test_freeway_networks_are_wide_and_leave_the_urban_draws_alone(tmp_path):
    import xml.etree.ElementTree as ET

    from tgn_ros.jobs.simulate import preset_scenarios
    from tgn_ros.sumo.networks import FREEWAY_SPECS, ROAD_CLASSES, build_network

    assert ROAD_CLASSES[-1][0] == "freeway" and ROAD_CLASSES[-1][1] == 0.0
    for spec in FREEWAY_SPECS:
        root = ET.parse(build_network(spec, str(tmp_path))).getroot()
        lanes = [len(e.findall("lane")) for e in root.findall("edge") if e.get("function") != "internal"]
        assert sum(n >= 5 for n in lanes) >= 0.5 * len(lanes), (spec.name, lanes)
        assert spec.split == "train" and "traffic_light" not in junction_types(build_network(spec, str(tmp_path))).values()
    # an urban network never draws the zero-weight classes
    root = ET.parse(build_network(NETWORKS["grid3_a"], str(tmp_path))).getroot()
    assert max(len(e.findall("lane")) for e in root.findall("edge") if e.get("function") != "internal") <= 3
    names = [s.network for s in preset_scenarios("freeway")]
    assert sorted(set(names)) == sorted(s.name for s in FREEWAY_SPECS) and len(names) == 8


def test_demo_network_has_signal_and_stop(tmp_path):
    from tgn_ros.sumo.networks import build_network

    p = build_network(DEMO_NETWORK, str(tmp_path))
    types = Counter(junction_types(p).values())
    assert types["traffic_light"] == 1 and types["allway_stop"] == 1
    assert build_network(DEMO_NETWORK, str(tmp_path)) == p  # cached


# ------------------------------------------------------------------------------ ci preset bag

@pytest.fixture(scope="module")
def ci_runs(tmp_path_factory):
    from tgn_ros.jobs.simulate import simulate

    a, b = tmp_path_factory.mktemp("sim_a"), tmp_path_factory.mktemp("sim_b")
    ma = simulate("ci", str(a), seed=0, progress=False)
    mb = simulate("ci", str(b), seed=0, progress=False)
    return a, ma, b, mb


def _messages(bag):
    from rosbags.highlevel import AnyReader

    out = []
    with AnyReader([Path(bag)]) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        for c, t, raw in r.messages():
            msg = r.deserialize(raw, c.msgtype)
            # canonical CDR re-encoding: rclpy's serializer leaves alignment padding uninitialised,
            # so the stored bytes differ run to run while the content is identical
            out.append((c.topic, t, bytes(r.typestore.serialize_cdr(msg, c.msgtype)), msg))
    return types, out


def test_ci_bag_topics_stamps_and_lights(ci_runs):
    a, man, _, _ = ci_runs
    assert man["failures"] == [] and man["totals"]["complete"] == 1
    e = man["scenarios"][0]
    bag = a / e["bag"]
    types, msgs = _messages(bag)
    assert types["/tgn_node/input/objects"] == "visualization_msgs/msg/MarkerArray"
    assert types["/tgn_node/input/traffic_lights"] == "visualization_msgs/msg/MarkerArray"
    assert types["/ground_truth/traffic_lights"] == "visualization_msgs/msg/MarkerArray"
    info = json.loads((a / e["info"]).read_text())
    assert types["/scenario/info"] == "std_msgs/msg/String" and info["files"]["info_topic"]
    per_topic = {}
    for topic, t, _, msg in msgs:
        per_topic.setdefault(topic, []).append((t, msg))
    (t_info, info_msg), = per_topic["/scenario/info"]
    in_bag = json.loads(info_msg.data)
    assert in_bag == {k: v for k, v in info.items() if k != "files"}  # side file = topic + sizes
    assert t_info == per_topic["/tgn_node/input/objects"][0][0] and msgs[0][0] == "/scenario/info"
    for topic in ("/tgn_node/input/objects", "/tgn_node/input/traffic_lights", "/ground_truth/traffic_lights"):
        ts = [t for t, _ in per_topic[topic]]
        assert len(ts) == 200 and all(b > a_ for a_, b in zip(ts, ts[1:]))  # 20 s at 10 Hz, increasing
        assert all(abs(b - a_ - 100_000_000) < 1000 for a_, b in zip(ts, ts[1:]))
        for t, msg in per_topic[topic]:  # log time == header stamp
            for mk in msg.markers:
                assert mk.header.stamp.sec * 10 ** 9 + mk.header.stamp.nanosec == t
    inp = [Counter(mk.text for mk in m.markers) for _, m in per_topic["/tgn_node/input/traffic_lights"]]
    gt = [Counter(mk.text for mk in m.markers) for _, m in per_topic["/ground_truth/traffic_lights"]]
    assert all(c["UNKNOWN"] == 2 for c in inp)            # half of the 4 lights hidden
    assert all(c["UNKNOWN"] == 0 and sum(c.values()) == 4 for c in gt)
    assert {"RED", "GREEN"} <= set().union(*gt)
    # objects: integer ids from the info mapping, classes, the ego among them
    ids = {int(v) for v in info["vehicle_ids"].values()}
    seen = {mk.id for _, m in per_topic["/tgn_node/input/objects"] for mk in m.markers if mk.action == 0}
    assert seen == ids and int(info["ego_track_id"]) in ids
    assert {mk.ns for _, m in per_topic["/tgn_node/input/objects"] for mk in m.markers if mk.action == 0} <= {"car", "truck", "bus"}
    assert info["network"] == "ci_tiny" and info["split"] == "test" and info["map_file"] == Path(e["map"]).name
    m = load_map(str(a / e["map"]))
    assert sorted(int(k) for k in info["lights"]) == m.light_ids()
    assert e["bag_bytes"] == os.path.getsize(bag) and e["vehicles"] >= 3


def test_ci_bag_reads_through_the_dataset_reader(ci_runs):
    """The bag decodes with msg_adapters.scenario.read_scenario (what build-dataset uses)."""
    from msg_adapters.scenario import read_scenario

    a, man, _, _ = ci_runs
    e = man["scenarios"][0]
    rec = read_scenario(str(a / e["bag"]))
    assert rec.info["ego_track_id"] == e["ego_track_id"] and rec.info["split"] == "test"
    assert len(rec.tracks) == e["vehicles"] and not rec.decode_drops
    assert len(rec.true_lights) == 200 and len(rec.map_data.light_ids()) == 4


def test_ci_vehicles_stay_on_lanes(ci_runs):
    """Recorded centres lie on a vehicle lane (within half a lane width + slack of a centreline)."""
    a, man, _, _ = ci_runs
    e = man["scenarios"][0]
    m = load_map(str(a / e["map"]))
    pts = np.concatenate([l.centerline for l in m.lanes if l.allows_vehicles])
    # densify centrelines to 0.5 m
    dense = []
    for l in m.lanes:
        c = l.centerline
        for p, q in zip(c[:-1], c[1:]):
            n = max(2, int(np.linalg.norm(q - p) / 0.5) + 1)
            dense.append(p + np.linspace(0, 1, n)[:, None] * (q - p))
    dense = np.concatenate(dense)
    _, msgs = _messages(a / e["bag"])
    xy = np.array([[mk.pose.position.x, mk.pose.position.y] for topic, _, _, msg in msgs
                   if topic == "/tgn_node/input/objects" for mk in msg.markers if mk.action == 0])
    d = np.min(np.linalg.norm(xy[:, None, :] - dense[None, :, :], axis=2), axis=1)
    assert len(xy) > 100 and np.percentile(d, 99) < 1.0 and d.max() < 2.5
    assert len(pts) > 0


def test_ci_stopped_vehicles_front_at_stop_line(ci_runs):
    """Marker pose is the CENTRE: a vehicle stopped at a stop line has its front bumper
    (centre + length/2 along the yaw) just before the line, not length/2 past it."""
    a, man, _, _ = ci_runs
    e = man["scenarios"][0]
    m = load_map(str(a / e["map"]))
    _, msgs = _messages(a / e["bag"])
    prev, fronts = {}, []
    for topic, _, _, msg in msgs:
        if topic != "/tgn_node/input/objects":
            continue
        cur = {}
        for mk in msg.markers:
            if mk.action != 0:
                continue
            x, y, L = mk.pose.position.x, mk.pose.position.y, mk.scale.x
            q = mk.pose.orientation
            yaw = 2 * math.atan2(q.z, q.w)
            cur[mk.id] = (x, y)
            if mk.id in prev and math.hypot(x - prev[mk.id][0], y - prev[mk.id][1]) < 1e-3:  # stopped
                fx, fy = x + 0.5 * L * math.cos(yaw), y + 0.5 * L * math.sin(yaw)
                for el in m.elements:
                    h = el.heading
                    dx, dy = fx - el.position[0], fy - el.position[1]
                    along, lat = dx * math.cos(h) + dy * math.sin(h), -dx * math.sin(h) + dy * math.cos(h)
                    if abs(lat) < 3.5 and -3 < along < 3 and abs((yaw - h + math.pi) % (2 * math.pi) - math.pi) < 0.3:
                        fronts.append(along)
        prev = cur
    assert len(fronts) > 10
    assert max(fronts) < 0.3 and np.median(fronts) > -2.0


def test_ci_is_deterministic_and_resumable(ci_runs):
    a, ma, b, mb = ci_runs
    ea, eb = ma["scenarios"][0], mb["scenarios"][0]
    _, msgs_a = _messages(a / ea["bag"])
    _, msgs_b = _messages(b / eb["bag"])
    assert [(t, topic, raw) for topic, t, raw, _ in msgs_a] == [(t, topic, raw) for topic, t, raw, _ in msgs_b]
    assert (a / ea["map"]).read_bytes() != b"" and load_map(str(a / ea["map"])).to_dict() == load_map(str(b / eb["map"])).to_dict()
    # resumable: a second run skips the complete scenario (bag untouched)
    from tgn_ros.jobs.simulate import simulate

    mtime = os.path.getmtime(a / ea["bag"])
    again = simulate("ci", str(a), seed=0, progress=False)
    assert os.path.getmtime(a / ea["bag"]) == mtime and again["totals"]["complete"] == 1
    # a different seed gives different traffic
    other = simulate("ci", str(b / "seed5"), seed=5, progress=False)
    _, msgs_c = _messages(b / "seed5" / other["scenarios"][0]["bag"])
    objs = lambda ms: [raw for topic, _, raw, _ in ms if topic == "/tgn_node/input/objects"]  # noqa: E731
    assert objs(msgs_c) != objs(msgs_a)


def test_simulate_cli_rejects_bad_occlusion(tmp_path, capsys):
    from tgn_ros.jobs.simulate import main

    with pytest.raises(SystemExit) as exc:
        main(["--preset", "ci", "--out", str(tmp_path), "--occlusion", "1.5"])
    assert exc.value.code == 2 and "occlusion fraction" in capsys.readouterr().err
    with pytest.raises(ValueError, match="unknown preset"):
        from tgn_ros.jobs.simulate import preset_scenarios
        preset_scenarios("huge")


# ------------------------------------------------------------------------------ halts

def _stops(routes):
    import xml.etree.ElementTree as ET

    root = ET.parse(routes).getroot()
    return {v.get("id"): (v.find("route").get("edges").split(), dict(v.find("stop").attrib))
            for v in root.iter("vehicle") if v.find("stop") is not None}, sum(1 for _ in root.iter("vehicle"))


def test_halts_are_seeded_and_placed_inside_interior_lanes(tmp_path):
    from tgn_ros.sumo.demand import (HALT_DURATION, HALT_JUNCTION_CLEARANCE, HALT_MIN_LANE, build_demand,
                                     lane_lengths)
    from tgn_ros.sumo.networks import build_network

    net = build_network(CI_NETWORK, str(tmp_path / "net"))
    lengths = lane_lengths(net)
    a = build_demand(net, "high", 3, 60.0, str(tmp_path / "a"), halt_share=1.0)
    b = build_demand(net, "high", 3, 60.0, str(tmp_path / "b"), halt_share=1.0)
    none = build_demand(net, "high", 3, 60.0, str(tmp_path / "c"), halt_share=0.0)
    stops_a, n_a = _stops(a["routes"])
    assert stops_a == _stops(b["routes"])[0]  # same seed, same halts
    assert _stops(none["routes"])[0] == {}
    assert len(stops_a) >= n_a // 2 > 0
    for edges, stop in stops_a.values():
        edge, lane = stop["lane"].rsplit("_", 1)
        assert lane == "0" and edge in edges[1:-1]
        assert lengths[edge] >= HALT_MIN_LANE
        assert HALT_JUNCTION_CLEARANCE <= float(stop["endPos"]) <= lengths[edge] - HALT_JUNCTION_CLEARANCE
        assert HALT_DURATION[0] <= float(stop["duration"]) <= HALT_DURATION[1]
    with pytest.raises(ValueError, match="halt share"):
        build_demand(net, "high", 3, 60.0, str(tmp_path / "d"), halt_share=1.5)


def _standing_away_from_elements(tmp_path, share):
    """Vehicles of a recorded ci_tiny scenario that stand still for 10 s or more farther than
    10 m from every traffic element."""
    from msg_adapters.scenario import read_scenario
    from tgn_ros.sumo.record import record_scenario

    spec = ScenarioSpec("ci_tiny", "high", 1, duration=30.0, warmup=10.0, occlusion=OcclusionSpec(0.0, 0.0),
                        ego_min_lifetime=5.0, halt_share=share, name=f"ci_halts_{share:g}")
    bag = tmp_path / f"{spec.name}.mcap"
    info = record_scenario(spec, str(bag), str(tmp_path / "cache"))
    assert info["halt_share"] == share
    rec = read_scenario(str(bag))
    elements = np.array([e.position for e in rec.map_data.elements])
    standing = 0
    for _, xy in rec.tracks.values():
        still = np.flatnonzero(np.hypot(*np.diff(xy, axis=0).T) < 0.01)
        if len(still) < 100:  # 10 s at 10 Hz
            continue
        far = np.min(np.hypot(*(xy[still][:, None] - elements[None]).transpose(2, 0, 1)), axis=1) > 10.0
        standing += int(far.sum() >= 100)
    return standing


def test_halting_vehicles_stand_still_away_from_elements(tmp_path):
    assert _standing_away_from_elements(tmp_path, 1.0) > _standing_away_from_elements(tmp_path, 0.0)
