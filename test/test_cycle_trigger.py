"""cycle_trigger: the objects rule (ObjectsTrigger, pure), the node over DDS on sim time (cycle
stamp = the input's stamp, at most rate_hz cycles, deferred to the end of the period), objects
messages coalesced when newer ones wait, and the parameter's validation."""
import os
import subprocess
import sys
import time

import pytest

from node_helpers import (ROOT, SCENE, T0, Harness, diag_values, domain_for_test, make_map, make_model,
                          objects_msg, stamp_ns)
from tgn_ros.cycle_trigger import ObjectsTrigger

MS = 1_000_000
P = 500 * MS


# ------------------------------------------------------------------------------ the rule
def test_first_message_starts_a_cycle_at_once_later_ones_wait_for_the_period():
    tr = ObjectsTrigger(P)
    assert tr.idle
    assert tr.offer(stamp_ns=990 * MS, now_ns=1000 * MS) == 1000 * MS  # due now
    assert tr.offer(995 * MS, 1001 * MS) is None  # already scheduled; it takes the newer stamp
    assert tr.take(1002 * MS) == 995 * MS
    assert tr.offer(1100 * MS, 1110 * MS) is None  # a cycle runs: it schedules nothing
    assert tr.offer(1150 * MS, 1160 * MS) is None
    # the cycle ends: the next start is one period after the last one, with the newest stamp
    assert tr.finish(1200 * MS) == 1502 * MS
    assert tr.offer(1250 * MS, 1260 * MS) is None
    assert tr.take(1502 * MS) == 1250 * MS
    assert tr.finish(1510 * MS) is None and tr.idle


def test_overrun_starts_the_next_cycle_when_the_running_one_ends():
    tr = ObjectsTrigger(P)
    tr.offer(0, 0)
    assert tr.take(0) == 0
    assert tr.offer(100 * MS, 100 * MS) is None
    assert tr.finish(700 * MS) == 700 * MS  # longer than the period: at once
    assert tr.take(700 * MS) == 100 * MS
    assert tr.finish(750 * MS) is None and tr.idle


def test_idle_message_within_the_period_is_deferred_and_old_stamps_start_nothing():
    tr = ObjectsTrigger(P)
    tr.offer(1000 * MS, 1000 * MS)
    tr.take(1000 * MS)
    assert tr.finish(1050 * MS) is None
    assert tr.offer(1100 * MS, 1100 * MS) == 1500 * MS  # deferred to the end of the period
    assert tr.take(1500 * MS) == 1100 * MS and tr.finish(1520 * MS) is None
    assert tr.offer(1100 * MS, 1600 * MS) is None  # not newer than the last cycle's stamp
    assert tr.offer(1000 * MS, 1700 * MS) is None and tr.idle
    assert tr.offer(2100 * MS, 2100 * MS) == 2100 * MS


def test_clock_jumping_back_starts_afresh():
    tr = ObjectsTrigger(P)
    tr.offer(5000 * MS, 5000 * MS)
    tr.take(5000 * MS)
    tr.finish(5010 * MS)
    assert tr.offer(5100 * MS, 5100 * MS) == 5500 * MS  # scheduled in the old timeline
    # the bag loops: older stamps at an earlier node clock are cycled at once
    assert tr.offer(1000 * MS, 1000 * MS) == 1000 * MS
    assert tr.take(1000 * MS) == 1000 * MS


def test_message_added_before_the_running_cycle_reads_the_buffers_gives_it_its_stamp():
    tr = ObjectsTrigger(P)
    tr.offer(100 * MS, 100 * MS)
    assert tr.take(100 * MS) == 100 * MS
    assert tr.take_newer() is None
    tr.offer(150 * MS, 150 * MS)
    assert tr.take_newer() == 150 * MS  # the cycle's stamp now; nothing left for a next cycle
    assert tr.finish(200 * MS) is None and tr.idle
    assert tr.offer(150 * MS, 300 * MS) is None  # not newer than the cycle's stamp


