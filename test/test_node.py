"""TgnNode in-process: a driver node feeds objects and lights over DDS on sim time (/clock) and
checks every output of the cycles (own rclpy Context, own ROS domain, SingleThreadedExecutor)."""
import math
import os

import numpy as np
import pytest

from node_helpers import (HIDDEN_LIGHT, INPUT_LIGHTS, SCENE, T0, Harness, diag_values, header_of,
                          lights_msg, make_map, make_model, objects_msg, scene_observations, stamp_ns,
                          domain_for_test)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("node")
    return make_model(d), make_map(d)


@pytest.fixture(scope="module")
def run(files):
    """2.5 s of the scene at 10 Hz; cycles at T0 .. T0 + 2.5 every 0.5 s."""
    model, map_path = files
    h = Harness({"model_path": model, "map_path": map_path, "rate_hz": 2.0}, domain_for_test(1))
    try:
        cycles = h.drive(T0, T0 + 2.5, 0.1, objects_fn=objects_msg, lights_fn=lights_msg)
        yield h, cycles
    finally:
        h.close()


def test_every_cycle_publishes_all_outputs_with_one_stamp_and_the_fixed_frame(run):
    h, cycles = run
    assert sorted(cycles) == [T0 + 0.5 * k for k in range(6)]
    for t, out in cycles.items():
        stamps = {stamp_ns(m) for m in out.values()}
        assert stamps == {int(round(t * 1e9))}
        assert {header_of(m).frame_id for m in out.values()} == {"map"}
        assert {mk.header.frame_id for mk in out["markers"].markers} == {"map"}


def test_trajectories_cover_every_actor_with_12_steps(run):
    h, cycles = run
    traj = cycles[T0 + 2.5]["trajectories"]
    assert sorted(traj.joint_names) == sorted(str(s[0]) for s in SCENE)
    assert len(traj.points) == 12
    for k, pt in enumerate(traj.points):
        assert len(pt.transforms) == len(SCENE) and len(pt.velocities) == len(SCENE)
        assert pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9 == pytest.approx(0.5 * (k + 1))
        for tf in pt.transforms:
            assert math.isfinite(tf.translation.x) and math.isfinite(tf.translation.y)


def test_interactions_one_status_per_edge_with_probabilities(run):
    h, cycles = run
    out = cycles[T0 + 2.5]
    inter = out["interactions"]
    ids = [str(s[0]) for s in SCENE]
    names = [st.name for st in inter.status]
    # every ordered actor pair is an edge (plus element <-> actor edges)
    for i in ids:
        for j in ids:
            if i != j:
                assert f"{i}->{j}" in names
    assert len(names) == len(set(names)) == int(diag_values(out["diagnostics"])["edges"])
    for st in inter.status:
        vals = {kv.key: float(kv.value) for kv in st.values}
        assert set(vals) == {"IGNORING", "GOING", "YIELDING"}
        assert sum(vals.values()) == pytest.approx(1.0, abs=1e-3)
        assert st.message == max(vals, key=vals.get)


def test_hidden_light_is_reported_as_inferred(run):
    h, cycles = run
    lights = {st.name: st for st in cycles[T0 + 2.5]["traffic_lights"].status}
    hidden = lights[f"light:{HIDDEN_LIGHT}"]
    vals = {kv.key: kv.value for kv in hidden.values}
    assert vals["inferred"] == "true" and vals["input"] == "UNKNOWN"
    probs = {k: float(vals[k]) for k in ("RED", "YELLOW", "GREEN")}
    assert hidden.message == max(probs, key=probs.get)
    for lid, state in INPUT_LIGHTS.items():
        if f"light:{lid}" in lights:  # lights near an actor are in the graph
            st = lights[f"light:{lid}"]
            v = {kv.key: kv.value for kv in st.values}
            assert v["inferred"] == "false" and v["input"] == state and st.message == state
    assert int(diag_values(cycles[T0 + 2.5]["diagnostics"])["lights_inferred"]) >= 1


def test_markers_start_with_deleteall_and_draw_each_actor(run):
    from msg_adapters.node_types import Marker

    h, cycles = run
    for out in cycles.values():
        markers = out["markers"].markers
        assert markers[0].action == Marker.DELETEALL
        assert all(m.action == Marker.ADD for m in markers[1:])
    paths = [m for m in cycles[T0 + 2.5]["markers"].markers if m.type == Marker.LINE_STRIP]
    assert sorted(m.text for m in paths) == sorted(str(s[0]) for s in SCENE)
    # each path starts at the actor's current position
    now = {o.track_id: (o.x, o.y) for o in scene_observations(T0 + 2.5)}
    for m in paths:
        assert (m.points[0].x, m.points[0].y) == pytest.approx(now[m.text], abs=0.05)


def test_diagnostics_report_stages_counts_and_inputs(run):
    h, cycles = run
    diag = cycles[T0 + 2.5]["diagnostics"]
    st = diag.status[0]
    assert st.name == "tgn_node: prediction"
    assert isinstance(st.level, bytes) and len(st.level) == 1
    v = diag_values(diag)
    for key in ("time.history", "time.graph", "time.inference", "time.postprocess", "time.total"):
        assert float(v[key]) >= 0.0
    assert int(v["actors"]) == len(SCENE)
    assert int(v["elements"]) >= 1
    assert int(v["cycle_errors"]) == 0
    # 26 messages each; the cycle at the last step may run before or after that step's inputs
    assert int(v["objects.messages"]) in (25, 26) and int(v["lights.messages"]) in (25, 26)
    # from the second cycle on every vehicle is an actor (the first may run before any input)
    for t in sorted(cycles)[1:]:
        assert int(diag_values(cycles[t]["diagnostics"])["actors"]) == len(SCENE)


