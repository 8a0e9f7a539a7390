"""``GatedEventsExecutor`` (tgn_ros.ros.executor): no busy wait while a message waits for a free
pool thread, and the message is still delivered (real rclpy context, Fast DDS, own ROS domain)."""
from __future__ import annotations

import threading
import time

from node_helpers import domain_for_test

WINDOW_S = 0.5


def _cpu_while_queued(executor_cls, domain_offset: int):
    """Process CPU seconds over WINDOW_S while both pool threads are blocked and one message
    waits in the queue, and the messages received once the threads are released."""
    import rclpy
    from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from msg_adapters.node_types import Clock

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_for_test(domain_offset), signal_handler_options=SignalHandlerOptions.NO)
    release = threading.Event()
    try:
        node = Node("executor_test", context=ctx)
        busy = [threading.Event(), threading.Event()]

        def blocker(i):
            def cb():
                busy[i].set()
                release.wait(10.0)
            return cb

        timers = [node.create_timer(0.01, blocker(i), callback_group=MutuallyExclusiveCallbackGroup())
                  for i in range(2)]
        got = []
        node.create_subscription(Clock, "/executor_test/data", got.append, 10,
                                 callback_group=MutuallyExclusiveCallbackGroup())
        pub = node.create_publisher(Clock, "/executor_test/data", 10)
        ex = executor_cls(num_threads=2, context=ctx)
        ex.add_node(node)
        spinner = threading.Thread(target=ex.spin, daemon=True)
        spinner.start()
        assert busy[0].wait(5.0) and busy[1].wait(5.0), "the blocking timers did not start"
        deadline = time.monotonic() + 5.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        pub.publish(Clock())
        time.sleep(0.1)  # the message arrives; its handler queues behind the two blocked threads
        c0 = time.process_time()
        time.sleep(WINDOW_S)
        cpu = time.process_time() - c0
        for tm in timers:
            tm.cancel()
        release.set()
        deadline = time.monotonic() + 5.0
        while not got and time.monotonic() < deadline:
            time.sleep(0.01)
        ex.shutdown()
        spinner.join(5.0)
        node.destroy_node()
    finally:
        release.set()
        rclpy.shutdown(context=ctx)
    return cpu, got


def test_gated_executor_waits_quietly_and_delivers():
    from tgn_ros.ros.executor import GatedEventsExecutor

    cpu, got = _cpu_while_queued(GatedEventsExecutor, 31)
    assert len(got) == 1, "the queued message was not delivered"
    assert cpu < 0.3 * WINDOW_S, f"executor busy while a message waited: {cpu:.3f} s CPU in {WINDOW_S} s"


def test_gated_executor_is_never_busier_than_the_stock_one():
    """The same scene with rclpy's ``MultiThreadedExecutor``: whether or not the installed rclpy
    busy-waits there, the gated executor uses no more CPU than it (and delivers the same)."""
    from rclpy.executors import MultiThreadedExecutor

    from tgn_ros.ros.executor import GatedEventsExecutor

    stock_cpu, stock_got = _cpu_while_queued(MultiThreadedExecutor, 32)
    gated_cpu, gated_got = _cpu_while_queued(GatedEventsExecutor, 33)
    assert len(stock_got) == len(gated_got) == 1
    assert gated_cpu <= stock_cpu + 0.1 * WINDOW_S, (
        f"gated executor {gated_cpu:.3f} s CPU, stock {stock_cpu:.3f} s in {WINDOW_S} s")


def test_an_executor_on_a_context_already_shut_down_raises_and_is_collected_quietly():
    """SIGINT during the node's start-up shuts the context down before the executor exists: its
    constructor raises, and the half-built object must not print an 'Exception ignored' traceback
    when it is collected (rclpy's Executor.__del__ reads an attribute its __init__ sets last)."""
    import gc
    import sys

    import pytest
    import rclpy
    from rclpy.context import Context

    from tgn_ros.ros.executor import GatedEventsExecutor

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_for_test(71))
    rclpy.shutdown(context=ctx)
    unraisable = []
    old, sys.unraisablehook = sys.unraisablehook, unraisable.append
    try:
        with pytest.raises(Exception, match="context is not valid"):
            GatedEventsExecutor(num_threads=2, context=ctx)
        gc.collect()
    finally:
        sys.unraisablehook = old
    assert unraisable == []
