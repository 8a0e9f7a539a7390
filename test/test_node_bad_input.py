"""Bad input never kills tgn_node: each case is dropped or handled, counted in /diagnostics, and
the node keeps publishing (in-process over DDS on sim time).  Bad model / map files are clear
start-up errors naming the file."""
import gzip

import pytest
import torch

from tgn_ros.model.device import module_device

from node_helpers import (SCENE, Harness, domain_for_test, rclpy_context, lights_msg, make_map, make_model,
                          objects_msg, stamp_ns, started_feed)

PERIOD = 0.5


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad_input")
    return make_model(d), make_map(d)


@pytest.fixture(scope="module")
def feed(files):
    model, map_path = files
    h = Harness({"model_path": model, "map_path": map_path, "max_actors": 40}, domain_for_test(5))
    try:
        yield started_feed(h)
    finally:
        h.close()


def _count(v, key):
    return int(v.get(key, 0))


def _healthy(out, v, actors=len(SCENE)):
    """The cycle published trajectories for the scene and did not fail."""
    assert _count(v, "cycle_errors") == 0
    assert out["diagnostics"].status[0].level != b"\x02"
    assert len(out["trajectories"].joint_names) == actors == _count(v, "actors")


def _bad_marker(msg, index=0, **pose):
    m = msg.markers[index]
    for k, val in pose.items():
        if k in ("x", "y"):
            setattr(m.pose.position, k, val)
        else:
            setattr(m.pose.orientation, k, val)
    return msg


def test_nan_and_inf_poses_are_dropped_and_counted(feed):
    _, v0 = feed.cycle()
    feed.step(lambda t: _bad_marker(objects_msg(t), 0, x=float("nan")), lights_msg)
    feed.step(lambda t: _bad_marker(objects_msg(t), 1, y=float("inf")), lights_msg)
    feed.step(lambda t: _bad_marker(objects_msg(t), 2, w=float("-inf")), lights_msg)
    feed.scene(1)
    out, v = feed.cycle()
    assert _count(v, "objects.decode.non_finite") - _count(v0, "objects.decode.non_finite") == 3
    _healthy(out, v)


def test_wrong_frame_is_dropped_and_counted(feed):
    _, v0 = feed.cycle()
    feed.step(lambda t: objects_msg(t, frame_id="odom"), lights_msg)
    feed.scene(1)
    out, v = feed.cycle()
    assert _count(v, "objects.decode.wrong_frame") - _count(v0, "objects.decode.wrong_frame") == len(SCENE)
    _healthy(out, v)


def test_out_of_order_and_duplicate_stamps_are_dropped_and_counted(feed):
    _, v0 = feed.cycle()
    feed.scene(1)
    t = feed.t
    feed.step(objects_msg(t - 0.3, stamp=t - 0.3))  # older than the last accepted stamp
    feed.step(objects_msg(t, stamp=t))  # the same stamp again
    feed.scene(1)
    out, v = feed.cycle()
    assert _count(v, "objects.out_of_order") - _count(v0, "objects.out_of_order") == len(SCENE)
    assert _count(v, "objects.duplicate") - _count(v0, "objects.duplicate") == len(SCENE)
    _healthy(out, v)


def test_unknown_light_ids_are_dropped_and_counted(feed):
    _, v0 = feed.cycle()
    feed.step(objects_msg, lambda t: lights_msg(t, {1: "GREEN", 999: "RED", 77: "YELLOW"}))
    feed.scene(1)
    out, v = feed.cycle()
    assert _count(v, "lights.decode.unknown_light_id") - _count(v0, "lights.decode.unknown_light_id") == 2
    _healthy(out, v)


def test_bad_light_text_is_dropped_and_counted(feed):
    _, v0 = feed.cycle()
    def bad(t):
        m = lights_msg(t)
        m.markers[0].text = "BLUE"
        return m

    feed.step(objects_msg, bad)
    out, v = feed.cycle()
    assert _count(v, "lights.decode.bad_light_text") - _count(v0, "lights.decode.bad_light_text") == 1
    _healthy(out, v)


