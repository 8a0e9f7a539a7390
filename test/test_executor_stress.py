"""``tgn_node``'s production executor under load: ``TgnNode`` spun by a two-thread
``GatedEventsExecutor`` (as ``tgn_node`` runs it) on the system clock, objects at 100 Hz from
another process-local node, and run-time parameters changed through the parameter service
(``ros2 param set``'s path) while cycles run. Real rclpy context, Fast DDS, own ROS domain."""
from __future__ import annotations

import math
import threading
import time

from node_helpers import T0, domain_for_test, make_map, make_model, objects_msg

RUN_S = 3.0
INPUT_HZ = 100.0
# run-time parameter values set in turn while the node cycles
CHANGES = [("rate_hz", 8.0), ("max_actors", 2), ("cycle_budget", 0.5), ("rate_hz", 5.0), ("max_actors", 64),
           ("objects_backlog_window", 0.2), ("cycle_budget", 0.0), ("rate_hz", 10.0)]


def test_two_threads_inputs_at_100_hz_and_parameter_changes_during_cycles(tmp_path):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    from msg_adapters.node_types import MultiDOFJointTrajectory
    from tgn_ros.ros import GatedEventsExecutor, TgnNode

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_for_test(41), signal_handler_options=SignalHandlerOptions.NO)
    params = {"model_path": make_model(tmp_path), "map_path": make_map(tmp_path), "rate_hz": 10.0,
              "inference_backend": "torchscript"}
    node = TgnNode("tgn_node", context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    driver = Node("stress_driver", context=ctx)
    node_ex = GatedEventsExecutor(num_threads=2, context=ctx)
    node_ex.add_node(node)
    driver_ex = SingleThreadedExecutor(context=ctx)
    driver_ex.add_node(driver)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = driver.create_publisher(node.objects_sub.msg_type, "/tgn_node/input/objects", qos)
    paths = []
    driver.create_subscription(MultiDOFJointTrajectory, "/tgn_node/output/trajectories", paths.append, qos)
    client = AsyncParameterClient(driver, "tgn_node")
    spinners = [threading.Thread(target=ex.spin, daemon=True) for ex in (node_ex, driver_ex)]
    for s in spinners:
        s.start()
    results = []
    published = 0
    try:
        assert client.wait_for_services(timeout_sec=10.0), "the node's parameter services did not appear"
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        t_start = time.monotonic()
        wall0 = time.time()
        next_change = 0
        while time.monotonic() - t_start < RUN_S:
            t = time.time()  # the node runs on the system clock: inputs stamped now
            pub.publish(objects_msg(T0 + (t - wall0), stamp=t))
            published += 1
            due = int((time.monotonic() - t_start) / (RUN_S / len(CHANGES)))
            if next_change < len(CHANGES) and due >= next_change:
                name, value = CHANGES[next_change]
                results.append(client.set_parameters([Parameter(name, value=value)]))
                next_change += 1
            time.sleep(max(0.0, 1.0 / INPUT_HZ - (time.time() - t)))
        for fut in results:
            deadline = time.monotonic() + 5.0
            while not fut.done() and time.monotonic() < deadline:
                time.sleep(0.01)
        time.sleep(0.3)  # the last cycles' outputs
        counters = node.counters()
        final = {name: node.get_parameter(name).value for name, _ in CHANGES}
    finally:
        node_ex.shutdown(timeout_sec=5.0)
        driver_ex.shutdown(timeout_sec=5.0)
        for s in spinners:
            s.join(5.0)
        node.stop()
        node.destroy_node()
        driver.destroy_node()
        rclpy.shutdown(context=ctx)

    assert published >= 0.8 * RUN_S * INPUT_HZ, f"only {published} messages published"
    assert len(results) == len(CHANGES)
    for (name, value), fut in zip(CHANGES, results):
        assert fut.done(), f"set {name} got no answer"
        assert all(r.successful for r in fut.result().results), (name, value, fut.result().results)
    # the last value set of each parameter is the one the node holds
    assert final == {name: value for name, value in CHANGES}
    assert counters.get("cycle_errors", 0) == 0, counters
    # every message was taken (decoded, coalesced or stale: each counts once)
    assert counters.get("objects.messages", 0) >= 0.95 * published, (counters.get("objects.messages"), published)
    cycles = counters.get("cycles", 0)
    assert cycles >= 0.6 * RUN_S * 5.0, f"{cycles} cycles in {RUN_S} s at >= 5 Hz"
    assert paths, "no trajectories published"
    for msg in paths:
        for point in msg.points:
            for tf in point.transforms:
                assert math.isfinite(tf.translation.x) and math.isfinite(tf.translation.y)
