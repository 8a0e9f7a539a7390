"""cycle_trigger: the objects rule (ObjectsTrigger, pure), the node over DDS on sim time (cycle
stamp = the input's stamp, at most rate_hz cycles, started as the input arrives), deferred
cycles in a deterministic session, objects messages coalesced when newer ones wait, and the
parameter's validation."""
import os
import subprocess
import sys
import time

import pytest

from node_helpers import (ROOT, SCENE, T0, Harness, diag_values, domain_for_test, make_map, make_model,
                          objects_msg, stamp_ns)
from tgn_ros.ros.cycle_trigger import ObjectsTrigger

MS = 1_000_000
P = 500 * MS


# ------------------------------------------------------------------------------ the rule
def test_a_cycle_per_period_of_input_stamps():
    """10 Hz inputs, 2 Hz: the first message and then every fifth start a cycle, at once."""
    tr = ObjectsTrigger(P)
    assert tr.idle
    starts = []
    for k in range(16):
        stamp, now = 1000 * MS + k * 100 * MS, 1010 * MS + k * 100 * MS  # each arrives 10 ms after its stamp
        due = tr.offer(stamp, now)
        if due is not None:
            assert due == now
            assert tr.take(now) == stamp
            assert tr.finish(now + 60 * MS) is None
            starts.append(k)
    assert starts == [0, 5, 10, 15] and tr.idle


def test_slack_of_the_period_for_jittered_stamps():
    tr = ObjectsTrigger(P)
    tr.offer(0, 0)
    tr.take(0)
    tr.finish(10 * MS)
    assert tr.offer(470 * MS, 480 * MS) is None  # 6 % early: no cycle
    assert tr.offer(476 * MS, 486 * MS) == 486 * MS  # 4.8 % early: a period
    assert tr.take(486 * MS) == 476 * MS


def test_a_burst_after_a_stall_is_spaced_on_the_node_clock():
    """Messages stamped a period apart that arrive 100 ms apart: the second waits until the
    period less the slack has passed since the last start, and takes the newest stamp then."""
    tr = ObjectsTrigger(P)
    tr.offer(0, 2000 * MS)
    tr.take(2000 * MS)
    tr.finish(2050 * MS)
    assert tr.offer(500 * MS, 2100 * MS) == 2475 * MS
    assert tr.offer(1000 * MS, 2200 * MS) is None  # scheduled already: it takes the newer stamp
    assert tr.take(2475 * MS) == 1000 * MS and tr.finish(2500 * MS) is None and tr.idle


def test_overrun_starts_the_next_cycle_when_the_running_one_ends():
    tr = ObjectsTrigger(P)
    tr.offer(0, 0)
    assert tr.take(0) == 0
    assert tr.offer(300 * MS, 300 * MS) is None  # running; not a period on: no cycle wanted
    assert tr.offer(500 * MS, 500 * MS) is None  # running: it schedules nothing
    assert tr.offer(600 * MS, 600 * MS) is None
    assert tr.finish(700 * MS) == 700 * MS  # longer than the period: at once, the newest stamp
    assert tr.take(700 * MS) == 600 * MS
    assert tr.finish(750 * MS) is None and tr.idle


def test_old_stamps_start_nothing_and_a_message_added_before_the_buffers_are_read_gives_its_stamp():
    tr = ObjectsTrigger(P)
    tr.offer(1000 * MS, 1000 * MS)
    assert tr.take(1000 * MS) == 1000 * MS
    assert tr.take_newer() is None
    tr.offer(1030 * MS, 1030 * MS)
    assert tr.take_newer() == 1030 * MS  # the running cycle's stamp now
    assert tr.finish(1080 * MS) is None and tr.idle
    assert tr.offer(1030 * MS, 1600 * MS) is None and tr.offer(900 * MS, 1700 * MS) is None
    assert tr.offer(1505 * MS, 1800 * MS) == 1800 * MS  # a period after 1030 ms, less the slack


def test_clock_jumping_back_starts_afresh():
    tr = ObjectsTrigger(P)
    tr.offer(5000 * MS, 5000 * MS)
    tr.take(5000 * MS)
    tr.finish(5010 * MS)
    assert tr.offer(5500 * MS, 5200 * MS) == 5475 * MS  # scheduled in the old timeline
    # the bag loops: older stamps at an earlier node clock are cycled at once
    assert tr.offer(1000 * MS, 1000 * MS) == 1000 * MS
    assert tr.take(1000 * MS) == 1000 * MS


def test_take_without_a_wanted_cycle_runs_nothing():
    tr = ObjectsTrigger(P)
    assert tr.take(0) is None and tr.idle


# ------------------------------------------------------------------------------ the node
@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("trigger")
    return make_model(d), make_map(d)


