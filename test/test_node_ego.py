"""The ego vehicle in the node's graph: its odometry on ``~/input/ego_odometry`` under
params/tgn_node.autoware.yaml (Autoware's ``/localization/kinematic_state`` by remapping) makes it
the track ``ego_id``, an actor of the graph centring the ``ego_radius`` filter; its path is in the
trajectories and markers, not in PredictedObjects; without it the node warns."""
import os

import numpy as np
import pytest
import yaml

from node_helpers import (ROOT, SCENE, T0, Harness, diag_values, domain_for_test, make_map, make_model,
                          scene_observations)

# the ego drives east on the lane of vehicle 1, 80 m before its end at T0 (x = -88, vehicle 1 at
# x = -38); with ego_radius 60 m only vehicle 1 stays within it for the 2 s of the test (vehicles
# 2, 3, 4 are 80-131 m away), while the centroid of the four lies near the junction
EGO_SCENE = (("base_link", "builtin_r2_0", 80.0, 5.0),)
EGO_RADIUS = 60.0
NEAR, FAR = {"1"}, {"2", "3", "4"}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("node_ego")
    return make_model(d), make_map(d)


def autoware_params(files):
    """params/tgn_node.autoware.yaml with the test's model and map and ego_radius."""
    with open(os.path.join(ROOT, "params", "tgn_node.autoware.yaml")) as f:
        params = yaml.safe_load(f)["/**"]["ros__parameters"]
    model, map_path = files
    params.update(model_path=model, map_path=map_path, ego_radius=EGO_RADIUS)
    return params


def ego_odometry(t):
    from msg_adapters.objects import encode_odometry

    (obs,) = scene_observations(t, scene=EGO_SCENE)
    return encode_odometry(obs, "map")


def tracked(t):
    from msg_adapters.autoware import encode_tracked_objects

    return encode_tracked_objects(scene_observations(t), t, "map")


