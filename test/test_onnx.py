"""ONNX backend: ``tgn export --format onnx`` against the TorchScript model on graphs of several
sizes (one node, no edges, repeated destinations), the metadata, load errors, the Predictor's
padded path, and the node with ``inference_backend: onnx``."""
import json
import os

import numpy as np
import pytest
import torch

from node_helpers import T0, domain_for_test, lights_msg, make_map, objects_msg, ros_domain
from tgn_ros.jobs import export as export_job
from tgn_ros.model.config import pipeline_for, preset
from tgn_ros.model.export import ModelLoadError, export_model, load_model
from tgn_ros.model.onnx_export import META_KEY, example_inputs, export_onnx
from tgn_ros.model.onnx_runtime import load_onnx_model, onnx_model_path
from tgn_ros.model.registry import build_model

torch.set_num_threads(1)
pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")

RES = 2.0  # 20 x 20 rasters
TRAJ_TOL = 1e-4  # m, for paths up to TRAJ_SCALE long; longer paths: relative (float32 rounding
TRAJ_SCALE = 50.0  # m   grows with the coordinates and the 12-step rollout amplifies it)
PROB_TOL = 1e-4
# (actors, elements): one node; an element alone; no edges between two elements; the traced
# size; larger graphs (every actor pair an edge: repeated sources and destinations)
SIZES = ((1, 0), (0, 1), (0, 2), (3, 2), (2, 5), (9, 4), (24, 6))


def small(name="tgn", **kw):
    pipe = pipeline_for(preset(name), resolution=RES)
    return preset(name, pipe, hidden=16, edge_hidden=8, cnn_channels=8, **kw), pipe


def assert_outputs_match(ref, got, what=""):
    """ONNX outputs ``got`` against TorchScript's ``ref``: the same outputs (a shared rollout's
    training-only ``base_traj`` is not an ONNX output), within float32 tolerances."""
    assert set(got) == set(ref) - {"base_traj"}, what
    for k, v in ref.items():
        if k == "base_traj":
            continue
        assert got[k].shape == v.shape and got[k].dtype == torch.float32, (what, k)
        assert bool(torch.isfinite(got[k]).all()), (what, k)
        if v.numel():
            tol = TRAJ_TOL * max(1.0, float(v.abs().max()) / TRAJ_SCALE) if k in ("traj", "mode_traj") else PROB_TOL
            if k in ("edge_logits", "light_logits", "mode_logits"):
                tol = 1e-4 * max(1.0, float(v.abs().max()))  # logits: relative to their size
            diff = float((v - got[k]).abs().max())
            assert diff <= tol, f"{what} {k}: max |TorchScript - ONNX| = {diff:.3g} > {tol:g}"


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    """A small random-init TrafficGraphNet as TorchScript (``model.pt``) and ONNX (``model.onnx``
    beside it, converted from the .pt by ``tgn export --format onnx``)."""
    d = tmp_path_factory.mktemp("onnx")
    cfg, pipe = small()
    torch.manual_seed(0)
    pt = export_model(build_model(cfg), cfg, pipe, d / "model.pt", extra_meta={"manifest_hash": "h7"})
    assert export_job.main([str(pt), "--format", "onnx", "--out", str(d / "model.onnx")]) == 0
    return load_model(pt), load_onnx_model(d / "model.onnx"), d


@pytest.mark.parametrize("n_actors,n_elements", SIZES)
def test_onnx_matches_torchscript_on_graphs_of_several_sizes(pair, n_actors, n_elements):
    ts, ox, _ = pair
    x = example_inputs(ts.model_config, n_actors, n_elements, seed=11 * n_actors + n_elements)
    with torch.no_grad():
        ref = ts.module(**x)
    got = ox.module(**x)
    assert_outputs_match(ref, got, f"{n_actors}+{n_elements} nodes, {x['edge_index'].shape[1]} edges")
    assert got["traj"].shape == (n_actors + n_elements, ts.model_config.horizon, 4)


def test_repeated_destinations_are_summed(pair):
    """Many edges into one node (the aggregation's repeated indices) and parallel edges."""
    ts, ox, _ = pair
    x = example_inputs(ts.model_config, 6, 0, seed=5)
    src = torch.tensor([1, 2, 3, 4, 5, 1, 1, 0], dtype=torch.int64)
    dst = torch.tensor([0, 0, 0, 0, 0, 0, 2, 3], dtype=torch.int64)
    x["edge_index"] = torch.stack([src, dst])
    with torch.no_grad():
        ref = ts.module(**x)
    assert_outputs_match(ref, ox.module(**x), "star graph")


