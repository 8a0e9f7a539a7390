"""tgn bench-input-limit: the schedule of bad input, the figures from the probe's records
(synthetic, exact), the output checks, and one short real run (node and probe processes over DDS)."""
import math
import re

import numpy as np

from msg_adapters.outputs import encode_interactions, encode_light_states, encode_trajectories, serialize
from msg_adapters.output_readers import diagnostic_numbers_finite, trajectory_ids_finite
from node_helpers import make_model
from tgn_ros.bench.bad_input_schedule import NS, block_kind, frame_messages, plan_frames
from tgn_ros.scene.builtin_scene import grid_map
from tgn_ros.bench.input_limit import block_stats, main, timer_ticks
from tgn_ros.predictions import Predictions
from tgn_ros.types import LightState

MS = 1_000_000


def test_block_kinds_and_the_crowd_every_period():
    assert [block_kind(t, 2.0, 3.0, ("crowd", "burst")) for t in (0.0, 1.9, 2.0, 5.0, 8.0, 11.0, 14.0)] == \
        [None, None, "clean", "crowd", "clean", "burst", "clean"]
    m = grid_map(2, 2)
    frames = plan_frames(m, 6, ("crowd", "burst"), 1, 3.0, 2.0, 10.0, 1.0, seed=0)
    assert len(frames) == 141 and frames[-1].rel_ns == 14 * NS
    crowd_at = [f.rel_ns / NS for f in frames if f.crowd]
    assert crowd_at == [5.0, 6.0, 7.0]  # the crowd block is 5..8 s: one every second
    assert all(len(f.track_ids) == 6 for f in frames)
    corner = m.bounds()[:2]
    burst = next(f for f in frames if f.kind == "burst")
    assert [k for k, _ in frame_messages(burst, 5 * NS, corner, {})] == ["objects", "lights"] + ["objects"] * 10
    clean = frame_messages(frames[0], 5 * NS, corner, {})
    assert [k for k, _ in clean] == ["objects", "lights"]
    crowd = next(f for f in frames if f.crowd)
    assert frame_messages(crowd, 5 * NS, corner, {}, crowd=b"xx")[-1] == ("objects", b"xx")


def test_timer_ticks_from_late_cycle_starts():
    period = 500 * MS
    grid = 1000 * NS + 480 * MS  # just under one period from a multiple of it: the ticks wrap
    delays = [3, 0, 40, 7, 250, 1]
    stamps = [grid + k * period + d * MS for k, d in enumerate(delays)]
    assert timer_ticks(stamps, period) == [grid + k * period for k in range(len(delays))]
    assert timer_ticks([], period) == []


def _records():
    """Frames every 100 ms from t0 = 1000 s (warm-up 1 s, then clean 1 s, crowd 1 s); track '9' is
    missing from the output of the cycle at 2.55 s, which also has a non-finite number; cycles
    every 500 ms from 0.05 s (the one at 1.55 s starts 5 ms late), received 20 ms after their tick."""
    t0 = 1000 * NS
    frames = []
    for k in range(31):
        kind = None if k < 10 else ("clean" if k < 20 else "crowd")
        frames.append([t0 + k * 100 * MS, t0 + k * 100 * MS + MS, kind, int(k == 20),
                       ["1", "9"]])
    outputs, diags = [], []
    for j in range(6):
        c = t0 + 50 * MS + j * 500 * MS + (5 * MS if j == 3 else 0)  # cycle 3 starts 5 ms late
        outputs.append({"stamp_ns": c, "received_ns": c - (5 * MS if j == 3 else 0) + 20 * MS,
                        "ids": ["1"] if j == 5 else ["1", "9"], "finite": j != 5})
        diags.append({"stamp_ns": c, "received_ns": c + 21 * MS, "level": 0, "message": "",
                      "values": {"time.total": str(0.01 * (j + 1)), "period": "0.5", "objects.messages": str(j)}})
    diags[-1]["values"]["objects.message_too_large"] = "1"
    return {"t0_ns": t0, "end_ns": frames[-1][0], "period_ns": 100 * MS, "frames": frames, "outputs": outputs,
            "diagnostics": diags}


def test_block_stats_of_synthetic_records():
    res = block_stats(_records(), ["crowd"])
    clean, crowd = res["stats"]["clean"], res["stats"]["crowd"]
    # cycles at 0.05 s and 0.55 s: warm-up; 1.05 s and 1.555 s: clean; 2.05 s and 2.55 s: crowd
    assert np.allclose(clean.cycle_ms, [30.0, 40.0]) and np.allclose(crowd.cycle_ms, [50.0, 60.0])
    assert np.allclose(clean.late_ms + crowd.late_ms, [20.0] * 4)
    assert clean.complete == [True, True] and crowd.complete == [True, False]
    assert crowd.non_finite == 1 and clean.non_finite == 0
    assert crowd.sent == 1 and clean.sent == 0
    assert res["counters"]["objects.message_too_large"] == 1 and res["counters"]["objects.messages"] == 5
    assert res["counters"]["cycle_overruns"] == 0


def test_output_checks_read_ids_and_non_finite_numbers():
    def pred(vel_nan=False, edge_inf=False):
        vel = np.ones((2, 12, 2))
        if vel_nan:
            vel[1, 5, 0] = math.nan
        return Predictions(10.0, "map", 0.5, ["3", "4"], np.zeros((2, 12, 2)), vel, ["3"], ["4"],
                           np.array([[0.2, math.inf if edge_inf else 0.3, 0.5]]), [7], np.array([[0.1, 0.1, 0.8]]),
                           [LightState.UNKNOWN])

    assert trajectory_ids_finite(serialize(encode_trajectories(pred()))) == (["3", "4"], True)
    assert trajectory_ids_finite(serialize(encode_trajectories(pred(vel_nan=True)))) == (["3", "4"], False)
    assert diagnostic_numbers_finite(serialize(encode_interactions(pred())))
    assert not diagnostic_numbers_finite(serialize(encode_interactions(pred(edge_inf=True))))
    assert diagnostic_numbers_finite(serialize(encode_light_states(pred())))  # "GREEN", "true": not numbers


def test_bench_input_limit_short_real_run(tmp_path):
    model = make_model(tmp_path)
    out, logs = tmp_path / "limit.md", tmp_path / "logs"
    rc = main(["--vehicles", "8", "--phases", "crowd,non_finite", "--crowd", "3000", "--every", "1",
               "--block", "2", "--warmup", "3", "--model", model, "--out", str(out), "--logs", str(logs)])
    text = out.read_text()
    assert rc == 0, text
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] in ("clean", "crowd", "non_finite") and len(cells) == 7:
            rows[cells[0]] = cells
    assert set(rows) == {"clean", "crowd", "non_finite"}
    for name, cells in rows.items():
        assert int(cells[2]) >= 2, (name, cells)  # 2 s blocks at the node's 2 Hz
        vals = [float(v) for v in cells[3].split("/")]
        assert all(math.isfinite(v) and 0.0 < v < 5000.0 for v in vals)
        assert cells[6] == "0"
    assert int(rows["crowd"][1]) == 2 and int(rows["non_finite"][1]) == 20
    # each oversized message rejected whole, each non-finite car dropped and counted
    assert "objects.message_too_large 2," in text
    assert int(re.search(r"objects\.decode\.non_finite (\d+)", text).group(1)) >= 40
    assert "Traceback" not in (logs / "node.log").read_text() and "Traceback" not in (logs / "probe.log").read_text()