class EgoFeed:
    """A ``Harness`` under the Autoware params file, with a publisher of the ego's odometry."""

    def __init__(self, files, offset, **overrides):
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from msg_adapters.node_types import Odometry

        self.h = Harness({**autoware_params(files), **overrides}, domain_for_test(offset))
        self.ego_pub = self.h.driver.create_publisher(Odometry, "/tgn_node/input/ego_odometry",
                                                      QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.h.spin_until(lambda: self.ego_pub.get_subscription_count() > 0, what="the ego subscription")

    def publish_ego(self, t):
        n = self.h.node.counters().get("ego.messages", 0)
        self.ego_pub.publish(ego_odometry(t))
        self.h.spin_until(lambda: self.h.node.counters().get("ego.messages", 0) > n, what="the ego odometry")


def hex_ids(ids):
    from msg_adapters.autoware import track_uuid

    return {track_uuid(i).hex(): i for i in ids}


def test_ego_odometry_makes_the_ego_a_graph_node_centring_the_ego_radius_filter(files):
    from msg_adapters.autoware import track_uuid, uuid_hex
    from msg_adapters.node_types import Marker

    f = EgoFeed(files, 41)
    h = f.h
    assert h.node.params["ego_id"] == "ego" and h.node.params["cycle_trigger"] == "objects"
    results = []
    h.node.cycle_listeners.append(results.append)
    cycles = {}
    try:
        for k in range(21):  # 10 Hz for 2 s; the ego's odometry before each objects message
            t = round(T0 + 0.1 * k, 9)
            h.advance(t)
            f.publish_ego(t)
            h.publish(tracked(t))
            if k % 5 == 0:
                cycles[t] = h.wait_cycle(t)
        with h.node._lock:  # the graph the next cycle would run on
            batch, snap = h.node.predictor.build(T0 + 2.0)
    finally:
        h.close()
    # the ego is a graph node (the first actors are the snapshot's, in input order) and the filter's centre
    assert batch.meta["ego_found"] is True and snap.ego_id == "ego"
    near_hex = hex_ids(NEAR)
    assert sorted(batch.node_ids[:2]) == sorted(["ego", *near_hex])
    assert batch.meta["dropped"]["ego_radius"] == len(FAR)
    (ego_now,) = scene_observations(T0 + 2.0, scene=EGO_SCENE)
    row = batch.node_ids.index("ego")
    np.testing.assert_allclose(batch.node_poses[row, :2], (ego_now.x, ego_now.y), atol=1e-6)
    for t, out in cycles.items():
        if t == T0:
            continue
        # published like any other actor, under its ego_id: trajectories, markers, interactions
        # (the far vehicles, outside the ego_radius filter, with the map-based predictor's paths)
        assert sorted(out["trajectories"].joint_names) == sorted(["ego", *near_hex, *hex_ids(FAR)]), t
        strips = {m.text: m.ns for m in out["markers"].markers  # (the most likely paths)
                  if m.type == Marker.LINE_STRIP and m.ns != "tgn/other_paths"}
        assert strips["ego"] == "tgn/paths" and {strips[i] for i in hex_ids(FAR)} == {"tgn/map_based_paths"}
        names = {st.name for st in out["interactions"].status}
        assert {f"ego->{i}" for i in near_hex} <= names
        # PredictedObjects: the others around the ego, every one with a path (the far ones map-based)
        objs = {uuid_hex(o.object_id): o for o in out["objects"].objects}
        assert track_uuid("ego").hex() not in objs
        assert set(objs) == set(hex_ids(NEAR | FAR))
        assert all(o.kinematics.predicted_paths for o in objs.values())
        v = diag_values(out["diagnostics"])
        assert int(v["actors"]) == 1 + len(NEAR) and int(v["graph.ego_radius"]) >= len(FAR)
        per_source = {src: sum(int(x) for k, x in v.items() if k.startswith(f"paths.{src}.")) for src in ("model", "map_based")}
        assert per_source == {"model": 1 + len(NEAR), "map_based": len(FAR)}
        assert int(v["ego.observations"]) >= 1 and "ego.not_in_graph" not in v
    last = [r for r in results if r.stamp == pytest.approx(T0 + 2.0)][0]
    pred = last.predictions
    a = pred.actor_ids.index("ego")
    (ego_cycle,) = scene_observations(T0 + 2.0, scene=EGO_SCENE)
    np.testing.assert_allclose(pred.current_poses[a, :2], (ego_cycle.x, ego_cycle.y), atol=1e-6)
    assert np.isfinite(pred.positions[a]).all()


def test_without_the_ego_odometry_there_is_no_filter_and_the_node_warns(files):
    f = EgoFeed(files, 42)
    h = f.h
    cycles = {}
    try:
        for k in range(13):  # 2 Hz for 6 s, no ego odometry
            t = round(T0 + 0.5 * k, 9)
            h.advance(t)
            h.publish(tracked(t))
            cycles[t] = h.wait_cycle(t)
    finally:
        h.close()
    every = set(hex_ids(str(s[0]) for s in SCENE))
    for t, out in cycles.items():
        v = diag_values(out["diagnostics"])
        assert int(v["ego.not_in_graph"]) == round((t - T0) / 0.5) + 1, t
        if t > T0:
            # no ego: no distance filter at all (not one around the centroid)
            assert set(out["trajectories"].joint_names) == every, t
            assert "graph.ego_radius" not in v
        status = out["diagnostics"].status[0]
        warned = "ego_id 'ego' not in the graph" in status.message
        assert warned == (t - T0 >= 5.0), (t, status.message)
        if warned:
            assert status.level == b"\x01" and "/tgn_node/input/ego_odometry" in status.message


def test_ego_odometry_is_dropped_without_an_ego_id_and_checked_as_an_object(files):
    from rclpy.parameter import Parameter

    f = EgoFeed(files, 43, ego_id="")
    h = f.h
    try:
        h.advance(T0)
        f.publish_ego(T0)
        c = h.node.counters()
        assert c["ego.no_ego_id"] == 1 and "ego.observations" not in c
        assert h.node.predictor.track_ids == []
        # ego_id set while the node runs; a stamp 100 s ahead of the node clock is a future stamp
        assert h.node.set_parameters([Parameter("ego_id", value="ego")])[0].successful
        n = h.node.counters().get("ego.messages", 0)
        f.ego_pub.publish(ego_odometry(T0 + 100.0))
        h.spin_until(lambda: h.node.counters().get("ego.messages", 0) > n, what="the ego odometry")
        assert h.node.counters()["objects.future_stamp"] == 1 and h.node.predictor.track_ids == []
        f.publish_ego(T0)
        assert h.node.counters()["ego.observations"] == 2 and h.node.predictor.track_ids == ["ego"]
    finally:
        h.close()


def test_decode_ego_odometry_names_the_track_by_ego_id():
    from msg_adapters.objects import decode_odometry
    from tgn_ros.ros.node_io import decode_ego_odometry

    msg = ego_odometry(T0)
    assert msg.child_frame_id == "base_link"
    (obs,) = decode_ego_odometry(msg, "ego", "map", now=T0).observations
    (ref,) = decode_odometry(msg, "map").observations
    assert obs.track_id == "ego" and ref.track_id == "base_link"
    assert (obs.x, obs.y, obs.yaw, obs.stamp, obs.object_class) == (ref.x, ref.y, ref.yaw, ref.stamp, "vehicle")
    res = decode_ego_odometry(msg, "ego", "odom", now=T0)
    assert res.drops == {"wrong_frame": 1} and not res.items
