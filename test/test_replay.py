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


def _true_tracks(msgs):
    """Track id -> (stamps (K,) s, xy (K, 2), yaw (K,), size (K, 2)) of the bag's objects input,
    read with rosbags (not the node's decoders)."""
    raw = {}
    for _, m in msgs["/tgn_node/input/objects"]:
        for mk in m.markers:
            q = mk.pose.orientation
            yaw = math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))
            raw.setdefault(str(mk.id), []).append((mk.header.stamp.sec + mk.header.stamp.nanosec * 1e-9,
                                                   mk.pose.position.x, mk.pose.position.y, yaw, mk.scale.x, mk.scale.y))
    out = {}
    for tid, rows in raw.items():
        a = np.array(sorted(rows))
        out[tid] = a[:, 0], a[:, 1:3], a[:, 3], a[:, 4:6]
    return out


def _true_at(track, t):
    """(2,) true position of ``track`` at ``t`` (linear between samples), or None outside its span."""
    st, xy = track[0], track[1]
    if not st[0] - 1e-6 <= t <= st[-1] + 1e-6:
        return None
    return np.array([np.interp(t, st, xy[:, 0]), np.interp(t, st, xy[:, 1])])


def _metrics_by_hand(inputs, outputs):
    """The figures ``tgn replay --metrics`` reports, computed here from the input bag and the
    published outputs (both read with rosbags): per cycle, every published actor whose true
    position exists at each of the 12 horizon steps (dt 0.5 s) is scored; ADE = mean of the
    per-actor mean displacement, FDE = mean final displacement; constant velocity from the true
    positions at t and t - 0.5 s (zero velocity where t - 0.5 s is not observed); the collision
    inputs (positions, sizes, yaw, cycle index, scored) of both; hidden lights: published lights
    marked ``inferred`` whose true state (latest ground-truth message at or before t) is known."""
    from tgn_ros.metrics import collision_rate

    tracks = _true_tracks(inputs)
    rows = {"model": [], "cv": []}
    coll = {"model": [], "cv": [], "size": [], "yaw": [], "scene": [], "scored": []}
    for c, (t_ns, ids, pos) in enumerate(_trajectories(outputs["/tgn_node/output/trajectories"])):
        t = t_ns * 1e-9
        for i, tid in enumerate(ids):
            tr = tracks[tid]
            p0 = _true_at(tr, t)
            p1 = _true_at(tr, t - 0.5)
            p1 = p0 if p1 is None else p1
            cv = p0 + np.arange(1, 13)[:, None] * (p0 - p1)
            fut = [_true_at(tr, t + 0.5 * k) for k in range(1, 13)]
            scored = all(f is not None for f in fut)
            last = int(np.searchsorted(tr[0], t + 1e-9, side="right")) - 1
            coll["model"].append(pos[:, i])
            coll["cv"].append(cv)
            coll["size"].append(tr[3][last])
            coll["yaw"].append(tr[2][last])
            coll["scene"].append(c)
            coll["scored"].append(scored)
            if scored:
                err = {k: np.hypot(*(p - np.array(fut)).T) for k, p in (("model", pos[:, i]), ("cv", cv))}
                for k, e in err.items():
                    rows[k].append((e.mean(), e[-1]))
    truth = [(t, {mk.id: mk.text for mk in m.markers}) for t, m in inputs["/ground_truth/traffic_lights"]]
    hidden = []
    for t, m in outputs["/tgn_node/output/traffic_lights"]:
        known = [states for ts, states in truth if ts <= t]
        for st in m.status:
            values = {kv.key: kv.value for kv in st.values}
            true_state = known[-1].get(int(st.name.split(":")[1])) if known else None
            if values["inferred"] == "true" and true_state not in (None, "UNKNOWN"):
                hidden.append(st.message == true_state)
    out = {"samples": len(coll["scene"]), "scored": len(rows["model"]), "hidden": len(hidden),
           "hidden_correct": sum(hidden)}
    scored = np.array(coll["scored"])
    for k in ("model", "cv"):
        e = np.array(rows[k])
        out[k] = {"ade": e[:, 0].mean(), "fde": e[:, 1].mean(),
                  "collision_rate": collision_rate(np.array(coll[k]), np.array(coll["size"]), coll["scene"],
                                                   yaw0=np.array(coll["yaw"]), valid=scored)}
    return out


def test_metrics_and_determinism(replayed, ci_bag, model, tmp_path):
    out = tmp_path / "out_metrics.mcap"
    mdir = tmp_path / "metrics"
    assert _replay([str(ci_bag), "--out", str(out), "--model", model, "--metrics", "--metrics-out", str(mdir)]) == 0
    m = json.loads((mdir / "metrics.json").read_text())
    hand = _metrics_by_hand(_rosbags(ci_bag)[1], _rosbags(out)[1])
    assert m["cycles"] == 40  # the 20 s ci bag at 2 Hz
    assert m["actor_samples"] == hand["samples"] and m["actors_with_full_future"] == hand["scored"] > 0
    # the same figures: stamps near 1e9 s hold 2.4e-7 s in float64, so the true positions here
    # and in the metrics differ by up to speed x 2.4e-7 s (< 1e-5 m); the collision counts are equal
    cv = m["constant_velocity"]  # the baseline on the same samples
    for got, want in ((m, hand["model"]), (cv, hand["cv"])):
        for key in ("ade", "fde"):
            assert got[key] == pytest.approx(want[key], rel=0, abs=1e-5), key
        assert got["collision_rate"] * hand["scored"] == pytest.approx(want["collision_rate"] * hand["scored"])
    assert cv["ade"] > 0 and 0 < hand["cv"]["collision_rate"] < 1  # the ci scene has close traffic
    inter = m["interactions"]
    assert inter["count"] == sum(map(sum, inter["confusion"])) > 0
    assert inter["accuracy"] == pytest.approx(sum(inter["confusion"][k][k] for k in range(3)) / inter["count"])
    assert m["hidden_lights"]["count"] == hand["hidden"] > 0
    assert m["hidden_lights"]["accuracy"] == pytest.approx(hand["hidden_correct"] / hand["hidden"])
    text = (mdir / "metrics.md").read_text()
    assert "| ADE @ 6 s (m), model / constant velocity |" in text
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
