"""tgn bench-node (table rows, scene rules, goal arithmetic), tgn demo on the SUMO ci bag (predictions
MCAP, metrics, picture; missing defaults -> exit 2 naming the file) and tgn_ros.render."""
import json
import math

import numpy as np
import pytest

from node_helpers import ros_domain

OUTPUT_TOPICS = ("/tgn_node/output/trajectories", "/tgn_node/output/interactions",
                 "/tgn_node/output/traffic_lights", "/tgn_node/output/markers", "/diagnostics")


@pytest.fixture(scope="module", autouse=True)
def _domain():
    with ros_domain(11):
        yield


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    from tgn_ros.jobs.export import main as export_main

    path = str(tmp_path_factory.mktemp("bench_demo_model") / "tgn_fast_r1.pt")
    assert export_main(["--random-init", "--config", "tgn_fast", "--resolution", "1.0", "--out", path]) == 0
    return path


# ----------------------------------------------------------------------------- bench-node
def _cells(line):
    return [c.strip() for c in line.strip().strip("|").split("|")] if line.startswith("|") else []


def test_bench_node_writes_a_table_with_a_row_per_count(model, tmp_path, capsys):
    from tgn_ros.bench.node import main
    from tgn_ros.bench.node_measure import STAGES

    out = tmp_path / "bench.md"
    rc = main(["--model", model, "--vehicles", "4,8", "--cycles", "5", "--warmup", "2", "--threads", "1",
               "--no-replay", "--no-progress", "--out", str(out)])
    assert rc == 0
    text = out.read_text()
    assert text.strip() == capsys.readouterr().out.strip()  # what it prints is what it writes
    lines = text.splitlines()

    def table(first_cells):
        """Rows (cells) of the Markdown table whose header starts with ``first_cells``."""
        start = next(i for i, l in enumerate(lines) if _cells(l)[:len(first_cells)] == first_cells)
        rows = []
        for l in lines[start + 2:]:
            if not l.startswith("|"):
                break
            rows.append(_cells(l))
        return _cells(lines[start]), rows

    head, rows = table(["vehicles", "nodes"])
    assert head == ["vehicles", "nodes", "edges", *STAGES, "feed", "RSS MB"]
    assert [r[0] for r in rows] == ["4", "8"]
    for cells in rows:
        n = int(cells[0])
        actors = int(cells[1].split("(")[1].split("+")[0])
        assert actors == n  # every vehicle of the scene is an actor in every measured cycle
        assert int(cells[2]) >= actors * (actors - 1)  # all actor pairs are edges
        total_p50 = float(cells[3 + STAGES.index("total")].split("/")[0])
        infer_p50 = float(cells[3 + STAGES.index("inference")].split("/")[0])
        assert 0 < infer_p50 < total_p50
    enc_head, enc = table(["vehicles", "edges", "GOING/YIELDING"])
    assert enc_head[3] == "labels"  # the interaction labels per cycle: p50 / p95 ms
    assert all(float(r[3].split(" / ")[0]) <= float(r[3].split(" / ")[1]) for r in enc)
    # cells "objects / cdr" ms per output
    assert [r[0] for r in enc] == ["4", "8"] and all(float(v) >= 0 for r in enc for c in r[3:] for v in c.split(" / "))
    assert all(len(c.split(" / ")) == 2 for r in enc for c in r[3:])
    _, warm = table(["vehicles", "start-up s"])
    assert [r[0] for r in warm] == ["4", "8"] and all(len(r[3].split(",")) == 2 for r in warm)  # --warmup 2
    assert any(l.startswith("| peak RSS <= 1.5 GB |") and ("PASS" in l or "MISS" in l) for l in lines)
    assert any("replay >= 20x real time | skipped" in l for l in lines)
    assert any("64 vehicles + 16 elements" in l and "not measured" in l for l in lines)
    assert any("| 64 vehicles: interaction labels p50 <= 2 ms per cycle | not measured" in l for l in lines)
    assert any("| 128 vehicles: total p95 <= 30 ms | not measured (needs --vehicles 128) |" in l for l in lines)
    assert any("256 vehicles + 32 elements: total p95 <= 50 ms | not measured" in l for l in lines)


