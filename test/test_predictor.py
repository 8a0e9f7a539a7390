"""Predictor: padding the graph to a node bucket leaves the real nodes' outputs unchanged."""
import dataclasses

import numpy as np
import pytest
import torch

from node_helpers import T0, make_map, make_model, scene_observations
from tgn_ros.tracking.input_checks import InputBounds
from tgn_ros.scene.map_format import load_map
from tgn_ros.model.export import load_model
from tgn_ros.predictor import Predictor, run_model


@pytest.fixture(scope="module", params=["random", "shipped"])
def predictor_and_batch(request, tmp_path_factory):
    d = tmp_path_factory.mktemp("pred")
    if request.param == "shipped":
        path = request.getfixturevalue("shipped_model")
    else:
        path = make_model(d)
    p = Predictor(load_model(path), load_map(make_map(d)), torch_threads=1, node_bucket=1, edge_bucket=1)
    for k in range(21):
        p.pipeline.add_objects(scene_observations(T0 + 0.1 * k))
    batch, _ = p.build(T0 + 2.0)
    assert batch.num_nodes > 1 and batch.num_edges > 0
    return p, batch


@pytest.mark.parametrize("nodes,edges", [(1, 1), (7, 1), (16, 1), (64, 1), (1, 128), (16, 128), (7, 5)])
def test_padding_does_not_change_outputs(predictor_and_batch, nodes, edges):
    p, batch = predictor_and_batch
    with torch.inference_mode(), torch.jit.optimized_execution(False):
        ref = p.model.module(**batch.to_tensors())
        p.node_bucket, p.edge_bucket = nodes, edges
        try:
            out = p.run_model(batch.to_tensors())
        finally:
            p.node_bucket = p.edge_bucket = 1
    n, e = batch.num_nodes, batch.num_edges
    assert out["traj"].shape[0] == n and out["light_logits"].shape[0] == n and out["edge_probs"].shape[0] == e
    for k in ref:
        np.testing.assert_allclose(out[k].numpy(), ref[k].numpy(), atol=1e-4, rtol=1e-4, err_msg=k)


def test_padded_sizes(predictor_and_batch):
    """Nodes pad up to the bucket; when only edges need padding, one node holds them."""
    p, batch = predictor_and_batch
    n, e = batch.num_nodes, batch.num_edges
    seen = []
    real = p.model

    class Spy:
        def module(self, **inputs):
            seen.append((inputs["node_types"].shape[0], inputs["edge_index"].shape[1]))
            return real.module(**inputs)

    p.model = Spy()
    try:
        with torch.inference_mode(), torch.jit.optimized_execution(False):
            for nodes, edges in [(n, e + 3), (n + 5, e + 3), (n, e), (n + 5, e)]:
                p.node_bucket, p.edge_bucket = nodes, edges
                p.run_model(batch.to_tensors())
    finally:
        p.model, p.node_bucket, p.edge_bucket = real, 1, 1
    assert seen == [(n + 1, e + 3), (n + 5, e + 3), (n, e), (n + 5, e)]


def test_predictions_with_and_without_buckets_agree(predictor_and_batch):
    p, batch = predictor_and_batch
    a = p.infer(batch, T0 + 2.0)
    p.node_bucket, p.edge_bucket = 16, 128
    try:
        b = p.infer(batch, T0 + 2.0)
    finally:
        p.node_bucket = p.edge_bucket = 1
    assert a.actor_ids == b.actor_ids
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-3)
    np.testing.assert_array_equal(a.edge_labels, b.edge_labels)


def test_bad_bucket_is_an_error(tmp_path):
    for kw in ({"node_bucket": 0}, {"edge_bucket": 0}):
        with pytest.raises(ValueError, match="bucket"):
            Predictor(load_model(make_model(tmp_path)), load_map(make_map(tmp_path)), **kw)


