"""TgnNode with Autoware messages: TrackedObjects + TrafficLightGroupArray in over DDS, PredictedObjects
out (in process, sim time); tgn_node as its own process with params/tgn_node.autoware.yaml and
Autoware's topic names; an Autoware-format bag through ``tgn replay`` predicts the same paths as the
MarkerArray bag of the same scene."""
import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from node_helpers import (HIDDEN_LIGHT, INPUT_LIGHTS, ROOT, SCENE, T0, Harness, diag_values, domain_for_test,
                          lights_msg, make_map, make_model, objects_msg, ros_domain, scene_observations,
                          stop_node_process)

AUTOWARE = {"objects_type": "autoware", "lights_type": "autoware"}
AUTOWARE_TOPICS = {"objects": "/perception/object_recognition/tracking/objects",
                   "lights": "/perception/traffic_light_recognition/traffic_signals",
                   "predicted": "/perception/object_recognition/objects",
                   "ego": "/localization/kinematic_state"}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("autoware_node")
    return make_model(d), make_map(d)


def tracked_msg(t, stamp=None):
    from msg_adapters.autoware import encode_tracked_objects

    return encode_tracked_objects(scene_observations(t), t if stamp is None else stamp, "map")


def groups_msg(t, states=None, low_confidence=()):
    """The scene's light states as a TrafficLightGroupArray; ``low_confidence`` lights get 0.1."""
    from msg_adapters.autoware import encode_traffic_light_groups
    from tgn_ros.types import LightState

    states = INPUT_LIGHTS if states is None else states
    msg = encode_traffic_light_groups({k: LightState.parse(v) for k, v in states.items()}, t)
    for g in msg.traffic_light_groups:
        if g.traffic_light_group_id in low_confidence:
            g.elements[0].confidence = 0.1
    return msg


def path_xy(obj):
    """(P, 2) positions of the single predicted path of a PredictedObject."""
    (path,) = obj.kinematics.predicted_paths
    return np.array([[p.position.x, p.position.y] for p in path.path])


def test_tracked_objects_and_light_groups_in_predicted_objects_out(files):
    from msg_adapters.autoware import track_uuid, uuid_hex
    from msg_adapters.node_types import Marker

    model, map_path = files
    params = dict(AUTOWARE, model_path=model, map_path=map_path, light_min_confidence=0.5)
    h = Harness(params, domain_for_test(21))
    assert h.node.objects_sub.raw  # TrackedObjects arrive as CDR bytes (decode_tracked_objects_cdr)
    try:
        # light 1 is published GREEN but with confidence 0.1: it counts as UNKNOWN and is inferred
        cycles = h.drive(T0, T0 + 2.0, 0.1, objects_fn=tracked_msg,
                         lights_fn=lambda t: groups_msg(t, low_confidence=(1,)))
    finally:
        h.close()
    out = cycles[T0 + 2.0]
    pred = out["objects"]
    assert pred.header.frame_id == "map"
    hex_of = {track_uuid(str(s[0])).hex(): str(s[0]) for s in SCENE}
    got = {uuid_hex(o.object_id): o for o in pred.objects}
    assert set(got) == set(hex_of)
    # the trajectories and the RViz paths name the actors by the same hex ids
    traj = out["trajectories"]
    assert sorted(traj.joint_names) == sorted(hex_of)
    strips = {m.text: m for m in out["markers"].markers if m.type == Marker.LINE_STRIP}
    # the cycle at T0 + 2 runs before or after that step's inputs: the latest input is at T0 + 2 or T0 + 1.9
    latest = [{track_uuid(o.track_id).hex(): (o.x, o.y) for o in scene_observations(t)} for t in (T0 + 2.0, T0 + 1.9)]
    for a, tid in enumerate(traj.joint_names):
        obj = got[tid]
        assert [(c.label, c.probability) for c in obj.classification] == [(1, 1.0)]  # CAR
        assert (obj.shape.dimensions.x, obj.shape.dimensions.y) == pytest.approx((4.5, 1.8))
        ip = obj.kinematics.initial_pose_with_covariance.pose.position
        assert any((ip.x, ip.y) == pytest.approx(seen[tid]) for seen in latest)  # carried from the input
        (path,) = obj.kinematics.predicted_paths
        assert len(path.path) == 13 and (path.time_step.sec, path.time_step.nanosec) == (0, 500_000_000)
        xy = path_xy(obj)
        predicted = np.array([[pt.transforms[a].translation.x, pt.transforms[a].translation.y] for pt in traj.points])
        assert predicted.shape == (12, 2)
        np.testing.assert_allclose(xy[1:], predicted, atol=1e-9)
        strip = np.array([[p.x, p.y] for p in strips[tid].points])
        np.testing.assert_allclose(xy, strip, atol=1e-9)  # current position, then the 12 steps
    lights = {st.name: {kv.key: kv.value for kv in st.values} for st in out["traffic_lights"].status}
    assert lights[f"light:{HIDDEN_LIGHT}"]["inferred"] == "true"
    if "light:1" in lights:  # low confidence -> UNKNOWN in the input
        assert lights["light:1"]["input"] == "UNKNOWN" and lights["light:1"]["inferred"] == "true"
    for lid in (2, 3):
        if f"light:{lid}" in lights:
            assert lights[f"light:{lid}"]["input"] == INPUT_LIGHTS[lid]
    v = diag_values(out["diagnostics"])
    assert int(v["actors"]) == len(SCENE) and int(v["cycle_errors"]) == 0


