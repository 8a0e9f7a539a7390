"""``tgn_node`` ends promptly on SIGINT: 20 start / SIGINT cycles of the node process with traffic
flowing (objects at 10 Hz from this process over DDS), each stopped at a seeded random moment
after its first cycle, both cycle triggers; every exit within ``EXIT_LIMIT_S`` with exit code 0,
and node and context are destroyed on the way out (the node leaves the ROS graph within 2 s in at
least 18 of the 20 runs: DDS announces a departure best-effort)."""
from __future__ import annotations

import random
import signal
import subprocess
import sys
import threading
import time

from node_helpers import T0, domain_for_test, make_map, make_model, objects_msg

from tgn_ros.bench.node_process import ros_env

CYCLES = 20
EXIT_LIMIT_S = 2.0


def test_twenty_sigint_exits_with_traffic_flowing(tmp_path):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    from msg_adapters.node_types import MarkerArray, MultiDOFJointTrajectory

    domain = domain_for_test(47)
    model, map_path = make_model(tmp_path), make_map(tmp_path)
    env = ros_env(domain)  # the benchmarks' child environment: own domain, localhost, this checkout
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    driver = Node("exit_driver", context=ctx)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = driver.create_publisher(MarkerArray, "/tgn_node/input/objects", qos)
    outputs = []  # the source timestamps (ns, system clock) of the paths received
    driver.create_subscription(MultiDOFJointTrajectory, "/tgn_node/output/trajectories",
                               lambda msg, info: outputs.append(info["source_timestamp"]), qos)
    stop = threading.Event()

    def traffic():
        wall0 = time.time()
        while not stop.is_set():
            t = time.time()
            pub.publish(objects_msg(T0 + (t - wall0), stamp=t))
            stop.wait(0.1)

    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(driver)
    threads = [threading.Thread(target=traffic, daemon=True), threading.Thread(target=ex.spin, daemon=True)]
    for th in threads:
        th.start()
    rng = random.Random(0)
    exits = []
    left = []  # per run: gone from the driver's graph within 2 s of the exit
    try:
        for i in range(CYCLES):
            trigger = ("timer", "objects")[i % 2]
            cmd = [sys.executable, "-m", "tgn_ros.ros", "--ros-args", "-p", f"model_path:={model}",
                   "-p", f"map_path:={map_path}", "-p", f"cycle_trigger:={trigger}",
                   "-p", "inference_backend:=torchscript"]
            n_out = len(outputs)
            launched_ns = time.time_ns()
            proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            try:
                deadline = time.monotonic() + 60.0
                # this run's first cycle: paths published after its launch (a late delivery of the
                # previous run's last ones does not count)
                while not any(t > launched_ns for t in outputs[n_out:]):
                    assert proc.poll() is None, f"run {i}: the node exited early: {proc.stderr.read()[-2000:]!r}"
                    assert time.monotonic() < deadline, f"run {i}: no cycle within 60 s"
                    time.sleep(0.02)
                time.sleep(rng.uniform(0.0, 1.0))  # somewhere in the cycle, inputs still arriving
                t_sig = time.monotonic()
                proc.send_signal(signal.SIGINT)
                try:
                    rc = proc.wait(timeout=20.0)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    rc = proc.wait()
                took = time.monotonic() - t_sig
                err = proc.stderr.read().decode(errors="replace")
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
                proc.stderr.close()
            exits.append((i, trigger, round(took, 3), rc))
            assert rc == 0 and took < EXIT_LIMIT_S, f"run {i} ({trigger}): exit after {took:.2f} s, rc {rc}: {err[-3000:]}"
            # node and context were destroyed (the participant announces its departure), not abandoned
            assert "exiting without destroying" not in err, f"run {i}: {err[-2000:]}"
            deadline = time.monotonic() + 2.0
            while "tgn_node" in driver.get_node_names() and time.monotonic() < deadline:
                time.sleep(0.02)
            left.append("tgn_node" not in driver.get_node_names())
    finally:
        stop.set()
        ex.shutdown(timeout_sec=2.0)
        for th in threads:
            th.join(2.0)
        driver.destroy_node()
        rclpy.shutdown(context=ctx)
    assert len(exits) == CYCLES
    # the departure announcement is a best-effort discovery message: one lost under load leaves the
    # node in the others' graph until its lease ends, which says nothing about the exit itself
    assert sum(left) >= CYCLES - 2, f"only {sum(left)} of {CYCLES} exits left the graph within 2 s"
    print("exits (run, trigger, s, rc):", exits)
