"""tgn soak (input bag, RSS growth figure, report) and tgn bench-input-limit (oversized message,
report verdicts): the pieces that run without the hour-long replay or the timed run."""
import math
import os

import numpy as np
import pytest

from tgn_ros.bench.bad_input_schedule import PHASES, bad_messages, crowd_message
from tgn_ros.bench.input_limit import BlockStats
from tgn_ros.bench.input_limit import report as limit_report
from tgn_ros.ros.allocator import proc_rss_mib
from tgn_ros.bench.soak import Sample, proc_cpu_s, read_samples, report, rss_growth, write_input_bag


def test_write_input_bag_records_every_frame_on_the_input_topics(tmp_path):
    from msg_adapters.bag import BagReader
    from msg_adapters.scenario import TOPIC_LIGHTS, TOPIC_OBJECTS

    bag, map_path = str(tmp_path / "soak.mcap"), str(tmp_path / "soak.map.json.gz")
    frames = write_input_bag(bag, map_path, duration_s=1.0, vehicles=5, input_hz=10.0, elements=4, seed=0,
                             progress=False)
    assert frames == 10 and os.path.isfile(map_path)
    seen = {TOPIC_OBJECTS: [], TOPIC_LIGHTS: []}
    for topic, msg, log_ns in BagReader(bag).messages():
        seen[topic].append((log_ns, msg))
    assert len(seen[TOPIC_OBJECTS]) == len(seen[TOPIC_LIGHTS]) == 10
    stamps = [t for t, _ in seen[TOPIC_OBJECTS]]
    assert np.all(np.diff(stamps) == 100_000_000)
    adds = [m for m in seen[TOPIC_OBJECTS][0][1].markers if m.action == 0]
    assert len(adds) == 5
    assert len(seen[TOPIC_LIGHTS][0][1].markers) == 3  # one light per junction hidden


def test_rss_growth_after_the_settle_time():
    samples = [Sample(t, 400.0 + (50.0 if t < 300 else 0.01 * (t - 300)), t / 10) for t in range(0, 3610, 10)]
    g = rss_growth(samples, 300.0)
    assert math.isclose(g.settle_rss, 400.0) and math.isclose(g.growth, 33.0, rel_tol=1e-9)
    assert math.isclose(g.slope_per_h, 36.0, rel_tol=1e-6) and math.isclose(g.span_s, 3300.0)
    assert rss_growth(samples[:30], 300.0) is None
    text = report(samples, 300.0, "tgn soak --out-dir D", {"vehicles": 30, "input_hz": 10.0, "rows": 2, "cols": 2,
                                                          "elements": 16, "duration": 3600.0, "sample_s": 10.0,
                                                          "machine": "2 CPU cores", "load_start": "1",
                                                          "load_end": "1"}, 0, "replay: 1 cycles", "")
    assert "+33.00 MiB" in text and "MISS" in text and "| 60.0 |" in text


def test_read_samples_and_proc_readers(tmp_path):
    p = tmp_path / "rss.csv"
    p.write_text("t_s,rss_mib,cpu_s\n0.0,10.5,0.1\n10.0,11.0,0.2\n")
    assert read_samples(str(p)) == [Sample(0.0, 10.5, 0.1), Sample(10.0, 11.0, 0.2)]
    assert proc_rss_mib(os.getpid()) > 10.0 and proc_cpu_s(os.getpid()) > 0.0
    assert math.isnan(proc_rss_mib(2 ** 22 + 12345)) and math.isnan(proc_cpu_s(2 ** 22 + 12345))


def test_crowd_and_bad_messages():
    from msg_adapters.objects import decode_marker_objects, marker_array_length

    assert marker_array_length(crowd_message(250, 1.0, -10.0, -10.0)) == 250
    for phase in PHASES[1:]:
        msgs = bad_messages(phase, 100.0, 0.0, 0.0)
        assert msgs
        for m in msgs:
            res = decode_marker_objects(m, "map", default_stamp=100.0)
            for o in res.observations:  # each is outside what the node accepts as a valid vehicle
                bad = not all(math.isfinite(v) for v in (o.x, o.y)) or abs(o.x) > 1e8 or abs(o.y) > 1e8 \
                    or o.length > 50.0 or o.stamp <= 98.0
                assert bad, (phase, o)
    with pytest.raises(ValueError, match="unknown phase"):
        bad_messages("crowd", 1.0, 0.0, 0.0)


def test_limit_report_verdicts():
    ok = BlockStats(cycle_ms=[20.0] * 19 + [90.0], late_ms=[25.0] * 20, complete=[True] * 20, sent=4)
    slow = BlockStats(cycle_ms=[150.0] * 20, late_ms=[160.0] * 20, complete=[True] * 18 + [False] * 2, sent=4)
    meta = {k: "x" for k in ("command", "model", "vehicles", "crowd", "every", "block", "rounds", "warmup",
                             "input_hz", "threads", "node_params", "machine", "noise", "load_before",
                             "load_after")}
    good = limit_report({"stats": {"clean": ok, "crowd": ok, "burst": ok},
                         "counters": {"objects.message_too_large": 4}}, meta)
    assert good.count("PASS") == 4 and "MISS" not in good and "objects.message_too_large 4" in good
    bad = limit_report({"stats": {"clean": ok, "crowd": slow, "burst": ok}, "counters": {}}, meta)
    assert bad.count("MISS") == 2 and "150.0 ms" in bad and "90.0 %" in bad
    nf = BlockStats(cycle_ms=[20.0], late_ms=[20.0], complete=[True], non_finite=1)
    assert "| no non-finite prediction | 1 cycles | MISS |" in limit_report(
        {"stats": {"clean": ok, "non_finite": nf}, "counters": {}}, meta)