def test_metadata_is_the_torchscript_meta(pair):
    ts, ox, d = pair
    assert ox.model_config == ts.model_config and ox.pipeline_config == ts.pipeline_config
    assert ox.manifest_hash == "h7"
    for key in ("model_config", "pipeline_config", "history", "horizon", "dt", "raster", "class_names"):
        assert ox.meta[key] == ts.meta[key], key
    assert ox.meta["extra"]["converted_from"] == "model.pt"
    import onnx

    props = {p.key: p.value for p in onnx.load(str(d / "model.onnx")).metadata_props}
    assert json.loads(props[META_KEY]) == ox.meta


@pytest.mark.parametrize("name", ["table3_row5", "table3_row6", "table3_row8"])
def test_ablation_decoders_export(tmp_path, name):
    """Without interaction prediction (untyped decoder), the rnn and the mlp decoders."""
    cfg, pipe = small(name)
    torch.manual_seed(1)
    model = build_model(cfg).eval()
    path = export_onnx(model, cfg, pipe, tmp_path / "m.onnx")
    ox = load_onnx_model(path)
    for n_a, n_e in ((1, 0), (4, 2)):
        x = example_inputs(cfg, n_a, n_e, seed=3)
        with torch.no_grad():
            ref = model(**x)
        assert_outputs_match(ref, ox.module(**x), f"{name} {n_a}+{n_e}")
    assert not model.training


def test_predictor_runs_onnx_through_the_padded_path(pair):
    """``Predictor.run_model`` (node / edge bucket padding) gives the same outputs on both backends."""
    from tgn_ros.scene.builtin_scene import builtin_map
    from tgn_ros.predictor import Predictor

    ts, ox, _ = pair
    x = example_inputs(ts.model_config, 5, 2, seed=9)
    m = builtin_map()
    out = {}
    for name, model in (("ts", ts), ("onnx", ox)):
        p = Predictor(model, m, node_bucket=16, edge_bucket=128, torch_threads=1)
        assert p.map_encoder_precision == "float32"
        with torch.inference_mode():
            out[name] = p.run_model(x)
    assert out["onnx"]["traj"].shape[0] == 7 and out["onnx"]["edge_probs"].shape[0] == x["edge_index"].shape[1]
    assert_outputs_match(out["ts"], out["onnx"], "padded")


def test_bad_inputs_raise_value_error(pair):
    _, ox, _ = pair
    x = example_inputs(ox.model_config, 2, 1)
    with pytest.raises(ValueError, match="rasters"):
        ox.module(**dict(x, rasters=x["rasters"][:, :, :5]))
    with pytest.raises(ValueError, match="uint8"):
        ox.module(**dict(x, rasters=x["rasters"].float() / 255.0))
    with pytest.raises(ValueError, match="node_poses"):
        ox.module(**dict(x, node_poses=x["node_poses"][:1]))