def test_bench_replay_speed_on_the_ci_bag(ci_bag, model, tmp_path):
    from tgn_ros.bench.node_measure import measure_replay

    res = measure_replay(str(ci_bag), model, 1, str(tmp_path))
    assert not res["error"] and res["cycles"] > 0 and res["messages"] > 0
    assert res["duration_s"] > 0 and math.isfinite(res["speed"]) and res["speed"] > 0


def test_grid_traffic_lights_cycle_and_vehicles_stop_at_red():
    from tgn_ros.scene.builtin_scene import grid_map
    from tgn_ros.scene.grid_traffic import GridTraffic, grid_for_elements
    from tgn_ros.types import LightState

    assert grid_for_elements(16) == (2, 2) and grid_for_elements(4) == (1, 1) and grid_for_elements(17) == (2, 3)
    gm = grid_map(1, 1)
    tr = GridTraffic(gm, 6, seed=3)
    # junction 0 (offset 0): east/west green for 20 s, yellow 3 s, then north/south green 20 s, yellow 3 s
    assert tr.light_states(0.0) == {1: 2, 2: 0, 3: 2, 4: 0}
    assert tr.light_states(21.0) == {1: 1, 2: 0, 3: 1, 4: 0}
    assert tr.light_states(25.0) == {1: 0, 2: 2, 3: 0, 4: 2}
    assert tr.light_states(44.0) == {1: 0, 2: 1, 3: 0, 4: 1}
    # the input leaves out the south-bound approach (light 4) of the junction
    assert tr.visible_lights(21.0) == {1: LightState.YELLOW, 2: LightState.RED, 3: LightState.YELLOW}
    # the first four vehicles start on the four controlled approaches
    assert sorted(tr.lane_light[tr.vehicles[k].lane] for k in range(4)) == [1, 2, 3, 4]
    red_lanes = {lane for lane, lid in tr.lane_light.items() if lid in (2, 4)}
    dt = 0.1
    for _ in range(150):  # 15 s: lights 2 and 4 stay red throughout
        tr.step(dt)
        assert len(tr.vehicles) == 6
        for v in tr.vehicles:
            assert 0.0 <= v.s <= tr.length[v.lane] + 1e-9
            if v.lane in red_lanes:
                assert v.s <= tr.length[v.lane] - 1.0 + 1e-9  # never past the stop line
    stopped = [v for v in tr.vehicles if v.lane in red_lanes]
    assert stopped and all(v.v == 0.0 for v in stopped if v.s >= tr.length[v.lane] - 1.0 - 1e-9)
    # poses lie on the lane centrelines
    for (tid, x, y, yaw), v in zip(tr.poses(), tr.vehicles):
        d = np.hypot(*(tr.lanes[v.lane].centerline - [x, y]).T)
        assert d.min() < 10.0 + 1e-6  # centreline vertices are <= 10 m apart


def test_grid_traffic_pedestrians_walk_on_the_sidewalks_beside_the_same_vehicles():
    from tgn_ros.scene.builtin_scene import grid_map
    from tgn_ros.scene.grid_traffic import GridTraffic

    gm = grid_map(2, 2)
    plain, walked = GridTraffic(gm, 8, seed=5), GridTraffic(gm, 8, seed=5, n_pedestrians=6)
    dt = 0.5
    before = {o.track_id: o for o in walked.observations() if o.object_class == "pedestrian"}
    for _ in range(20):
        plain.step(dt)
        walked.step(dt)
        assert walked.poses() == plain.poses()  # the vehicles do not change with the pedestrians
        peds = [o for o in walked.observations() if o.object_class == "pedestrian"]
        assert sorted(int(o.track_id) for o in peds) == list(range(5_000_001, 5_000_007))
        for o in peds:
            step = math.hypot(o.x - before[o.track_id].x, o.y - before[o.track_id].y)
            assert step <= 1.6 * dt + 1e-9  # walking speed (less where it turned back at a lane end)
            before[o.track_id] = o
    for p, (tid, x, y, yaw) in zip(walked.pedestrians, walked.pedestrian_poses()):
        d = np.hypot(*(walked.lanes[p.lane].centerline - [x, y]).T)
        assert d.min() >= GridTraffic.SIDEWALK - 1e-6  # beside its lane, not on it
        assert abs(math.sin(yaw)) + abs(math.cos(yaw)) > 0.99  # a finite heading along the sidewalk