@pytest.mark.parametrize("nodes,edges", [(1, 1), (16, 128), (7, 5)])
def test_overrides_pass_through_the_padding(predictor_and_batch, nodes, edges):
    """``run_model`` with decode overrides: padded rows get no override, real rows the same outputs."""
    p, batch = predictor_and_batch
    x = batch.to_tensors()
    probs = torch.zeros((batch.num_edges, 3))
    probs[:, 2] = 1.0  # every edge YIELDING
    override = torch.full((batch.num_nodes,), -1, dtype=torch.int64)
    with torch.inference_mode(), torch.jit.optimized_execution(False):
        ref = p.model.module.decode(x["node_types"], x["node_poses"], x["past_states"], x["rasters"],
                                    x["edge_index"], probs, override)
        own = run_model(p.model, x)
        out = run_model(p.model, x, probs, override, node_bucket=nodes, edge_bucket=edges)
    for k in ref:
        np.testing.assert_allclose(out[k].numpy(), ref[k].numpy(), atol=1e-4, rtol=1e-4, err_msg=k)
    assert np.abs(out["traj"].numpy() - own["traj"].numpy()).max() > 1e-4  # the override took effect


def test_overrides_need_decode(predictor_and_batch):
    p, batch = predictor_and_batch

    def forward_only(**inputs):
        return p.model.module(**inputs)

    x = batch.to_tensors()
    assert run_model(forward_only, x)["traj"].shape[0] == batch.num_nodes
    with pytest.raises(ValueError, match="decode"):
        run_model(forward_only, x, edge_probs=torch.zeros((batch.num_edges, 3)))


def test_record_runner_is_the_predictor_cycle(tmp_path):
    """``predict_record`` = feed the inputs up to each cycle stamp, ``build`` + ``infer``, with the
    node's output checks (current poses of the actors, as in the graph)."""
    from tgn_ros.tracking.recording import ScenarioRecord
    from tgn_ros.evaluation.runner import cycle_stamps, predict_record

    model, map_data = load_model(make_model(tmp_path)), load_map(make_map(tmp_path))
    events = [(T0 + 0.1 * k, "objects", scene_observations(T0 + 0.1 * k)) for k in range(31)]
    record = ScenarioRecord("r", {}, map_data, events, {}, [])
    got = predict_record(record, model)
    stamps = cycle_stamps(record, 0.5)
    assert len(got) == len(stamps) == 7
    ref = Predictor(model, map_data, torch_threads=0, node_bucket=1, edge_bucket=1)
    k = 0
    for t, pred in zip(stamps, got):
        while k < len(events) and events[k][0] <= t + 1e-9:
            ref.add_objects(events[k][2])
            k += 1
        batch, _ = ref.build(float(t))
        want = ref.infer(batch, float(t))
        assert pred.actor_ids == want.actor_ids and pred.actor_ids
        np.testing.assert_array_equal(pred.positions, want.positions)
        rows = [batch.node_ids.index(a) for a in pred.actor_ids]
        np.testing.assert_array_equal(pred.current_poses, batch.node_poses[rows].astype(np.float64))
        np.testing.assert_array_equal(pred.actor_sizes, batch.actor_sizes[rows].astype(np.float64))


def test_reset_keeps_configuration_and_cumulative_counters(tmp_path):
    """``reset`` empties the buffers; ego id, configuration, input bounds and counters carry over."""
    p = Predictor(load_model(make_model(tmp_path)), load_map(make_map(tmp_path)), torch_threads=0)
    far = InputBounds.around((0.0, 0.0, 1.0, 1.0), 0.0)  # every scene vehicle lies outside
    cfg = dataclasses.replace(p.config, graph=dataclasses.replace(p.config.graph, max_actors=2))
    p.configure(cfg, far)
    p.ego_id = "1"
    p.add_objects(scene_observations(T0))
    dropped = p.counters["objects.implausible_position"]
    assert dropped == len(scene_observations(T0))
    p.configure(p.config, InputBounds())
    for k in range(21):
        p.add_objects(scene_observations(T0 + 0.1 * k))
    batch, _ = p.build(T0 + 2.0)
    assert int(batch.is_actor.sum()) == 2 and p.counters["graph.max_actors"] >= 1
    before = p.counters
    p.reset()
    assert p.counters == before  # cumulative over the reset
    assert p.ego_id == "1" and p.pipeline.builder.config.graph.max_actors == 2
    assert p.pipeline.history.bounds == InputBounds()
    empty, _ = p.build(T0 + 2.5)
    assert not empty.is_actor.any()
    p.add_objects(scene_observations(T0 + 3.0))
    assert p.counters["objects.implausible_position"] == dropped