def test_load_errors_name_the_file(tmp_path, pair):
    _, _, d = pair
    with pytest.raises(ModelLoadError, match="missing.onnx.*not found"):
        load_onnx_model(tmp_path / "missing.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ModelLoadError, match="junk.onnx.*not a loadable ONNX model"):
        load_onnx_model(tmp_path / "junk.onnx")
    import onnx

    proto = onnx.load(str(d / "model.onnx"))
    del proto.metadata_props[:]
    onnx.save(proto, str(tmp_path / "bare.onnx"))
    with pytest.raises(ModelLoadError, match="bare.onnx.*no tgn_ros.meta"):
        load_onnx_model(tmp_path / "bare.onnx")
    assert onnx_model_path("a/model.pt") == onnx_model_path("a/model.onnx")
    assert str(onnx_model_path("a/model.pt")).endswith(os.path.join("a", "model.onnx"))


def test_export_job_random_init_onnx_and_errors(tmp_path, capsys):
    args = ["--random-init", "--resolution", str(RES), "--set", "hidden=16", "--set", "edge_hidden=8",
            "--set", "cnn_channels=8", "--seed", "2", "--format", "onnx"]
    assert export_job.main(args + ["--out", str(tmp_path / "r.onnx")]) == 0
    assert "wrote" in capsys.readouterr().out
    ox = load_onnx_model(tmp_path / "r.onnx")
    assert ox.meta["extra"]["random_init"] is True and ox.meta["extra"]["seed"] == 2
    (tmp_path / "junk.pt").write_bytes(b"junk")
    assert export_job.main([str(tmp_path / "junk.pt"), "--format", "onnx", "--out", str(tmp_path / "x.onnx")]) == 2
    err = capsys.readouterr().err
    assert "junk.pt" in err and "neither a training checkpoint" in err
    assert not (tmp_path / "x.onnx").exists()


def test_shipped_onnx_file_is_the_shipped_model(shipped_model, tmp_path):
    """The shipped ONNX file (``tgn_ros/data/model.onnx``, what the node runs by default) is a
    conversion of the shipped TorchScript model as it is now (so ``auto`` picks it), and on
    graphs the pipeline builds (the node tests' scene; 64 vehicles on a grid map) and on a single
    node it gives the TorchScript model's outputs.

    (On random, physically meaningless inputs the two float32 implementations drift apart by up
    to ~3e-4 m over the 12-step rollout, each about as far from a float64 run: float rounding
    amplified by the recurrent decoder, not an export error.)"""
    from tgn_ros.scene.builtin_scene import builtin_map, grid_map
    from tgn_ros.scene.grid_traffic import GridTraffic
    from tgn_ros.pipeline import ScenePipeline

    from node_helpers import scene_observations

    path = shipped_model
    from tgn_ros.model.backend import load_for_backend, same_model

    ts, ox = load_model(path), load_onnx_model(onnx_model_path(path))
    cfg = ts.model_config
    assert same_model(ox.meta, ts.meta), "tgn_ros/data/model.onnx is stale: tgn export tgn_ros/data/model.pt " \
        "--format onnx --out tgn_ros/data/model.onnx"
    assert load_for_backend(path, "auto", torch.device("cpu"))[1] == "onnx"
    graphs = {"one node": example_inputs(cfg, 1, 0, seed=4)}
    p = ScenePipeline(builtin_map(), ts.pipeline_config)
    for k in range(21):
        p.add_objects(scene_observations(T0 + 0.1 * k))
    graphs["node test scene"] = p.build(T0 + 2.0)[0].to_tensors()
    gm = grid_map(2, 2)
    p = ScenePipeline(gm, ts.pipeline_config)
    traffic = GridTraffic(gm, 64, seed=1, t0=1000.0)
    for _ in range(25):
        p.add_objects(traffic.observations())
        traffic.step(0.1)
    graphs["64 vehicles"] = p.build(traffic.t - 0.1)[0].to_tensors()
    assert graphs["64 vehicles"]["edge_index"].shape[1] > 300
    for what, x in graphs.items():
        with torch.no_grad():
            ref = ts.module(**x)
        assert_outputs_match(ref, ox.module(**x), f"shipped, {what}")


# ------------------------------------------------------------------------------ node
def _node_predictions(params, domain):
    from tgn_ros.ros import SimTimeSession

    with SimTimeSession(params, domain_id=domain) as s:
        backend = s.node.params["inference_backend"]
        loaded = str(s.node.predictor.model.path)
        for k in range(21):
            t = T0 + 0.1 * k
            s.set_clock(int(round(t * 1e9)))
            s.feed("/tgn_node/input/objects", objects_msg(t))
            s.feed("/tgn_node/input/traffic_lights", lights_msg(t))
        r = s.cycle()
    assert r.predictions is not None, backend
    return r.predictions, loaded


def test_node_with_onnx_backend_predicts_what_torchscript_predicts(tmp_path):
    """The node on a tiny exported model: with no .onnx beside model_path the default backend
    (auto) runs TorchScript and inference_backend onnx stops the start-up; once the .onnx is
    exported beside it, auto runs it and publishes the TorchScript node's predictions (same
    scene, same inputs)."""
    from tgn_ros.ros import StartupError

    pt = tmp_path / "tiny.pt"
    rc = export_job.main(["--random-init", "--resolution", "4.0", "--set", "hidden=16", "--set", "edge_hidden=8",
                          "--set", "cnn_channels=8", "--out", str(pt)])
    assert rc == 0
    map_path = make_map(tmp_path)
    params = {"model_path": str(pt), "map_path": map_path}
    with pytest.raises(StartupError, match="tiny.onnx.*not found"):  # not exported yet
        _node_predictions(dict(params, inference_backend="onnx"), domain_for_test(21))
    ref, ref_path = _node_predictions(params, domain_for_test(22))  # auto: no tiny.onnx, TorchScript
    assert export_job.main([str(pt), "--format", "onnx", "--out", str(tmp_path / "tiny.onnx")]) == 0
    got, got_path = _node_predictions(params, domain_for_test(23))  # auto: the tiny.onnx beside it
    assert ref_path.endswith("tiny.pt") and got_path.endswith("tiny.onnx")
    assert got.actor_ids == ref.actor_ids and len(got.actor_ids) == 4
    assert (got.edge_src, got.edge_dst) == (ref.edge_src, ref.edge_dst) and len(got.edge_src) > 0
    assert np.abs(got.positions - ref.positions).max() <= TRAJ_TOL
    assert np.abs(got.velocities - ref.velocities).max() <= TRAJ_TOL
    assert np.abs(got.edge_probs - ref.edge_probs).max() <= PROB_TOL
    assert got.light_ids == ref.light_ids and np.abs(got.light_probs - ref.light_probs).max() <= PROB_TOL


def test_auto_backend_runs_the_onnx_file_of_the_same_model_only(pair, tmp_path):
    """``load_for_backend``: auto takes the .onnx beside the .pt when it was converted from it,
    TorchScript when there is none, when it is from another version of the model (the .pt's
    meta.json changed since) or unreadable; an .onnx path is ONNX; onnx off the CPU is an error."""
    import shutil

    from tgn_ros.model.backend import load_for_backend, same_model, stored_meta
    from tgn_ros.model.export import write_meta

    ts, ox, d = pair
    cpu = torch.device("cpu")
    m, backend, why = load_for_backend(d / "model.pt", "auto", cpu)
    assert backend == "onnx" and str(m.path).endswith("model.onnx") and "same model" in why
    assert same_model(ox.meta, stored_meta(d / "model.pt")) and not same_model(ox.meta, dict(ts.meta, dt=1.0))
    assert load_for_backend(d / "model.pt", "torchscript", cpu)[1:] == ("torchscript", "asked for")
    assert load_for_backend(d / "model.onnx", "auto", cpu)[1] == "onnx"
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(d / "model.pt", alone / "model.pt")
    m, backend, why = load_for_backend(alone / "model.pt", "auto", cpu)
    assert backend == "torchscript" and "no model.onnx" in why and str(m.path).endswith("model.pt")
    stale = tmp_path / "stale"
    stale.mkdir()
    write_meta(d / "model.pt", stale / "model.pt", {"manifest_hash": "h8"})  # e.g. recalibrated
    shutil.copy(d / "model.onnx", stale / "model.onnx")
    backend, why = load_for_backend(stale / "model.pt", "auto", cpu)[1:]
    assert backend == "torchscript" and "another model" in why
    (alone / "model.onnx").write_bytes(b"not onnx")
    backend, why = load_for_backend(alone / "model.pt", "auto", cpu)[1:]
    assert backend == "torchscript" and "not usable" in why
    with pytest.raises(ValueError, match="CPU only"):
        load_for_backend(d / "model.pt", "onnx", torch.device("cuda"))
    with pytest.raises(ValueError, match="inference_backend must be one of"):
        load_for_backend(d / "model.pt", "tensorrt", cpu)


def test_bench_node_backend_both_times_both_side_by_side(tmp_path, capsys):
    """``tgn bench-node --backend both``: a row per backend and vehicle count, and the side-by-side
    table with finite ratios (the .onnx converted for the run: none beside the model)."""
    from tgn_ros.bench.node import main

    pt = tmp_path / "tiny.pt"
    assert export_job.main(["--random-init", "--resolution", "4.0", "--set", "hidden=16", "--set", "edge_hidden=8",
                            "--set", "cnn_channels=8", "--out", str(pt)]) == 0
    out = tmp_path / "bench.md"
    with ros_domain(24):
        rc = main(["--model", str(pt), "--vehicles", "3", "--cycles", "3", "--warmup", "1", "--backend", "both",
                   "--no-replay", "--no-progress", "--out", str(out)])
    assert rc == 0
    capsys.readouterr()
    lines = out.read_text().splitlines()
    rows = [[c.strip() for c in l.strip("|").split("|")] for l in lines if l.startswith("| 3 |")]
    assert [r[1] for r in rows[:2]] == ["torchscript", "onnx"]  # the stage table, one row per backend
    side = next(r for r in rows if len(r) == 9)  # vehicles, nodes, edges, 2 x (TS, ONNX, ratio)
    for cell in (side[5], side[8]):
        assert 0 < float(cell) < 100
    assert any(l.startswith("- backend: torchscript") and "onnxruntime" in l for l in lines)
    assert not (tmp_path / "tiny.onnx").exists()