@pytest.fixture(scope="module")
def harness(files):
    model, map_path = files
    h = Harness({"model_path": model, "map_path": map_path, "rate_hz": 2.0, "cycle_trigger": "objects",
                 "objects_coalesce": True}, domain_for_test(11))
    try:
        yield h
    finally:
        h.close()


LAG = 37 * MS  # input stamps lag the node clock: a cycle stamped with the node clock is caught


def test_cycle_stamp_is_the_input_stamp_and_rate_hz_holds(harness):
    """Objects at 20 Hz of sim time for 3 s, rate_hz 2: every tenth message starts a cycle the
    moment it arrives, stamped with its stamp; the messages in between start none."""
    h = harness
    taken = []   # stamps of the messages the node has taken, in order
    cycles = []  # (node clock at the cycle, its stamp)
    listener = lambda r: cycles.append((h.node.get_clock().now().nanoseconds, r.stamp_ns))  # noqa: E731
    h.node.cycle_listeners.append(listener)
    try:
        for k in range(61):
            t = round(T0 + 0.05 * k, 6)
            h.advance(t)
            msg = objects_msg(t, stamp=t - LAG / 1e9)
            h.publish(objects=msg)
            taken.append(stamp_ns(msg))
            # a cycle due now runs before the clock moves on (it is scheduled through a guard condition)
            h.spin_until(lambda: h.node.cycle_due_ns is None or h.node.cycle_due_ns > h.node._now_ns(),
                         what="the cycle of this input")
        h.advance(T0 + 3.5)
        h.spin(0.1)
    finally:
        h.node.cycle_listeners.remove(listener)
    stamps = [c[1] for c in cycles]
    assert stamps == taken[::10], (stamps, taken[::10])  # the input's stamp, to the nanosecond
    assert all(start - stamp == LAG for start, stamp in cycles)  # started as its input arrived
    assert "objects.coalesced" not in h.node.counters()  # one message at a time: none coalesced
    for out in h.received["trajectories"]:  # the cycles after the first predict every vehicle
        if stamp_ns(out) in stamps[1:]:
            assert sorted(out.joint_names) == sorted(str(s[0]) for s in SCENE)


def test_messages_waiting_in_the_queue_are_coalesced_to_the_newest(harness):
    """Six objects messages queued while the executor does not spin: one is decoded (the
    newest), five are counted as coalesced, and the triggered cycle is stamped with the newest."""
    h = harness
    h.advance(T0 + 10.0)
    c0 = h.node.counters()
    stamps = []
    for k in range(6):
        msg = objects_msg(T0 + 9.9, stamp=T0 + 9.9 + 0.01 * k)
        stamps.append(stamp_ns(msg))
        h.objects_pub.publish(msg)
    time.sleep(1.0)  # DDS delivers them into the node's subscription queue meanwhile
    h.spin_until(lambda: h.node.counters().get("objects.messages", 0) >= c0.get("objects.messages", 0) + 6,
                 what="the node to take the six messages")
    h.spin_until(lambda: any(stamp_ns(d) == stamps[-1] for d in h.received["diagnostics"]),
                 what="the cycle of the newest message")
    c = h.node.counters()
    delta = {k: c.get(k, 0) - c0.get(k, 0) for k in ("objects.messages", "objects.coalesced", "objects.observations")}
    assert delta == {"objects.messages": 6, "objects.coalesced": 5, "objects.observations": len(SCENE)}
    diag = next(d for d in h.received["diagnostics"] if stamp_ns(d) == stamps[-1])
    assert int(diag_values(diag)["objects.coalesced"]) == c["objects.coalesced"]
    assert not any(stamp_ns(d) in stamps[:-1] for d in h.received["diagnostics"])


def test_without_objects_coalesce_every_queued_message_is_decoded(files):
    """The default (objects_coalesce false): six queued messages are all decoded, none skipped,
    so a second publisher's messages on the topic cannot hide the first one's tracks."""
    model, map_path = files
    h = Harness({"model_path": model, "map_path": map_path, "rate_hz": 2.0, "cycle_trigger": "objects"},
                domain_for_test(12))
    try:
        h.advance(T0 + 10.0)
        c0 = h.node.counters()
        for k in range(6):
            h.objects_pub.publish(objects_msg(T0 + 9.9, stamp=T0 + 9.9 + 0.01 * k))
        time.sleep(1.0)
        h.spin_until(lambda: h.node.counters().get("objects.messages", 0) >= c0.get("objects.messages", 0) + 6,
                     what="the node to take the six messages")
        c = h.node.counters()
        assert c.get("objects.coalesced", 0) == 0
        assert c["objects.observations"] - c0.get("objects.observations", 0) == 6 * len(SCENE)
    finally:
        h.close()


