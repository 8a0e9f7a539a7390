"""tgn_node as its own process (``python -m tgn_ros.ros --ros-args --params-file ...``), fed over
DDS from this test process, outputs checked, stopped with SIGINT: exit 0, no traceback."""
import os
import subprocess
import sys
import time

import pytest
import yaml

from node_helpers import (ROOT, SCENE, diag_values, domain_for_test, lights_msg, make_map, make_model,
                          objects_msg, stop_node_process)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("node_process")
    model, map_path = make_model(d), make_map(d)
    with open(os.path.join(ROOT, "params", "tgn_node.yaml")) as f:
        doc = yaml.safe_load(f)
    doc["/**"]["ros__parameters"]["rate_hz"] = 4.0
    params = d / "params.yaml"
    params.write_text(yaml.safe_dump(doc))
    return model, map_path, str(params)


def test_node_process_publishes_and_stops_cleanly_on_sigint(files):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions

    from msg_adapters.node_types import DiagnosticArray, MarkerArray, MultiDOFJointTrajectory

    model, map_path, params = files
    domain = domain_for_test(3)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "tgn_ros.ros", "--ros-args", "--params-file", params,
         "-p", f"model_path:={model}", "-p", f"map_path:={map_path}"],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain, signal_handler_options=SignalHandlerOptions.NO)
    node = Node("test_feeder", context=ctx)
    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    got = {"traj": [], "diag": []}
    node.create_subscription(MultiDOFJointTrajectory, "/tgn_node/output/trajectories", got["traj"].append, qos)
    node.create_subscription(DiagnosticArray, "/diagnostics",
                             lambda m: got["diag"].append(m) if m.status and m.status[0].name == "tgn_node: prediction" else None,
                             qos)
    objects_pub = node.create_publisher(MarkerArray, "/tgn_node/input/objects", qos)
    lights_pub = node.create_publisher(MarkerArray, "/tgn_node/input/traffic_lights", qos)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ids = sorted(str(s[0]) for s in SCENE)
    try:
        deadline = time.monotonic() + 60.0
        t0 = None
        # feed the scene at 10 Hz on the wall clock (the node runs on wall time here) until a
        # trajectory with every vehicle arrives
        while time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()[1][-3000:]
            if objects_pub.get_subscription_count():
                now = time.time()
                t0 = now if t0 is None else t0
                # scene time 100 s + elapsed (vehicles move consistently), stamped with the wall
                # clock: the node judges staleness against its own (wall) clock
                objects_pub.publish(objects_msg(100.0 + (now - t0), stamp=now))
                lm = lights_msg(now)
                lights_pub.publish(lm)
            end = time.monotonic() + 0.1
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.02)
            if any(sorted(t.joint_names) == ids for t in got["traj"]):
                break
        # /diagnostics of the same cycle may arrive just after the trajectories
        end = time.monotonic() + 10.0
        while not got["diag"] and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        full = [t for t in got["traj"] if sorted(t.joint_names) == ids]
        assert full, f"no trajectory with all actors; got {[list(t.joint_names) for t in got['traj']][-3:]}"
        assert len(full[-1].points) == 12 and full[-1].header.frame_id == "map"
        assert got["diag"], "no /diagnostics from the node"
        v = diag_values(got["diag"][-1])
        assert float(v["period"]) == pytest.approx(0.25)  # rate_hz 4 from the params file
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        err = stop_node_process(proc)
    assert proc.returncode == 0, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    assert "model " in err  # the start-up line names the model and map


def test_node_process_missing_model_is_fatal_and_names_the_file(tmp_path, files):
    _, map_path, _ = files
    missing = str(tmp_path / "no_such_model.pt")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_for_test(4)))
    proc = subprocess.run([sys.executable, "-m", "tgn_ros.ros", "--ros-args", "-p", f"model_path:={missing}",
                           "-p", f"map_path:={map_path}"], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 1
    assert "FATAL" in proc.stderr and missing in proc.stderr
    assert "Traceback" not in proc.stderr
