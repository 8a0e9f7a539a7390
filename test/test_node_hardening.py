"""tgn_node under implausible and oversized input (in-process over DDS on sim time): bounds
violations dropped and counted by reason, no non-finite number in any output, oversized messages
rejected whole while the valid actors stay, stamp skew and empty outputs reported as WARN.
Plus the core pieces (``InputBounds``, ``drop_non_finite``, ``marker_array_length``)."""
import math

import numpy as np
import pytest

from node_helpers import (ROOT, SCENE, T0, Harness, diag_values, domain_for_test, lights_msg, make_map,
                          make_model, objects_msg, started_feed, stop_node_process)
from tgn_ros.config import HistorySpec
from tgn_ros.tracking.history import HistoryBuffer
from tgn_ros.tracking.input_checks import InputBounds
from tgn_ros.types import ObjectObservation

PERIOD = 0.5
WARN, OK = b"\x01", b"\x00"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("hardening")
    return make_model(d), make_map(d)


@pytest.fixture(scope="module")
def feed(files):
    model, map_path = files
    h = Harness({"model_path": model, "map_path": map_path, "position_margin": 100.0,
                 "max_objects_per_message": 2000}, domain_for_test(21))
    try:
        yield started_feed(h)
    finally:
        h.close()


def _n(v, key):
    return int(v.get(key, 0))


def _all_finite(out) -> bool:
    """Every number of every output of one cycle is finite (the diagnostics' values too)."""
    nums = []
    for p in out["trajectories"].points:
        for tr in p.transforms:
            nums += [tr.translation.x, tr.translation.y, tr.translation.z, tr.rotation.x, tr.rotation.y,
                     tr.rotation.z, tr.rotation.w]
        for vel in p.velocities:
            nums += [vel.linear.x, vel.linear.y, vel.angular.z]
    for m in out["markers"].markers:
        nums += [m.pose.position.x, m.pose.position.y, m.pose.orientation.w, m.scale.x, m.scale.y]
        nums += [c for pt in m.points for c in (pt.x, pt.y, pt.z)]
    for o in out["objects"].objects:
        k = o.kinematics
        pose, twist = k.initial_pose_with_covariance.pose, k.initial_twist_with_covariance.twist
        nums += [pose.position.x, pose.position.y, pose.orientation.z, pose.orientation.w, twist.linear.x,
                 twist.linear.y, o.shape.dimensions.x, o.shape.dimensions.y, o.existence_probability]
        nums += [c for path in k.predicted_paths for q in path.path
                 for c in (q.position.x, q.position.y, q.orientation.z, q.orientation.w)]
    for key in ("interactions", "traffic_lights", "diagnostics"):
        for st in out[key].status:
            for kv in st.values:
                try:
                    nums.append(float(kv.value))
                except ValueError:
                    pass  # names and states
    return bool(nums) and all(math.isfinite(x) for x in nums)


def _healthy(out, v):
    """No cycle error, exactly the scene's vehicles in the trajectories and PredictedObjects,
    every number finite."""
    from msg_adapters.autoware import track_uuid, uuid_hex

    assert _n(v, "cycle_errors") == 0
    assert sorted(out["trajectories"].joint_names) == sorted(str(s[0]) for s in SCENE)
    assert sorted(uuid_hex(o.object_id) for o in out["objects"].objects) == sorted(
        track_uuid(str(s[0])).hex() for s in SCENE)
    assert _all_finite(out)


def test_huge_and_far_positions_are_dropped_and_never_reach_an_output(feed):
    from msg_adapters.objects import encode_marker_objects
    from tgn_ros.types import ObjectObservation

    node = feed.h.node
    xmax = node.map.bounds()[2]

    def bad(t):
        m = objects_msg(t)
        extra = [ObjectObservation(str(900 + k), "car", t, x, 0.0, 0.0) for k, x in
                 enumerate((1e300, 1e12, -1e12, xmax + 150.0))]
        m.markers.extend(encode_marker_objects(extra, t, "map").markers)
        return m

    _, v0 = feed.cycle()
    for _ in range(3):
        feed.step(bad, lights_msg)
    out, v = feed.cycle()
    assert _n(v, "objects.implausible_position") - _n(v0, "objects.implausible_position") == 12
    _healthy(out, v)
    assert out["diagnostics"].status[0].level == OK


def test_huge_sizes_are_dropped_and_counted(feed):
    def bad(t):
        m = objects_msg(t)
        m.markers[0].scale.x = 1e9
        return m

    _, v0 = feed.cycle()
    feed.step(bad, lights_msg)
    feed.scene(1)
    out, v = feed.cycle()
    assert _n(v, "objects.implausible_size") - _n(v0, "objects.implausible_size") == 1
    _healthy(out, v)


