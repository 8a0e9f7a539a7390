"""tgn bench-latency: the figures from the probe's records (synthetic, exact), and one short real
run (node and probe processes over DDS) whose report must hold finite latencies of received
outputs."""
import json
import math
import re

import pytest

from node_helpers import make_model
from tgn_ros.bench.latency_report import Sample, every_overrun_counted, goals, no_pileup, report, run_stats

NS = 1_000_000_000
MS = 1_000_000


def _records(slow_cycle: int = 3, late_ms: float = 0.0):
    """Frames every 100 ms from t0 = 1000 s (published 1 ms after their stamp), cycles every 500 ms
    from 1000.55 s using the newest frame published >= 60 ms before the cycle, received 30 ms
    after the cycle stamp (+ ``late_ms`` in the second half); cycle ``slow_cycle`` takes 600 ms."""
    t0 = 1000 * NS
    frames = [[t0 + k * 100 * MS, t0 + k * 100 * MS + MS] for k in range(40)]
    start, end = frames[10][0], frames[39][0]
    outputs, diags = [], []
    overruns = 0
    for j in range(8):
        c = t0 + 550 * MS + j * 500 * MS
        used = max(k for k, f in enumerate(frames) if f[1] <= c - 60 * MS)
        r = c + 30 * MS + (int(late_ms * MS) if c >= (start + end) // 2 else 0)
        outputs.append({"stamp_ns": c, "received_ns": r, "source_ns": r - MS, "frame": used})
        total = 0.6 if j == slow_cycle else 0.02
        overruns += total > 0.5
        values = {"time.total": str(total), "time.inference": str(total / 2), "period": "0.5", "actors": "8",
                  "cycles": str(j + 1), "objects.messages": str(used + 1)}
        if overruns:
            values["cycle_overruns"] = str(overruns)  # the node reports a counter once it is non-zero
        diags.append({"stamp_ns": c, "received_ns": r + MS, "level": 0, "message": "", "values": values})
    return {"t0_ns": t0, "measure_start_ns": start, "end_ns": end, "period_ns": 100 * MS, "frames": frames,
            "outputs": outputs, "diagnostics": diags}


def test_run_stats_of_synthetic_records():
    rec = _records()
    samples = [Sample(1000 * NS + k * NS // 4, 10.0 + 0.1 * k, 300.0 + k, 1.0 + 0.01 * k) for k in range(20)]
    st = run_stats(64, "quiet", rec, samples)
    # cycles at 1.05, 1.55, ..., 3.55 s lie in the window [1.0, 3.9] s: 6 of the 8
    assert st.outputs == 6 == st.identified == st.predicting and st.error == ""
    assert st.rate_hz == pytest.approx(6 / 2.9) == st.predicting_hz
    assert st.from_cycle == pytest.approx([30.0] * 6)
    assert st.transport == pytest.approx([1.0] * 6)
    # the cycle at x.x50 s used the frame stamped at x.x00 s - 100 ms (the one of x.x00 s was
    # published 49 ms before the cycle, less than 60 ms): input age 150 ms, one frame behind
    assert st.input_age == pytest.approx([150.0] * 6)
    assert st.from_input == pytest.approx([180.0] * 6)
    assert st.behind == [1] * 6
    assert st.halves_input == pytest.approx((180.0, 180.0)) and st.halves_cycle == pytest.approx((30.0, 30.0))
    assert st.overruns_counted == 1 == st.overruns_seen and st.cycles_counted == 6 == st.diagnostics
    assert every_overrun_counted(st) and no_pileup(st, 100.0)
    assert st.node_cpu_pct == pytest.approx(40.0) and st.probe_cpu_pct == pytest.approx(4.0)
    assert st.actors == 8.0 and st.period_s == 0.5 and st.ticks == 6
    # stage times of /diagnostics: inference half of each cycle (the slow one 300 ms), no history
    assert sorted(st.stages["inference"]) == pytest.approx([10.0] * 5 + [300.0]) and st.stages["history"] == []
    text = report([st], {"command": "x"}, 100.0)
    assert "| 64 | quiet | timer | n/a / n/a | n/a / n/a | 10.0 / 227.5 |" in text


def test_pile_up_lost_diagnostics_and_failed_runs_are_reported():
    st = run_stats(512, "busy", _records(late_ms=150.0), [])
    assert st.halves_input == pytest.approx((180.0, 330.0))
    assert no_pileup(st, 100.0) is False and no_pileup(st, 200.0) is True
    rec = _records()
    for o in rec["outputs"][:4]:  # the first half's outputs without the input's vehicles
        o["frame"] = None
    for d in rec["diagnostics"][:4]:
        d["values"]["actors"] = "0"
    empty_start = run_stats(512, "busy", rec, [])
    assert empty_start.predicting == 3 and empty_start.predicting_hz == pytest.approx(3 / 2.9)
    assert no_pileup(empty_start, 1e9) is False
    rec = _records()
    del rec["diagnostics"][5]  # a cycle the probe did not hear about
    st2 = run_stats(512, "busy", rec, [])
    assert st2.diagnostics == 5 and st2.cycles_counted == 6 and every_overrun_counted(st2) is False
    failed = run_stats(64, "busy", None, [], "node exited with 1")
    assert failed.error == "node exited with 1" and every_overrun_counted(failed) is None
    objects = run_stats(64, "quiet", _records(), [], trigger="objects")
    rows = {g: (m, ok) for g, m, ok in goals([run_stats(64, "quiet", _records(), []), objects, st, failed], 100.0)}
    assert rows["64 vehicles, quiet, timer trigger: cycle stamp -> received p95 <= 60 ms"] == ("30.0 ms", True)
    assert rows["64 vehicles, quiet, timer trigger: input stamp -> received p95 <= 60 ms"] == ("180.0 ms", False)
    assert rows["64 vehicles, quiet, objects trigger: cycle stamp -> received p95 <= 60 ms"] == ("30.0 ms", True)
    assert rows["512 vehicles, busy, timer trigger: output rate (outputs with actors) >= 1.5 Hz"][1] is True
    assert rows["64 vehicles, busy, timer trigger: cycle stamp -> received p95 <= 60 ms"] == ("n/a ms", None)
    text = report([st, objects, failed], {"machine": "test"}, 100.0)
    assert "| 64 | busy | timer | error: node exited with 1 |" in text
    assert "| 512 | busy | timer | 6 (6) | 2.07 (2.07) |" in text and "| 64 | quiet | objects | 6 (6) |" in text


def test_traffic_plan_cache_gives_the_same_messages(tmp_path, monkeypatch):
    from tgn_ros.scene.builtin_scene import grid_map
    from tgn_ros.scene.grid_traffic import GridTraffic
    from tgn_ros.scene.map_format import save_map
    from tgn_ros.bench.ros import latency_probe
    from tgn_ros.bench.ros.latency_probe import TrafficPlan

    map_path = str(tmp_path / "grid.json.gz")
    save_map(grid_map(1, 1), map_path)
    cache = str(tmp_path / "traffic_12.json")
    computed = TrafficPlan(map_path, 12, 3, 30, 0.1, cache=cache)
    monkeypatch.setattr(latency_probe, "GridTraffic", None)  # the frames must come from the cache
    read = TrafficPlan(map_path, 12, 3, 30, 0.1, cache=cache)
    monkeypatch.setattr(latency_probe, "GridTraffic", GridTraffic)
    other = TrafficPlan(map_path, 12, 4, 30, 0.1, cache=cache)  # another seed: computed again
    assert read.lookup == computed.lookup and other.lookup != computed.lookup
    for k in (0, 17, 29):
        assert read.serialized(k, 1_800_000_000_123_456_789) == computed.serialized(k, 1_800_000_000_123_456_789)


def test_bench_latency_cycle_trigger_arguments(capsys):
    from tgn_ros.bench.latency import main

    with pytest.raises(SystemExit) as info:
        main(["--cycle-trigger", "timer,input"])
    assert info.value.code == 2
    assert "cycle triggers are a comma-separated subset of timer,objects" in capsys.readouterr().err
    assert main(["--node-param", "cycle_trigger:=objects"]) == 2
    assert "--cycle-trigger, not --node-param" in capsys.readouterr().err


def test_bench_latency_short_real_run(tmp_path):
    from tgn_ros.bench.latency import main

    model = make_model(tmp_path)
    out, logs = tmp_path / "bench_latency.md", tmp_path / "logs"
    # with one core busy (the busy loop pinned to one core): on two idle cores the timer-driven node
    # can spin on its ready timer while a cycle runs and miss ticks (results/README.md)
    rc = main(["--vehicles", "8", "--loads", "busy", "--seconds", "5", "--warmup", "3", "--model", model,
               "--report", str(out), "--logs", str(logs)])
    text = out.read_text()
    assert rc == 0, text
    for trigger in ("timer", "objects"):  # both by default, side by side
        row = next(line for line in text.splitlines() if line.startswith(f"| 8 | busy | {trigger} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        outputs, predicting = (int(v.strip("()")) for v in cells[3].split())
        rate, predicting_hz = (float(v.strip("()")) for v in cells[4].split())
        assert outputs >= 6 and predicting >= 6 and 1.5 <= predicting_hz <= rate <= 2.5  # 5 s at the node's 2 Hz
        for cell in cells[5:7]:  # cycle stamp -> received, input stamp -> received: p50 / p95 / max
            vals = [float(v) for v in cell.split("/")]
            assert all(math.isfinite(v) and 0.0 < v < 5000.0 for v in vals) and vals == sorted(vals)
        with open(logs / f"probe_8_busy_{trigger}.json") as f:
            probe = json.load(f)
        assert len(probe["frames"]) == 80 and sum(o["frame"] is not None for o in probe["outputs"]) >= outputs
        if trigger == "objects":  # the outputs carry the stamps of input frames
            sent = {f[0] for f in probe["frames"]}
            assert all(o["stamp_ns"] in sent for o in probe["outputs"])
            assert cells[7].split(" / ")[0] == "0.0"  # input age at the cycle start, p50
        assert "Traceback" not in (logs / f"node_8_busy_{trigger}.log").read_text()
        assert "Traceback" not in (logs / f"probe_8_busy_{trigger}.log").read_text()
    assert re.search(r"load average [\d.]+ [\d.]+ [\d.]+ at the start", text)
    assert "`cycle_trigger` `timer` and `objects` (a run each)" in text
