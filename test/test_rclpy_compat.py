"""``tgn_ros.ros.rclpy_compat``: the rclpy internals the node uses, on this rclpy and with the
fallbacks a different rclpy would get."""
from __future__ import annotations

import time
import types

from node_helpers import domain_for_test

from tgn_ros.ros import rclpy_compat


def test_this_rclpy_is_the_checked_major_version():
    version = rclpy_compat.rclpy_version()
    assert version is not None and version.split(".")[0] == str(rclpy_compat.TESTED_MAJOR)
    assert rclpy_compat.version_note() is None


def test_another_major_version_is_named_in_the_startup_note(monkeypatch):
    monkeypatch.setattr(rclpy_compat, "rclpy_version", lambda: "9.0.1")
    note = rclpy_compat.version_note()
    assert note and "rclpy 9.0.1" in note and f"{rclpy_compat.TESTED_MAJOR}.x" in note


def test_fallbacks_without_the_internals():
    bare = types.SimpleNamespace()
    assert rclpy_compat.handler_queued(bare) is False
    assert rclpy_compat.take_serialized(types.SimpleNamespace(handle=object(), msg_type=None)) is None
    assert rclpy_compat.take_serialized(bare) is None
    assert rclpy_compat.parameter_overrides(bare) == {}
    assert rclpy_compat.handler_queued(types.SimpleNamespace(_executor_event=True)) is True


def test_internals_on_a_real_node():
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from msg_adapters.node_types import Clock

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_for_test(45), signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Node("compat_test", context=ctx, parameter_overrides=[Parameter("rate_hz", value=5)])
        assert set(rclpy_compat.parameter_overrides(node)) == {"rate_hz"}
        sub = node.create_subscription(Clock, "/compat_test/data", lambda m: None, 10, raw=True)
        pub = node.create_publisher(Clock, "/compat_test/data", 10)
        assert rclpy_compat.handler_queued(sub) is False
        deadline = time.monotonic() + 5.0
        while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert rclpy_compat.take_serialized(sub) is None  # nothing waiting yet
        pub.publish(Clock())
        got = None
        deadline = time.monotonic() + 5.0
        while got is None and time.monotonic() < deadline:
            got = rclpy_compat.take_serialized(sub)
            time.sleep(0.01)
        assert isinstance(got, bytes) and got[:2] == b"\x00\x01"  # little-endian CDR
        from rclpy.executors import MultiThreadedExecutor

        ex = MultiThreadedExecutor(num_threads=2, context=ctx)
        assert rclpy_compat.join_pool_threads(ex, 1.0) is True and ex._executor._shutdown  # the internal is there
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_join_pool_threads_waits_for_running_callbacks_within_its_timeout():
    import threading
    from concurrent.futures import ThreadPoolExecutor

    release = threading.Event()
    pool = ThreadPoolExecutor(2)
    pool.submit(time.sleep, 0.2)
    stuck = pool.submit(release.wait, 10.0)
    queued = [pool.submit(time.sleep, 5.0) for _ in range(3)]  # behind the two: dropped
    t0 = time.monotonic()
    assert rclpy_compat.join_pool_threads(types.SimpleNamespace(_executor=pool), 0.5) is False  # one still runs
    assert 0.45 < time.monotonic() - t0 < 2.0
    assert all(f.cancelled() for f in queued) and not stuck.done()
    release.set()
    assert rclpy_compat.join_pool_threads(types.SimpleNamespace(_executor=pool), 2.0) is True
    assert rclpy_compat.join_pool_threads(types.SimpleNamespace(), 1.0) is True  # nothing known to wait for
