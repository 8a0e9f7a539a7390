"""tgn replay on the SUMO ``ci`` preset bag: output MCAP readable by rosbags with every output
topic, deterministic, --metrics with finite ADE, truncated input -> clear error + readable partial
output, --realtime paced by the wall clock."""
import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from node_helpers import make_model, ros_domain

OUTPUT_TOPICS = {
    "/tgn_node/output/trajectories": "trajectory_msgs/msg/MultiDOFJointTrajectory",
    "/tgn_node/output/interactions": "diagnostic_msgs/msg/DiagnosticArray",
    "/tgn_node/output/traffic_lights": "diagnostic_msgs/msg/DiagnosticArray",
    "/tgn_node/output/markers": "visualization_msgs/msg/MarkerArray",
    "/tgn_node/output/objects": "autoware_perception_msgs/msg/PredictedObjects",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}


@pytest.fixture(scope="module", autouse=True)
def _domain():
    # replay isolates itself (discovery off); a test domain anyway, in case that ever regresses
    with ros_domain(7):
        yield


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return make_model(tmp_path_factory.mktemp("replay_model"))


def _replay(argv):
    from tgn_ros.jobs.replay import main

    return main(list(argv) + ["--no-progress"])


def _rosbags(path):
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([Path(path)]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return types, out


def _trajectories(msgs):
    return [(t, list(m.joint_names), np.array([[[tf.translation.x, tf.translation.y] for tf in p.transforms]
                                                for p in m.points]))
            for t, m in msgs]


@pytest.fixture(scope="module")
def replayed(ci_bag, model, tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    out = d / "out.mcap"
    assert _replay([str(ci_bag), "--out", str(out), "--model", model]) == 0
    return out


def test_output_bag_opens_in_rosbags_with_every_output_topic(replayed, ci_bag):
    from msg_adapters.bag import BagReader

    types, msgs = _rosbags(replayed)
    assert types == OUTPUT_TOPICS
    counts = {t: len(v) for t, v in msgs.items()}
    assert len(set(counts.values())) == 1 and counts["/diagnostics"] >= 30  # a 20 s bag at 2 Hz
    # one cycle per 0.5 s boundary of bag time, log time = header stamp, all outputs of a cycle alike
    log = [t for t, _ in msgs["/tgn_node/output/trajectories"]]
    assert all(t % 500_000_000 == 0 for t in log) and np.all(np.diff(log) == 500_000_000)
    first_in = min(t for _, _, t in BagReader(ci_bag).messages(topics=["/tgn_node/input/objects"]))
    assert log[0] == -(-first_in // 500_000_000) * 500_000_000
    for topic, items in msgs.items():
        for t, m in items:
            header = m.header if hasattr(m, "header") else m.markers[0].header
            assert header.stamp.sec * 1_000_000_000 + header.stamp.nanosec == t, topic
            assert header.frame_id == "map"
    trajs = _trajectories(msgs["/tgn_node/output/trajectories"])
    assert any(len(ids) for _, ids, _ in trajs)
    for _, ids, pos in trajs:
        if ids:
            assert pos.shape == (12, len(ids), 2) and np.isfinite(pos).all()


def test_metrics_and_determinism(replayed, ci_bag, model, tmp_path):
    out = tmp_path / "out_metrics.mcap"
    mdir = tmp_path / "metrics"
    assert _replay([str(ci_bag), "--out", str(out), "--model", model, "--metrics", "--metrics-out", str(mdir)]) == 0
    m = json.loads((mdir / "metrics.json").read_text())
    assert m["actors_with_full_future"] > 0
    assert math.isfinite(m["ade"]) and math.isfinite(m["fde"]) and m["ade"] > 0 and m["fde"] >= 0
    assert 0.0 <= m["collision_rate"] <= 1.0
    assert m["interactions"]["count"] > 0 and 0.0 <= m["interactions"]["accuracy"] <= 1.0
    assert m["hidden_lights"]["count"] >= 0
    text = (mdir / "metrics.md").read_text()
    assert "| ADE @ 6 s (m), model / constant velocity |" in text
    cv = m["constant_velocity"]  # the baseline on the same samples
    assert math.isfinite(cv["ade"]) and cv["ade"] > 0 and 0.0 <= cv["collision_rate"] <= 1.0
    assert f"{m['ade']:.3f} / {cv['ade']:.3f}" in text
    # as fast as possible is deterministic: the same predictions as the first replay
    a = _trajectories(_rosbags(replayed)[1]["/tgn_node/output/trajectories"])
    b = _trajectories(_rosbags(out)[1]["/tgn_node/output/trajectories"])
    assert [(t, ids) for t, ids, _ in a] == [(t, ids) for t, ids, _ in b]
    for (_, _, pa), (_, _, pb) in zip(a, b):
        np.testing.assert_allclose(pa, pb, atol=1e-4)


def _rechunk(src, dst, chunk_size=2048, until_s=None):
    """Copy a bag with small chunks (so a cut loses little), optionally only its first seconds."""
    from msg_adapters.bag import BagReader, BagWriter

    reader = BagReader(src)
    t0 = None
    with BagWriter(dst, compression=None, chunk_size=chunk_size) as w:
        for topic, type_str in reader.topics().items():
            w.add_topic(topic, type_str)
        for topic, msg, t in reader.messages():
            t0 = t if t0 is None else t0
            if until_s is None or t - t0 <= until_s * 1e9:
                w.write(topic, msg, t)


def test_truncated_input_bag_gives_a_clear_error_and_a_readable_partial_output(replayed, ci_bag, model, tmp_path,
                                                                                  capsys):
    small = tmp_path / "small_chunks.mcap"
    _rechunk(ci_bag, small)
    data = small.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    out = tmp_path / "out_cut.mcap"
    map_file = str(ci_bag)[:-5] + ".map.json.gz"
    rc = _replay([str(cut), "--out", str(out), "--model", model, "--map", map_file])
    err = capsys.readouterr().err
    assert rc == 1
    assert "truncated" in err and str(cut) in err
    types, msgs = _rosbags(out)  # properly closed: rosbags opens it
    assert types == OUTPUT_TOPICS
    n = len(msgs["/diagnostics"])
    assert n >= 5  # the cycles before the cut were written ...
    assert n < len(_rosbags(replayed)[1]["/diagnostics"])  # ... and not those after it
    # and they are the same cycles as in the full replay
    full = _trajectories(_rosbags(replayed)[1]["/tgn_node/output/trajectories"])[:n]
    part = _trajectories(msgs["/tgn_node/output/trajectories"])
    assert [(t, ids) for t, ids, _ in part] == [(t, ids) for t, ids, _ in full]


def test_realtime_replay_paces_by_the_wall_clock(ci_bag, model, tmp_path):
    import time

    short = tmp_path / "short.mcap"
    _rechunk(ci_bag, short, chunk_size=1 << 20, until_s=4.0)
    for suffix in (".map.json.gz",):
        os.symlink(str(ci_bag)[:-5] + suffix, str(short)[:-5] + suffix)
    out = tmp_path / "out_rt.mcap"
    t0 = time.monotonic()
    assert _replay([str(short), "--out", str(out), "--model", model, "--realtime", "--speed", "4"]) == 0
    wall = time.monotonic() - t0
    assert wall >= 1.0  # 4 s of bag at 4x
    types, msgs = _rosbags(out)
    assert types == OUTPUT_TOPICS
    log = [t for t, _ in msgs["/tgn_node/output/trajectories"]]
    # the node's timer runs on the published sim clock: cycles at increasing sim times inside the
    # bag's span (the stamp is the sim clock when the timer callback runs, not a fixed boundary)
    assert len(log) >= 3 and np.all(np.diff(log) > 0)
    from msg_adapters.bag import BagReader

    span = [t for _, _, t in BagReader(short).messages()]
    assert min(span) <= log[0] and log[-1] <= max(span)
    assert sorted(set(len(v) for v in msgs.values())) == [len(log)]


def test_bad_arguments(tmp_path, capsys):
    assert _replay([str(tmp_path / "missing.mcap"), "--out", str(tmp_path / "o.mcap")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_replay_writes_a_foxglove_scene(replayed):
    """The Foxglove SceneUpdate file beside the output bag: one update per cycle with paths."""
    from mcap.reader import make_reader

    from tgn_ros.jobs.replay import foxglove_path

    path = foxglove_path(str(replayed))
    assert os.path.isfile(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        schemas = {s.name for s in reader.get_summary().schemas.values()}
        n = sum(1 for _ in reader.iter_messages())
    assert "foxglove.SceneUpdate" in schemas and n > 0


def _objects_stamps(bag):
    """(log time, stamp) of every objects input message of ``bag``, in log-time order."""
    from msg_adapters.bag import BagReader

    out = []
    for _, msg, t in BagReader(bag).messages(topics=["/tgn_node/input/objects"]):
        h = msg.markers[0].header if msg.markers else None
        # an empty MarkerArray has no stamp: the node takes its clock at receipt (the log time)
        out.append((t, t if h is None else h.stamp.sec * 1_000_000_000 + h.stamp.nanosec))
    return sorted(out)


def test_replay_follows_cycle_trigger_objects(ci_bag, model, tmp_path):
    """--param cycle_trigger=objects: no boundaries; a cycle runs as the objects message that
    is a period (less 5 %) after the last cycle's stamp is handed to the node, at its stamp: with
    the bag's 10 Hz objects, every fifth."""
    short = tmp_path / "short_objects.mcap"
    _rechunk(ci_bag, short, chunk_size=1 << 20, until_s=5.0)
    os.symlink(str(ci_bag)[:-5] + ".map.json.gz", str(short)[:-5] + ".map.json.gz")
    out = tmp_path / "out_objects.mcap"
    assert _replay([str(short), "--out", str(out), "--model", model, "--param", "cycle_trigger=objects"]) == 0
    types, msgs = _rosbags(out)
    assert types == OUTPUT_TOPICS
    inputs = _objects_stamps(short)
    assert len(inputs) >= 40  # 10 Hz objects
    stamps = [t for t, _ in msgs["/tgn_node/output/trajectories"]]
    assert stamps == [s for _, s in inputs[::5]]
    assert sorted(set(len(v) for v in msgs.values())) == [len(stamps)]
    trajs = _trajectories(msgs["/tgn_node/output/trajectories"])
    assert any(len(ids) for _, ids, _ in trajs)


def test_realtime_replay_with_cycle_trigger_objects(ci_bag, model, tmp_path):
    """--realtime, cycle_trigger objects: the node schedules its cycles itself (multi-threaded
    executor, DDS inputs, sim clock): every output carries an objects input stamp, the stamps a
    period (less 5 %) apart at least."""
    short = tmp_path / "short_rt_objects.mcap"
    _rechunk(ci_bag, short, chunk_size=1 << 20, until_s=4.0)
    os.symlink(str(ci_bag)[:-5] + ".map.json.gz", str(short)[:-5] + ".map.json.gz")
    out = tmp_path / "out_rt_objects.mcap"
    assert _replay([str(short), "--out", str(out), "--model", model, "--realtime", "--speed", "4",
                    "--param", "cycle_trigger=objects"]) == 0
    _, msgs = _rosbags(out)
    stamps = [t for t, _ in msgs["/tgn_node/output/trajectories"]]
    inputs = _objects_stamps(short)
    assert len(stamps) >= 3 and np.all(np.diff(stamps) >= 475_000_000)
    assert set(stamps) <= {s for _, s in inputs}