def test_stale_light_states_count_as_unknown_and_are_inferred(feed):
    feed.scene(2)
    out, v0 = feed.cycle()
    fresh = {st.name: {kv.key: kv.value for kv in st.values} for st in out["traffic_lights"].status}
    assert fresh["light:1"]["inferred"] == "false"
    for _ in range(12):  # 1.2 s of objects without any light message (max_light_age 1.0 s)
        feed.step(objects_msg)
    out, v = feed.cycle()
    stale = {st.name: {kv.key: kv.value for kv in st.values} for st in out["traffic_lights"].status}
    assert stale["light:1"]["inferred"] == "true" and stale["light:1"]["input"] == "UNKNOWN"
    assert _count(v, "lights.stale") > _count(v0, "lights.stale")
    _healthy(out, v)
    feed.scene(1)  # a fresh light message makes it known again
    out, v = feed.cycle()
    back = {st.name: {kv.key: kv.value for kv in st.values} for st in out["traffic_lights"].status}
    assert back["light:1"]["inferred"] == "false" and back["light:1"]["input"] == "GREEN"


def test_empty_scene_keeps_publishing(feed):
    from msg_adapters.node_types import Marker, MarkerArray
    from msg_adapters.stamps import to_time

    def delete_all(t):
        m = Marker(action=Marker.DELETEALL)
        m.header.stamp, m.header.frame_id = to_time(t), "map"
        return MarkerArray(markers=[m])

    feed.step(delete_all, lights_msg)
    feed.step(MarkerArray(), lights_msg)  # an empty message
    out, v = feed.cycle()
    _healthy(out, v, actors=0)
    assert out["trajectories"].points == [] and out["interactions"].status == []
    assert out["markers"].markers[0].action == Marker.DELETEALL
    out, v = feed.cycle()  # no input at all: still publishing
    _healthy(out, v, actors=0)
    feed.scene(5)  # the scene comes back
    out, v = feed.cycle()
    _healthy(out, v)


def test_thousand_objects_in_one_message(feed):
    from msg_adapters.objects import encode_marker_objects
    from tgn_ros.types import ObjectObservation

    def crowd(t):
        obs = [ObjectObservation(str(1000 + k), "car", t, -90.0 + 6.0 * (k % 30), -90.0 + 6.0 * (k // 30), 0.0)
               for k in range(1000)]
        return encode_marker_objects(obs, t, "map")

    _, v0 = feed.cycle()
    feed.step(crowd)
    out, v = feed.cycle()
    assert _count(v, "cycle_errors") == 0
    assert _count(v, "actors") == 40  # max_actors of this node: the model's; the others get map-based paths
    assert _count(v, "paths.model.car") == 40 and _count(v, "paths.map_based.car") == 1000 - 40
    assert len(out["trajectories"].joint_names) == 1000
    assert _count(v, "graph.max_actors") - _count(v0, "graph.max_actors") >= 1000 - 40
    assert _count(v, "actors_dropped") >= 1000 - 40


def test_exception_in_a_cycle_is_caught_counted_and_the_next_cycle_runs(feed):
    node = feed.h.node
    real = node.predictor.infer
    calls = []

    def failing(batch, stamp, timings=None):
        calls.append(stamp)
        raise RuntimeError("injected failure")

    _, v0 = feed.cycle()
    node.predictor.infer = failing
    try:
        nxt = round(feed.t + PERIOD, 6)
        feed.t = nxt
        feed.h.advance(nxt)
        want = int(round(nxt * 1e9))
        feed.h.spin_until(lambda: any(stamp_ns(d) == want and d.status[0].level == b"\x02"
                                      for d in feed.h.received["diagnostics"]), what="the failed cycle's diagnostics")
    finally:
        node.predictor.infer = real
    assert calls
    feed.scene(2)
    out, v = feed.cycle()
    assert _count(v, "cycle_errors") - _count(v0, "cycle_errors") == 1
    assert out["diagnostics"].status[0].level == b"\x00"
    failed = [d for d in feed.h.received["diagnostics"] if d.status[0].level == b"\x02"]
    assert "injected failure" in failed[-1].status[0].message


# ------------------------------------------------------------------------------ start-up
@pytest.fixture
def ctx():
    with rclpy_context(6) as c:
        yield c


def _start(ctx, **params):
    from rclpy.parameter import Parameter

    from tgn_ros.ros import TgnNode

    return TgnNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])