def test_loglog_slope_is_the_exponent():
    from tgn_ros.bench.node_report import loglog_slope

    assert loglog_slope([10, 20, 40], [1.0, 2.0, 4.0]) == pytest.approx(1.0)
    assert loglog_slope([10, 20], [1.0, 4.0]) == pytest.approx(2.0)
    assert math.isnan(loglog_slope([10, 10], [1.0, 2.0]))


def test_display_path_names_files_below_the_working_directory_relative(tmp_path, monkeypatch):
    """The one path rule of the bench-node / bench-latency reports and the replay metrics."""
    from tgn_ros.paths import display_path

    monkeypatch.chdir(tmp_path)
    assert display_path(str(tmp_path / "data" / "model.pt")) == "data/model.pt"
    outside = str(tmp_path.parent / "elsewhere.mcap")
    assert display_path(outside) == outside
    for given in ("./m.pt", "a/../m.pt", "../m.pt", "(shipped)", ""):
        assert display_path(given) == given  # relative paths as the user gave them


# ----------------------------------------------------------------------------- demo
def test_demo_on_the_ci_bag_writes_predictions_metrics_and_picture(ci_bag, model, tmp_path, capsys):
    from msg_adapters.bag import BagReader
    from tgn_ros.jobs.demo import main

    out = tmp_path / "demo"
    assert main(["--model", model, "--bag", str(ci_bag), "--out", str(out), "--no-gif", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    bag = out / "demo_predictions.mcap"
    reader = BagReader(str(bag))
    assert set(OUTPUT_TOPICS) <= set(reader.topics())
    counts, actors = {}, 0
    for topic, msg, _ in reader.messages():
        counts[topic] = counts.get(topic, 0) + 1
        if topic == OUTPUT_TOPICS[0]:
            actors += len(msg.joint_names)
    assert actors > 0
    assert len({counts[t] for t in OUTPUT_TOPICS}) == 1 and counts["/diagnostics"] >= 30  # 20 s at 2 Hz
    m = json.loads((out / "metrics.json").read_text())
    assert m["cycles"] == counts["/diagnostics"] and m["ade"] is not None and m["ade"] > 0
    assert (out / "metrics.md").read_text().startswith("# Replay metrics")
    png = out / "demo.png"
    assert png.stat().st_size > 10_000
    assert not (out / "demo.gif").exists()
    for path in (bag, out / "metrics.md", png):
        assert str(path) in printed  # it says where the files are


def test_demo_missing_files_exit_2_naming_them(tmp_path, monkeypatch, capsys, model):
    import tgn_ros.paths as paths
    from tgn_ros.jobs.demo import main

    missing = tmp_path / "nope.mcap"
    assert main(["--model", model, "--bag", str(missing), "--out", str(tmp_path / "o")]) == 2
    assert str(missing) in capsys.readouterr().err
    # the defaults are package data: with an empty package data folder the first missing one is named
    monkeypatch.setattr(paths, "package_data_path", lambda name: str(tmp_path / "data" / name))
    assert main(["--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "shipped default model" in err and str(tmp_path / "data" / "model.pt") in err
    assert main(["--model", model, "--out", str(tmp_path / "o")]) == 2
    assert str(tmp_path / "data" / "demo.mcap") in capsys.readouterr().err


# ----------------------------------------------------------------------------- render
def _predictions(edge_label: int, hidden_light: bool = True):
    from tgn_ros.predictions import Predictions
    from tgn_ros.types import LightState

    t = np.arange(1, 13)[:, None] * 0.5
    pos = np.stack([np.hstack([-20 + 8 * t, np.full_like(t, -1.75)]),      # "1" eastbound at 8 m/s
                    np.hstack([np.full_like(t, 1.75), -20 + 6 * t])])     # "2" northbound at 6 m/s
    vel = np.stack([np.tile([8.0, 0.0], (12, 1)), np.tile([0.0, 6.0], (12, 1))])
    probs = np.eye(3)[[edge_label, {0: 0, 1: 2, 2: 1}[edge_label]]]  # 1 -> 2 and the reverse 2 -> 1
    return Predictions(stamp=100.0, frame_id="map", dt=0.5, actor_ids=["1", "2"], positions=pos, velocities=vel,
                       edge_src=["1", "2"], edge_dst=["2", "1"], edge_probs=probs, light_ids=[1, 2],
                       light_probs=np.array([[0.1, 0.1, 0.8], [0.7, 0.2, 0.1]]),
                       light_input=[LightState.GREEN, LightState.UNKNOWN if hidden_light else LightState.RED])


def _colour_pixels(png, rgb, tol=90):
    import matplotlib.image as mpimg

    img = (mpimg.imread(png)[..., :3] * 255).astype(int)
    return int((np.abs(img - np.array(rgb)).sum(axis=-1) < tol).sum()), img.shape


def test_render_png_size_and_interaction_arrows(tmp_path):
    from tgn_ros.scene.builtin_scene import builtin_map
    from tgn_ros.render.predictions import render_predictions_png

    m = builtin_map()
    now = {"1": (-20.0, -1.75, 0.0), "2": (1.75, -20.0, math.pi / 2, 4.8, 2.0)}
    truth = {"1": _predictions(1).positions[0] + [0, 0.5], "2": np.full((12, 2), np.nan)}
    going = tmp_path / "going.png"
    ignoring = tmp_path / "ignoring.png"
    assert render_predictions_png(m, _predictions(1), str(going), truth=truth, actors_now=now, title="t") == str(going)
    render_predictions_png(m, _predictions(0), str(ignoring), truth=truth, actors_now=now, title="t")
    n_going, shape = _colour_pixels(str(going), (44, 160, 44))     # tab:green arrows (+ legend)
    n_ign, shape2 = _colour_pixels(str(ignoring), (44, 160, 44))
    assert shape == shape2 == (900, 900, 3)
    assert n_going > n_ign + 150  # the GOING arrow is drawn, IGNORING edges are not
    n_red_going, _ = _colour_pixels(str(going), (214, 39, 40))   # tab:red: the reverse YIELDING edge
    n_red_ign, _ = _colour_pixels(str(ignoring), (214, 39, 40))
    assert n_red_going > n_red_ign + 150
    # without actors_now / truth it still draws (actors from the predictions), other size
    small = tmp_path / "small.png"
    render_predictions_png(m, _predictions(2, hidden_light=False), str(small), size_px=(400, 300))
    assert _colour_pixels(str(small), (0, 0, 0))[1] == (300, 400, 3)


def test_view_box_is_square_around_the_points_with_margin():
    from tgn_ros.render.predictions import view_box

    assert view_box([np.array([[0.0, 0.0], [100.0, 20.0]])]) == pytest.approx((-15, 115, -55, 75))
    assert view_box([np.array([[5.0, 5.0]])]) == pytest.approx((-15, 25, -15, 25))  # >= 40 m across
    assert view_box([np.array([[np.nan, 1.0]]), np.array([[0.0, 0.0]])]) == pytest.approx((-20, 20, -20, 20))


def test_render_gif_frames(tmp_path):
    from PIL import Image

    from tgn_ros.scene.builtin_scene import builtin_map
    from tgn_ros.render.predictions import RenderFrame, render_replay_gif

    frames = [RenderFrame(_predictions(k % 3), title=f"frame {k}", time_origin=100.0) for k in range(3)]
    out = tmp_path / "r.gif"
    assert render_replay_gif(frames, str(out), fps=2, map_data=builtin_map(), size_px=(320, 240))
    im = Image.open(out)
    assert im.n_frames == 3 and im.size == (320, 240) and im.info["duration"] == 500
    assert not render_replay_gif([], str(tmp_path / "none.gif"), map_data=builtin_map())
    assert not (tmp_path / "none.gif").exists()


def test_pick_cycle_prefers_interactions_then_actors_with_full_future():
    from tgn_ros.jobs.demo import interaction_count, pick_cycle
    from tgn_ros.predictions import Predictions

    a = _predictions(1)                      # 2 actors, 2 non-IGNORING edges
    b = _predictions(0)                      # 2 actors, 0
    late = _predictions(1)
    late.stamp = 200.0                       # its 6 s future is past the end of the truth
    empty = Predictions.empty(50.0)
    assert interaction_count(a) == 2 and interaction_count(b) == 0
    assert pick_cycle([b, a, late], last_truth_stamp=110.0) == 1
    assert pick_cycle([b, late], last_truth_stamp=110.0) == 0
    assert pick_cycle([late], last_truth_stamp=110.0) == 0  # no cycle with a full future: best of all
    assert pick_cycle([empty], last_truth_stamp=110.0) == -1