def test_parameters_declared_with_descriptions_and_shipped_defaults(run):
    import yaml

    from tgn_ros.ros import PARAMS
    from tgn_ros.ros.node_params import MODEL_PARAMS

    h, _ = run
    with open(os.path.join(os.path.dirname(__file__), "..", "params", "tgn_node.yaml")) as f:
        text = f.read()
    shipped = yaml.safe_load(text)["/**"]["ros__parameters"]
    # the parameters that default to the model's metadata are in the file commented out
    assert set(shipped) == {p.name for p in PARAMS} - set(MODEL_PARAMS)
    commented = yaml.safe_load("\n".join(line.strip()[2:] for line in text.splitlines()
                                         if line.strip().startswith("# ") and line.strip()[2:].split(":")[0]
                                         in MODEL_PARAMS))
    assert set(commented) == set(MODEL_PARAMS)
    for p in PARAMS:
        assert {**shipped, **commented}[p.name] == p.default, p.name
        d = h.node.describe_parameter(p.name)
        assert d.description and d.type != 0, p.name
    assert h.node.get_parameter("fixed_frame").value == "map"


def test_trained_model_predicts_a_straight_driving_vehicle_ahead(tmp_path, shipped_model):
    """Needs the trained shipped model: a random-init model has no notion of "ahead"."""
    from tgn_ros.geometry import map_to_node_points

    # one vehicle eastbound on the straight west arm, far from the junction, 10 m/s
    scene = ((1, "builtin_r2_0", 60.0, 10.0),)
    h = Harness({"model_path": shipped_model, "map_path": make_map(tmp_path)}, domain_for_test(2))
    try:
        cycles = h.drive(T0, T0 + 2.0, 0.1, objects_fn=lambda t: objects_msg(t, scene))
    finally:
        h.close()
    traj = cycles[T0 + 2.0]["trajectories"]
    now = scene_observations(T0 + 2.0, scene)[0]
    pts = np.array([[[p.transforms[0].translation.x, p.transforms[0].translation.y] for p in traj.points]])
    local = map_to_node_points(pts, np.array([[now.x, now.y]]), np.array([now.yaw]))[0]
    # node frame: y ahead, x to the right; 6 s at ~10 m/s -> tens of metres ahead, little lateral
    assert local[-1, 1] > 20.0
    assert abs(local[-1, 0]) < 3.0
    assert np.all(np.diff(local[:, 1]) > 0)


def test_serialized_outputs_equal_the_message_objects(files):
    """serialize_outputs on (CDR bytes, the default) and off (rclpy objects): the same content."""
    from rclpy.serialization import deserialize_message, serialize_message

    from tgn_ros.ros import SimTimeSession

    model, map_path = files
    got = {}
    for flag in (True, False):
        with SimTimeSession({"model_path": model, "map_path": map_path, "serialize_outputs": flag},
                            domain_id=domain_for_test(3)) as s:
            for k in range(21):
                t = T0 + 0.1 * k
                s.set_clock(int(round(t * 1e9)))
                s.feed("/tgn_node/input/objects", objects_msg(t))
                s.feed("/tgn_node/input/traffic_lights", lights_msg(t))
            r = s.cycle()
            assert r.predictions is not None and len(r.predictions.edge_src) > 0
            got[flag] = {topic: m for topic, m in r.messages.items() if topic != "/diagnostics"}
    assert set(got[True]) == set(got[False]) and len(got[True]) == 5
    for topic, data in got[True].items():
        assert isinstance(data, bytes), topic
        ref = got[False][topic]
        assert not isinstance(ref, bytes)
        # float32 fields (marker colours) compare after the same CDR round trip
        assert deserialize_message(data, type(ref)) == deserialize_message(serialize_message(ref), type(ref)), topic


def test_fed_cdr_bytes_take_the_raw_subscription_path(files):
    """SimTimeSession.feed with CDR bytes (what tgn replay hands over for MarkerArray inputs) goes
    through the subscription's own raw callback, as DDS delivers them to the live node: the same
    predictions as message objects, and an oversized message is rejected whole by its size check."""
    from rclpy.serialization import serialize_message

    from msg_adapters.objects import encode_marker_objects
    from tgn_ros.ros import SimTimeSession
    from tgn_ros.types import ObjectObservation

    model, map_path = files
    preds = {}
    for as_bytes in (False, True):
        with SimTimeSession({"model_path": model, "map_path": map_path, "max_objects_per_message": 50},
                            domain_id=domain_for_test(4)) as s:
            assert s.raw_topics == ["/tgn_node/input/objects", "/tgn_node/input/traffic_lights"]
            for k in range(21):
                t = T0 + 0.1 * k
                s.set_clock(int(round(t * 1e9)))
                objects, lights = objects_msg(t), lights_msg(t)
                if as_bytes:
                    objects, lights = serialize_message(objects), serialize_message(lights)
                s.feed("/tgn_node/input/objects", objects)
                s.feed("/tgn_node/input/traffic_lights", lights)
            crowd = [ObjectObservation(str(500 + k), "car", t, 10.0 + k, 10.0, 0.0) for k in range(60)]
            big = encode_marker_objects(crowd, t, "map")
            s.feed("/tgn_node/input/objects", serialize_message(big) if as_bytes else big)
            r = s.cycle()
            assert s.node.counters()["objects.message_too_large"] == 1
            preds[as_bytes] = r.predictions
    assert preds[True].actor_ids == preds[False].actor_ids and len(preds[True].actor_ids) == len(SCENE)
    assert np.array_equal(preds[True].positions, preds[False].positions)