def kinematic_state(t, stamp):
    """The ego's odometry as Autoware's localization publishes it (child frame base_link), 80 m
    behind vehicle 1's lane end, at scene time ``t``, stamped ``stamp``."""
    import dataclasses

    from msg_adapters.objects import encode_odometry

    (obs,) = scene_observations(t, scene=(("base_link", "builtin_r2_0", 80.0, 5.0),))
    return encode_odometry(dataclasses.replace(obs, stamp=stamp), "map")


def test_node_process_with_the_autoware_params_file_and_topic_names(files):
    """tgn_node as its own process with params/tgn_node.autoware.yaml and the README's remappings;
    the ego's odometry on Autoware's /localization/kinematic_state makes it an actor ("ego") of
    the trajectories, not of the predicted objects."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    from msg_adapters.autoware import track_uuid, uuid_hex
    from msg_adapters.node_types import (DiagnosticArray, MultiDOFJointTrajectory, Odometry, PredictedObjects,
                                         TrackedObjects, TrafficLightGroupArray)

    model, map_path = files
    domain = domain_for_test(22)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "tgn_ros.ros", "--ros-args",
         "--params-file", os.path.join(ROOT, "params", "tgn_node.autoware.yaml"),
         "-p", f"model_path:={model}", "-p", f"map_path:={map_path}", "-p", "rate_hz:=4.0",
         "-r", f"~/input/objects:={AUTOWARE_TOPICS['objects']}",
         "-r", f"~/input/traffic_lights:={AUTOWARE_TOPICS['lights']}",
         "-r", f"~/output/objects:={AUTOWARE_TOPICS['predicted']}",
         "-r", f"~/input/ego_odometry:={AUTOWARE_TOPICS['ego']}"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    node = Node("autoware_feeder", context=ctx)
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)  # Autoware's perception QoS
    got = []
    trajectories, diagnostics = [], []
    node.create_subscription(PredictedObjects, AUTOWARE_TOPICS["predicted"], got.append, qos)
    node.create_subscription(MultiDOFJointTrajectory, "/tgn_node/output/trajectories", trajectories.append, qos)
    node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, qos)
    objects_pub = node.create_publisher(TrackedObjects, AUTOWARE_TOPICS["objects"], qos)
    lights_pub = node.create_publisher(TrafficLightGroupArray, AUTOWARE_TOPICS["lights"], qos)
    ego_pub = node.create_publisher(Odometry, AUTOWARE_TOPICS["ego"], qos)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    want = {track_uuid(str(s[0])).hex() for s in SCENE}

    def full(m):
        return {uuid_hex(o.object_id) for o in m.objects if o.kinematics.predicted_paths} == want

    try:
        deadline = time.monotonic() + 60.0
        t0 = None
        while time.monotonic() < deadline and not (any(full(m) for m in got)
                                                   and any("ego" in m.joint_names for m in trajectories)):
            assert proc.poll() is None, proc.communicate()[1][-3000:]
            if (objects_pub.get_subscription_count() and lights_pub.get_subscription_count()
                    and ego_pub.get_subscription_count()):
                now = time.time()
                t0 = now if t0 is None else t0
                ego_pub.publish(kinematic_state(T0 + (now - t0), stamp=now))
                objects_pub.publish(tracked_msg(T0 + (now - t0), stamp=now))
                lights_pub.publish(groups_msg(now))
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.02)
        complete = [m for m in got if full(m)]
        assert complete, f"no PredictedObjects with every vehicle on {AUTOWARE_TOPICS['predicted']}"
        for o in complete[-1].objects:
            assert len(o.kinematics.predicted_paths[0].path) == 13
        assert complete[-1].header.frame_id == "map"
        # the ego: an actor of the graph, in the trajectories under its ego_id, never a predicted object
        with_ego = [m for m in trajectories if "ego" in m.joint_names]
        assert with_ego, "no trajectories with the ego"
        assert set(with_ego[-1].joint_names) == want | {"ego"}
        assert all(uuid_hex(o.object_id) != track_uuid("ego").hex() for m in got for o in m.objects)
        ours = [diag_values(m) for m in diagnostics if m.status and m.status[0].name == "tgn_node: prediction"]
        assert int(ours[-1]["ego.observations"]) > 0
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        err = stop_node_process(proc)
    assert proc.returncode == 0 and "Traceback" not in err, err[-3000:]
    assert "objects as autoware" in err


# ------------------------------------------------------------------------------ bags
def _write_scene_bag(path, objects_fn, lights_fn, t_end=T0 + 4.0):
    from msg_adapters.bag import BagWriter
    from msg_adapters.bag_schemas import type_string
    from msg_adapters.stamps import seconds_to_ns

    with BagWriter(path) as w:
        first_o, first_l = objects_fn(T0), lights_fn(T0)
        w.add_topic("/tgn_node/input/objects", type_string(first_o))
        w.add_topic("/tgn_node/input/traffic_lights", type_string(first_l))
        n = int(round((t_end - T0) / 0.1))
        for k in range(n + 1):
            t = round(T0 + 0.1 * k, 9)
            w.write("/tgn_node/input/objects", objects_fn(t), log_time_ns=seconds_to_ns(t))
            w.write("/tgn_node/input/traffic_lights", lights_fn(t), log_time_ns=seconds_to_ns(t))


def _read(path):
    from msg_adapters.bag import BagReader

    out = {}
    for topic, msg, log_ns in BagReader(path).messages():
        out.setdefault(topic, []).append((log_ns, msg))
    return BagReader(path).topics(), out


def test_autoware_bag_replays_to_the_paths_of_the_markerarray_bag(files, tmp_path):
    from msg_adapters.autoware import track_uuid, uuid_hex
    from msg_adapters.node_types import Marker
    from tgn_ros.jobs.replay import main as replay_main

    model, map_path = files
    markers_bag, autoware_bag = str(tmp_path / "markers.mcap"), str(tmp_path / "autoware.mcap")
    # 8 s: the first cycles have the whole 6 s future in the bag (--metrics)
    _write_scene_bag(markers_bag, objects_msg, lights_msg, t_end=T0 + 8.0)
    _write_scene_bag(autoware_bag, tracked_msg, groups_msg, t_end=T0 + 8.0)
    outs = {}
    with ros_domain(23):
        for name, bag in (("markers", markers_bag), ("autoware", autoware_bag)):
            outs[name] = str(tmp_path / f"{name}.out.mcap")
            assert replay_main([bag, "--out", outs[name], "--model", model, "--map", map_path, "--no-progress",
                                "--metrics", "--metrics-out", str(tmp_path / name)]) == 0
    # --metrics reads the ground truth of either bag with the same decoders: the same figures
    metrics = {name: json.loads((tmp_path / name / "metrics.json").read_text()) for name in outs}
    assert metrics["autoware"]["actor_samples"] == metrics["markers"]["actor_samples"] > 0
    assert metrics["autoware"]["actors_with_full_future"] == metrics["markers"]["actors_with_full_future"] > 0
    assert metrics["autoware"]["ade"] == pytest.approx(metrics["markers"]["ade"], abs=1e-3)
    types, aw = _read(outs["autoware"])
    assert types["/tgn_node/output/objects"] == "autoware_perception_msgs/msg/PredictedObjects"
    _, mk = _read(outs["markers"])
    hex_of = {track_uuid(str(s[0])).hex(): str(s[0]) for s in SCENE}
    # the MarkerArray bag's RViz paths, by cycle and marker id (= SCENE id)
    strips = {}
    for log_ns, msg in mk["/tgn_node/output/markers"]:
        for m in msg.markers:
            if m.type == Marker.LINE_STRIP:
                strips[(log_ns, m.text)] = np.array([[p.x, p.y] for p in m.points])
    compared = 0
    for log_ns, msg in aw["/tgn_node/output/objects"]:
        for obj in msg.objects:
            tid = uuid_hex(obj.object_id)
            if not obj.kinematics.predicted_paths:
                continue
            xy = path_xy(obj)
            assert xy.shape == (13, 2)
            ref = strips[(log_ns, hex_of[tid])]
            assert np.abs(xy - ref).max() < 1e-3, (log_ns, tid)
            compared += 1
    assert compared >= 4 * 14  # every vehicle in most of the 17 cycles
    # the MarkerArray bag's own PredictedObjects carry the same UUIDs and paths
    by_cycle = {log_ns: {uuid_hex(o.object_id): o for o in m.objects} for log_ns, m in mk["/tgn_node/output/objects"]}
    for log_ns, msg in aw["/tgn_node/output/objects"]:
        for obj in msg.objects:
            other = by_cycle[log_ns][uuid_hex(obj.object_id)]
            if obj.kinematics.predicted_paths:
                assert np.abs(path_xy(obj) - path_xy(other)).max() < 1e-3