def _start_error(ctx, **params) -> str:
    from tgn_ros.ros import StartupError

    with pytest.raises(StartupError) as info:
        _start(ctx, **params)
    return str(info.value)


def test_missing_and_corrupt_model_files_name_the_file(ctx, files, tmp_path):
    model, map_path = files
    missing = str(tmp_path / "nope.pt")
    assert missing in _start_error(ctx, model_path=missing, map_path=map_path)
    garbage = tmp_path / "garbage.pt"
    garbage.write_bytes(b"not a torchscript archive" * 10)
    assert str(garbage) in _start_error(ctx, model_path=str(garbage), map_path=map_path)
    cut = tmp_path / "truncated.pt"
    data = open(model, "rb").read()
    cut.write_bytes(data[: len(data) // 2])
    assert str(cut) in _start_error(ctx, model_path=str(cut), map_path=map_path)


def test_missing_and_corrupt_map_files_name_the_file(ctx, files, tmp_path):
    model, map_path = files
    missing = str(tmp_path / "nope.json.gz")
    assert missing in _start_error(ctx, model_path=model, map_path=missing)
    bad_gz = tmp_path / "bad.json.gz"
    bad_gz.write_bytes(b"\x1f\x8b garbage")
    assert str(bad_gz) in _start_error(ctx, model_path=model, map_path=str(bad_gz))
    wrong = tmp_path / "wrong.json.gz"
    with gzip.open(wrong, "wt") as f:
        f.write('{"format": "tgn_map", "version": 1, "lanes": [{"id": "a"}]}')
    msg = _start_error(ctx, model_path=model, map_path=str(wrong))
    assert str(wrong) in msg and "centerline" in msg


def test_invalid_parameters_are_start_up_errors(ctx, files):
    model, map_path = files
    assert "qos_reliability" in _start_error(ctx, model_path=model, map_path=map_path, qos_reliability="sometimes")
    assert "objects_type" in _start_error(ctx, model_path=model, map_path=map_path, objects_type="lidar")
    assert "rate_hz" in _start_error(ctx, model_path=model, map_path=map_path, rate_hz=-1.0)
    assert "rate_hz" in _start_error(ctx, model_path=model, map_path=map_path, rate_hz="fast")


def test_odometry_inputs_when_configured(ctx, files):
    """objects_type=odometry subscribes nav_msgs/Odometry (one message per object)."""
    from msg_adapters.node_types import Odometry

    model, map_path = files
    node = _start(ctx, model_path=model, map_path=map_path, objects_type="odometry")
    try:
        assert node.objects_sub.msg_type is Odometry
        # by default the velocities are estimated from the positions, as in the training data
        assert node.predictor.pipeline.history.spec.input_velocity is False
    finally:
        node.destroy_node()
    node = _start(ctx, model_path=model, map_path=map_path, objects_type="odometry", use_input_velocity=True)
    try:
        assert node.predictor.pipeline.history.spec.input_velocity is True
    finally:
        node.destroy_node()


def test_an_integer_for_a_float_parameter_is_accepted(ctx, files):
    model, map_path = files
    node = _start(ctx, model_path=model, map_path=map_path, rate_hz=5, max_track_age=2)
    try:
        assert node.period == pytest.approx(0.2)
        assert node.get_parameter("rate_hz").value == 5.0 and isinstance(node.get_parameter("rate_hz").value, float)
        assert node.params["max_track_age"] == 2.0
    finally:
        node.destroy_node()


def test_unknown_parameters_are_reported(ctx, files):
    model, map_path = files
    node = _start(ctx, model_path=model, map_path=map_path, rate_hz=2.0, rate_Hz=4.0, qos_dept=3)
    try:
        assert node.unknown_parameters == ["qos_dept", "rate_Hz"]
    finally:
        node.destroy_node()


def test_a_directory_as_model_or_map_path_is_named_as_such(ctx, files, tmp_path):
    model, map_path = files
    msg = _start_error(ctx, model_path=str(tmp_path), map_path=map_path)
    assert str(tmp_path) in msg and "is a directory" in msg
    msg = _start_error(ctx, model_path=model, map_path=str(tmp_path))
    assert str(tmp_path) in msg and "is a directory" in msg


def test_device_parameter_gpu_without_gpu_is_fatal_and_auto_runs_on_the_cpu(ctx, files):
    """``device: cuda`` on a machine without a usable GPU stops the start-up naming the
    parameter (no silent CPU run); ``auto`` falls back to the CPU; ``onnx`` takes cpu only."""
    model, map_path = files
    if not torch.cuda.is_available():
        msg = _start_error(ctx, model_path=model, map_path=map_path, device="cuda")
        assert "parameter 'device'" in msg and "no usable GPU" in msg
    assert "expected one of" in _start_error(ctx, model_path=model, map_path=map_path, device="gpu0")
    node = _start(ctx, model_path=model, map_path=map_path, device="auto")
    try:
        want = "cuda" if torch.cuda.is_available() else "cpu"
        assert node.predictor.device.type == want
        assert module_device(node.predictor.model.module) == node.predictor.device
    finally:
        node.destroy_node()


def test_transient_local_outputs_reach_a_late_subscriber(ctx, files):
    import time

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from rclpy.parameter import Parameter

    from msg_adapters.node_types import MultiDOFJointTrajectory
    from tgn_ros.ros import TgnNode

    model, map_path = files
    params = dict(model_path=model, map_path=map_path, output_durability="transient_local")
    # no timer: the one cycle below is the only output
    node = TgnNode(context=ctx, start_timer=False, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    late = Node("late_subscriber", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    try:
        node.run_cycle()
        got = []
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        late.create_subscription(MultiDOFJointTrajectory, "/tgn_node/output/trajectories", got.append, qos)
        ex.add_node(late)
        ex.add_node(node)
        deadline = time.monotonic() + 5.0
        while not got and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert len(got) == 1 and got[0].header.frame_id == "map"
    finally:
        ex.shutdown()
        late.destroy_node()
        node.destroy_node()


def test_run_time_parameter_changes(ctx, files):
    from rclpy.parameter import Parameter

    model, map_path = files
    node = _start(ctx, model_path=model, map_path=map_path)
    try:
        res = node.set_parameters([Parameter("rate_hz", value=4), Parameter("max_actors", value=8),
                                   Parameter("ego_radius", value=50.0), Parameter("position_margin", value=10.0)])
        assert all(r.successful for r in res), [r.reason for r in res]
        assert node.period == pytest.approx(0.25) and node.timer.timer_period_ns == 250_000_000
        graph = node.predictor.pipeline.builder.config.graph
        assert graph.max_actors == 8 and graph.ego_radius == 50.0
        assert node.predictor.pipeline.history.bounds.extent[2] == pytest.approx(node.map.bounds()[2] + 10.0)
        frame = node.set_parameters([Parameter("fixed_frame", value="odom")])[0]
        assert not frame.successful and "read-only" in frame.reason and node.fixed_frame == "map"
        skew = node.set_parameters([Parameter("max_stamp_skew", value=-1.0)])[0]
        assert not skew.successful and node.max_stamp_skew == 0.5
    finally:
        node.destroy_node()


def test_cycle_budget_lowers_and_restores_the_actor_cap(ctx, files):
    from rclpy.parameter import Parameter

    model, map_path = files
    node = _start(ctx, model_path=model, map_path=map_path, max_actors=200)
    try:
        assert node._adapt_actor_cap(10.0, 150) is None  # off by default
        assert node.set_parameters([Parameter("cycle_budget", value=0.1)])[0].successful
        line = node._adapt_actor_cap(0.2, 150)  # twice the budget: 80 % of the half that fits
        assert "actor cap 60 of max_actors 200" in line
        assert node.predictor.pipeline.builder.config.graph.max_actors == 60
        assert node._adapt_actor_cap(0.2, 20) == line.replace("60", "16", 1)  # never below MIN_ACTOR_CAP
        caps = []
        while node._adapt_actor_cap(0.01, 10) is not None:  # fast cycles: 25 % more each time
            caps.append(node.predictor.pipeline.builder.config.graph.max_actors)
        assert caps[0] == 21 and caps == sorted(caps) and caps[-1] < 200
        assert node.predictor.pipeline.builder.config.graph.max_actors == 200
        assert node.counters()["actor_cap_changes"] == len(caps) + 3
    finally:
        node.destroy_node()