def test_take_without_a_pending_stamp_runs_nothing():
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
    h = Harness({"model_path": model, "map_path": map_path, "rate_hz": 2.0, "cycle_trigger": "objects"},
                domain_for_test(11))
    try:
        yield h
    finally:
        h.close()


LAG = 37 * MS  # input stamps lag the node clock: a cycle stamped with the node clock is caught


def test_cycle_stamp_is_the_newest_input_stamp_and_rate_hz_holds(harness):
    """Objects at 20 Hz of sim time for 3 s, rate_hz 2: every cycle is stamped with the newest
    input received when it started, and the cycles start exactly one period apart (the messages
    in between start none; the cycle waits for the end of the period)."""
    h = harness
    taken = []   # stamps of the messages the node has taken, in order
    cycles = []  # (node clock at the cycle, stamp, newest stamp taken before the cycle)
    listener = lambda r: cycles.append((h.node.get_clock().now().nanoseconds, r.stamp_ns,  # noqa: E731
                                        taken[-1] if taken else None))
    h.node.cycle_listeners.append(listener)
    try:
        for k in range(61):
            t = round(T0 + 0.05 * k, 6)
            h.advance(t)
            msg = objects_msg(t, stamp=t - LAG / 1e9)
            h.publish(objects=msg)
            taken.append(stamp_ns(msg))
        h.advance(T0 + 3.5)
        h.spin_until(lambda: cycles and cycles[-1][1] == taken[-1], what="the cycle of the last input")
    finally:
        h.node.cycle_listeners.remove(listener)
    starts = [c[0] for c in cycles]
    stamps = [c[1] for c in cycles]
    assert 7 <= len(cycles) <= 8, cycles
    assert all(s in taken for s in stamps)  # the input's stamp, to the nanosecond
    assert all(s % (50 * MS) != 0 for s in stamps)  # not the node clock (a multiple of 50 ms)
    assert all(c[2] is None or c[1] >= c[2] for c in cycles)  # the newest input it had
    gaps = [b - a for a, b in zip(starts, starts[1:])]
    assert all(g >= P for g in gaps) and gaps[:-1] == [P] * (len(gaps) - 1), gaps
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
    time.sleep(0.5)  # DDS delivers them into the node's subscription queue meanwhile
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


def test_replay_session_runs_the_due_cycle_with_the_newest_input(files):
    """SimTimeSession (deterministic, no executor spinning): cycle_due_ns says when the next
    triggered cycle is due; a message the callbacks add after the cycle started but before it
    reads the buffers becomes its input and stamp, and leaves no cycle due."""
    from msg_adapters.stamps import seconds_to_ns
    from tgn_ros.node import SimTimeSession

    model, map_path = files
    with SimTimeSession({"model_path": model, "map_path": map_path, "cycle_trigger": "objects"}) as s:
        topic = s.node.objects_sub.topic_name
        t0 = seconds_to_ns(T0)
        s.set_clock(t0)
        s.feed(topic, objects_msg(T0, stamp=T0 - 0.02))
        assert s.cycle_due_ns() == t0
        assert s.cycle().stamp_ns == seconds_to_ns(T0 - 0.02)
        s.set_clock(t0 + 100 * MS)
        s.feed(topic, objects_msg(T0 + 0.1))
        assert s.cycle_due_ns() == t0 + P  # deferred to the end of the period
        s.set_clock(t0 + P)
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

    from tgn_ros.node import StartupError, TgnNode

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
    proc = subprocess.run([sys.executable, "-m", "tgn_ros.node", "--ros-args", "-p", f"model_path:={model}",
                           "-p", f"map_path:={map_path}", "-p", "cycle_trigger:=objects_message"], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1
    assert "FATAL" in proc.stderr and "cycle_trigger" in proc.stderr and "'timer', 'objects'" in proc.stderr
    assert "Traceback" not in proc.stderr