def test_backlog_window_skips_stale_queued_messages_and_keeps_simultaneous_ones(files):
    """objects_backlog_window 0.3 s (the default): of six queued messages stamped 1 s apart the
    five older are skipped as stale; two senders' messages of the same moment are both decoded."""
    model, map_path = files
    h = Harness({"model_path": model, "map_path": map_path, "rate_hz": 2.0}, domain_for_test(13))
    try:
        h.advance(T0 + 20.0)
        c0 = h.node.counters()
        for k in range(6):
            h.objects_pub.publish(objects_msg(T0 + 14.0 + k, stamp=T0 + 14.0 + k))
        time.sleep(1.0)
        h.spin_until(lambda: h.node.counters().get("objects.messages", 0) >= c0.get("objects.messages", 0) + 6,
                     what="the node to take the six messages")
        c1 = h.node.counters()
        assert c1.get("objects.stale", 0) - c0.get("objects.stale", 0) == 5
        # stamped 6..1 s behind the node clock: the skipped ones' skew is counted too (max_stamp_skew 0.5)
        assert c1.get("objects.stamp_skew", 0) - c0.get("objects.stamp_skew", 0) == 6
        assert c1["objects.observations"] - c0.get("objects.observations", 0) == len(SCENE)
        other = objects_msg(T0 + 20.0, stamp=T0 + 20.0)
        for marker in other.markers:
            marker.id += 1000  # a second sender's tracks
        h.objects_pub.publish(objects_msg(T0 + 20.0, stamp=T0 + 20.0))
        h.objects_pub.publish(other)
        time.sleep(1.0)
        h.spin_until(lambda: h.node.counters().get("objects.messages", 0) >= c1["objects.messages"] + 2,
                     what="the node to take the two messages")
        c2 = h.node.counters()
        assert c2.get("objects.stale", 0) == c1.get("objects.stale", 0)
        assert c2["objects.observations"] - c1["objects.observations"] == 2 * len(SCENE)
    finally:
        h.close()


def test_replay_session_runs_due_cycles_and_defers_a_burst(files):
    """SimTimeSession (deterministic, no executor spinning): cycle_due_ns says when the next
    triggered cycle is due; a message stamped a period on that arrives too soon on the node clock
    waits; a message the callbacks add after the cycle started but before it reads the buffers
    becomes its input and stamp, and leaves no cycle due."""
    from msg_adapters.stamps import seconds_to_ns
    from tgn_ros.ros import SimTimeSession

    model, map_path = files
    with SimTimeSession({"model_path": model, "map_path": map_path, "cycle_trigger": "objects"}) as s:
        topic = s.node.objects_sub.topic_name
        t0 = seconds_to_ns(T0)
        s.set_clock(t0)
        s.feed(topic, objects_msg(T0 - 0.02))
        assert s.cycle_due_ns() == t0
        assert s.cycle().stamp_ns == seconds_to_ns(T0 - 0.02)
        s.set_clock(t0 + 100 * MS)
        s.feed(topic, objects_msg(T0 + 0.08))
        assert s.cycle_due_ns() is None  # stamped less than a period on: no cycle
        s.set_clock(t0 + 200 * MS)
        s.feed(topic, objects_msg(T0 + 0.48))  # a period on, but 200 ms after the last start
        assert s.cycle_due_ns() == t0 + 475 * MS
        s.set_clock(t0 + 475 * MS)
        run_cycle = s.node.run_cycle

        def late_message_first(*args, **kwargs):  # arrives after the cycle took its stamp
            s.feed(topic, objects_msg(T0 + 0.5))
            return run_cycle(*args, **kwargs)

        s.node.run_cycle = late_message_first
        res = s.cycle()
        del s.node.run_cycle
        assert res.stamp_ns == seconds_to_ns(T0 + 0.5) and len(res.predictions.actor_ids) == len(SCENE)
        assert s.cycle_due_ns() is None and s.node.trigger_idle and s.cycle() is None


# ------------------------------------------------------------------------------ validation
def test_bad_cycle_trigger_is_a_startup_error(files):
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    from tgn_ros.ros import StartupError, TgnNode

    model, map_path = files
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_for_test(12), signal_handler_options=SignalHandlerOptions.NO)
    try:
        with pytest.raises(StartupError) as info:
            TgnNode(context=ctx, parameter_overrides=[Parameter("model_path", value=model),
                                                      Parameter("map_path", value=map_path),
                                                      Parameter("cycle_trigger", value="input")])
    finally:
        rclpy.shutdown(context=ctx)
    assert str(info.value) == "parameter 'cycle_trigger': 'input' is not one of ['timer', 'objects']"


def test_node_process_with_a_bad_cycle_trigger_exits_fatal(files):
    model, map_path = files
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_for_test(13)))
    proc = subprocess.run([sys.executable, "-m", "tgn_ros.ros", "--ros-args", "-p", f"model_path:={model}",
                           "-p", f"map_path:={map_path}", "-p", "cycle_trigger:=objects_message"], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert "FATAL" in proc.stderr and "cycle_trigger" in proc.stderr and "'timer', 'objects'" in proc.stderr
    assert "Traceback" not in proc.stderr