def test_non_finite_predictions_are_dropped_counted_and_warned(feed):
    node = feed.h.node
    real = node.predictor.infer

    def poisoned(batch, stamp, timings=None):
        pred = real(batch, stamp, timings)
        pred.positions[0, 3, 0] = np.inf
        pred.velocities[1, 0, 1] = np.nan
        return pred

    _, v0 = feed.cycle()
    node.predictor.infer = poisoned
    try:
        feed.scene(2)
        out, v = feed.cycle()
    finally:
        node.predictor.infer = real
    assert _n(v, "output.non_finite_actor") - _n(v0, "output.non_finite_actor") == 2
    # the two dropped actors keep a path: the map-based predictor's
    assert len(out["trajectories"].joint_names) == len(SCENE)
    assert _n(v, "paths.model.car") == len(SCENE) - 2 and _n(v, "paths.map_based.car") == 2
    assert _all_finite(out)
    st = out["diagnostics"].status[0]
    assert st.level == WARN and "non-finite outputs dropped" in st.message
    feed.scene(1)
    out, v = feed.cycle()
    _healthy(out, v)


def test_oversized_message_is_rejected_whole_and_the_valid_actors_stay(feed):
    from rclpy.serialization import serialize_message

    from msg_adapters.objects import encode_marker_objects
    from tgn_ros.types import ObjectObservation

    crowd = [ObjectObservation(str(10000 + k), "car", feed.t, -90.0 + 2.0 * (k % 100), -90.0 + 2.0 * (k // 100), 0.0)
             for k in range(10000)]
    big = serialize_message(encode_marker_objects(crowd, feed.t, "map"))  # published as CDR bytes
    _, v0 = feed.cycle()
    for _ in range(3):  # one oversized message in every cycle, between valid ones
        feed.step(objects_msg, lights_msg)
        feed.step(big)
        feed.step(objects_msg, lights_msg)
        out, v = feed.cycle()
        _healthy(out, v)
        assert out["diagnostics"].status[0].level == OK
    assert _n(v, "objects.message_too_large") - _n(v0, "objects.message_too_large") == 3
    assert _n(v, "objects.observations") - _n(v0, "objects.observations") == 6 * len(SCENE)


def test_only_oversized_messages_warn_that_no_actors_are_left(feed):
    from msg_adapters.objects import encode_marker_objects
    from tgn_ros.types import ObjectObservation

    def crowd(t):
        return encode_marker_objects([ObjectObservation(str(20000 + k), "car", t, 0.0, 0.0, 0.0)
                                      for k in range(2001)], t, "map")

    for _ in range(15):  # 1.5 s: the scene's tracks expire
        feed.step(crowd, lights_msg)
    out, v = feed.cycle()
    st = out["diagnostics"].status[0]
    assert _n(v, "actors") == 0 and st.level == WARN
    assert "no actors although" in st.message and "objects.message_too_large" in st.message
    feed.scene(3)
    out, v = feed.cycle()
    _healthy(out, v)


def test_lagging_sender_clock_warns_with_the_skew_and_the_vanished_actors(feed):
    _, v0 = feed.cycle()
    for _ in range(15):  # the sender's clock 2 s behind the node's
        feed.step(lambda t: objects_msg(t, stamp=round(t - 2.0, 6)), lights_msg)
    out, v = feed.cycle()
    st = out["diagnostics"].status[0]
    assert st.level == WARN
    assert "objects stamps lag the node clock by 2.0" in st.message
    assert float(v["objects.stamp_lag"]) == pytest.approx(2.0, abs=0.11)
    assert _n(v, "objects.stamp_skew") - _n(v0, "objects.stamp_skew") == 15
    assert _n(v, "actors") == 0
    assert "no actors although" in st.message and "objects.expired" in st.message
    assert _all_finite(out)
    feed.scene(3)
    out, v = feed.cycle()
    _healthy(out, v)
    assert out["diagnostics"].status[0].level == OK


def test_cycle_budget_set_at_run_time_caps_the_actors_and_is_undone(feed):
    from rclpy.parameter import Parameter

    from msg_adapters.objects import encode_marker_objects
    from tgn_ros.types import ObjectObservation

    def crowd(t):
        m = objects_msg(t)
        obs = [ObjectObservation(str(500 + k), "car", t, -60.0 + 6.0 * (k % 20), -60.0 + 6.0 * (k // 20), 0.0)
               for k in range(40)]
        m.markers.extend(encode_marker_objects(obs, t, "map").markers)
        return m

    node = feed.h.node
    assert node.set_parameters([Parameter("cycle_budget", value=1e-4)])[0].successful
    try:
        feed.step(crowd, lights_msg)
        out, v = feed.cycle()  # over budget: the next cycles keep at most 16 actors
        assert _n(v, "actors") == 40 + len(SCENE)
        for _ in range(2):
            feed.step(crowd, lights_msg)
        out, v = feed.cycle()
        st = out["diagnostics"].status[0]
        assert _n(v, "actors") == 16 == _n(v, "paths.model.car")
        # the vehicles left out of the graph keep a path: the map-based predictor's
        assert len(out["trajectories"].joint_names) == 40 + len(SCENE) == 16 + _n(v, "paths.map_based.car")
        assert st.level == WARN and "actor cap 16 of max_actors 512" in st.message
    finally:
        assert node.set_parameters([Parameter("cycle_budget", value=0.0)])[0].successful
    for _ in range(2):
        feed.step(crowd, lights_msg)
    out, v = feed.cycle()
    assert _n(v, "actors") == 40 + len(SCENE)
    feed.step(_delete_all)  # the crowd leaves
    feed.scene(3)
    out, v = feed.cycle()
    _healthy(out, v)


def _delete_all(t):
    from msg_adapters.node_types import Marker, MarkerArray
    from msg_adapters.stamps import to_time

    m = Marker(action=Marker.DELETEALL)
    m.header.stamp, m.header.frame_id = to_time(t), "map"
    return MarkerArray(markers=[m])


def test_bounds_unit_checks():
    b = InputBounds.around((0.0, 0.0, 100.0, 50.0), 10.0, max_size=30.0, max_speed=60.0)
    assert b.extent == (-10.0, -10.0, 110.0, 60.0)
    assert b.violation(105.0, -5.0, 4.5, 1.8) is None
    assert b.violation(111.0, 0.0, 4.5, 1.8) == "implausible_position"
    assert b.violation(0.0, 0.0, 31.0, 1.8) == "implausible_size"
    assert b.violation(0.0, 0.0, 4.5, 1.8, 50.0, 40.0) == "implausible_speed"
    assert b.violation(0.0, 0.0, 4.5, 1.8, 30.0, 40.0) is None
    assert InputBounds().violation(1e300, 0.0, 4.5, 1.8) == "implausible_position"
    buf = HistoryBuffer(HistorySpec(), bounds=b)
    assert buf.add(ObjectObservation("1", "car", 1.0, 5.0, 5.0, 0.0, vx=1.0, vy=0.0))
    assert not buf.add(ObjectObservation("2", "car", 1.0, 5.0, 5.0, 0.0, vx=100.0, vy=0.0))
    assert not buf.add(ObjectObservation("3", "car", 1.0, 500.0, 5.0, 0.0))
    assert buf.counters == {"implausible_speed": 1, "implausible_position": 1}


def test_drop_non_finite_removes_actors_their_edges_and_bad_lights():
    from tgn_ros.ros import drop_non_finite
    from tgn_ros.predictions import Predictions
    from tgn_ros.types import LightState

    pos = np.zeros((3, 12, 2))
    pos[1, 5, 0] = np.inf
    probs = np.full((3, 3), 1 / 3)
    probs[2, 0] = np.nan
    lp = np.full((2, 3), 1 / 3)
    lp[0, 1] = np.nan
    pred = Predictions(0.0, "map", 0.5, ["a", "b", "c"], pos, np.zeros((3, 12, 2)), ["a", "b", "c"],
                       ["b", "c", "a"], probs, [1, 2], lp, [LightState.RED, LightState.UNKNOWN])
    out, drops = drop_non_finite(pred)
    assert out.actor_ids == ["a", "c"] and out.positions.shape == (2, 12, 2)
    assert out.edge_src == [] and out.edge_probs.shape == (0, 3)  # a->b, b->c touch b; c->a is NaN
    assert out.light_ids == [2] and out.light_input == [LightState.UNKNOWN]
    assert drops == {"output.non_finite_actor": 1, "output.non_finite_edge": 3, "output.non_finite_light": 1}
    same, none = drop_non_finite(out)
    assert same is out and none == {}


def test_marker_array_length_reads_the_cdr_sequence_length():
    from rclpy.serialization import serialize_message

    from msg_adapters.objects import marker_array_length
    from msg_adapters.node_types import MarkerArray

    for n in (0, 1, 7):
        data = serialize_message(objects_msg(T0, scene=SCENE[:1] * n) if n else MarkerArray())
        assert marker_array_length(data) == n
    with pytest.raises(ValueError):
        marker_array_length(b"\x00\x01")


# ------------------------------------------------------------------------------ processes
def test_node_process_takes_best_effort_inputs_and_counts_an_incompatible_subscriber(files):
    """Default QoS across processes: BEST_EFFORT publishers reach the node; a TRANSIENT_LOCAL
    subscriber of the (volatile) outputs is counted and logged; an integer rate and an unknown
    parameter from the command line are accepted / warned about."""
    import os
    import subprocess
    import sys
    import time

    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    from msg_adapters.node_types import DiagnosticArray, MarkerArray, MultiDOFJointTrajectory
    model, map_path = files
    domain = domain_for_test(22)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "tgn_ros.ros", "--ros-args", "-p", f"model_path:={model}",
         "-p", f"map_path:={map_path}", "-p", "rate_hz:=4", "-p", "bogus_param:=1"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    node = Node("qos_feeder", context=ctx)
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    got = {"traj": [], "diag": [], "latched": []}
    node.create_subscription(MultiDOFJointTrajectory, "/tgn_node/output/trajectories", got["traj"].append, reliable)
    node.create_subscription(MultiDOFJointTrajectory, "/tgn_node/output/trajectories", got["latched"].append, latched)
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: got["diag"].append(m) if m.status and m.status[0].name == "tgn_node: prediction"
                             else None, reliable)
    objects_pub = node.create_publisher(MarkerArray, "/tgn_node/input/objects", best_effort)
    lights_pub = node.create_publisher(MarkerArray, "/tgn_node/input/traffic_lights", best_effort)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ids = sorted(str(s[0]) for s in SCENE)

    def counted():
        return any(int(diag_values(d).get("qos.output.incompatible_subscribers", 0)) >= 1 for d in got["diag"])

    try:
        deadline = time.monotonic() + 60.0
        t0 = None
        while time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()[1][-3000:]
            if objects_pub.get_subscription_count():
                now = time.time()
                t0 = now if t0 is None else t0
                objects_pub.publish(objects_msg(T0 + (now - t0), stamp=now))
                lights_pub.publish(lights_msg(now))
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.02)
            if any(sorted(t.joint_names) == ids for t in got["traj"]) and counted():
                break
        assert any(sorted(t.joint_names) == ids for t in got["traj"]), "best-effort inputs did not reach the node"
        assert counted(), "the TRANSIENT_LOCAL subscriber was not counted"
        assert not got["latched"]
        assert float(diag_values(got["diag"][-1])["period"]) == pytest.approx(0.25)
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        err = stop_node_process(proc)
    assert proc.returncode == 0, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    assert "unknown parameters ignored: bogus_param" in err
    assert "(DURABILITY)" in err and "output_durability: transient_local" in err


def test_missing_params_file_is_fatal_without_a_traceback(tmp_path):
    import os
    import subprocess
    import sys

    missing = str(tmp_path / "no_such_params.yaml")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_for_test(23)))
    proc = subprocess.run([sys.executable, "-m", "tgn_ros.ros", "--ros-args", "--params-file", missing],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert "FATAL" in proc.stderr and missing in proc.stderr
    assert "Traceback" not in proc.stderr


def test_oversized_lights_message_is_rejected_whole(feed):
    from msg_adapters.lights import encode_marker_lights
    from tgn_ros.types import LightState

    node = feed.h.node
    assert node.max_objects_per_message == 2000 and len(node.light_ids) < 1000
    _, v0 = feed.cycle()
    feed.step(objects_msg, lambda t: encode_marker_lights({k: LightState.RED for k in range(2001)}, t, "map"))
    feed.scene(1)
    out, v = feed.cycle()
    assert _n(v, "lights.message_too_large") - _n(v0, "lights.message_too_large") == 1
    assert _n(v, "lights.decode.unknown_light_id") == _n(v0, "lights.decode.unknown_light_id")  # never decoded
    _healthy(out, v)


def test_an_implausible_lost_message_count_from_dds_is_not_a_count():
    from tgn_ros.ros.input_callbacks import MAX_LOST_PER_EVENT, lost_messages

    assert lost_messages(3) == 3 and lost_messages(MAX_LOST_PER_EVENT) == MAX_LOST_PER_EVENT
    # Fast DDS reports INT32_MAX beside a count of 1 when a fragmented BEST_EFFORT sample is lost
    for bad in (2 ** 31 - 1, 0, -5, None, "x"):
        assert lost_messages(bad) is None
