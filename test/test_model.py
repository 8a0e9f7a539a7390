"""Model package: scripted == eager, edge features by hand, overrides, ablation flags, losses,
overfitting a tiny batch, postprocessing to the map frame by hand."""
import math
import time

import numpy as np
import pytest
import torch

from tgn_ros.geometry import node_to_map_vectors
from tgn_ros.scene.graph_batch import GraphBatch
from tgn_ros.model import losses
from tgn_ros.model.blocks import (GNNBlock, TypedEdgeModel, TypedGNNBlock, aggregate, edge_features, edge_frames,
                                  step_block, step_block_nodes)
from tgn_ros.model.config import MODEL_KINDS, PRESETS, ModelConfig, check_pipeline, pipeline_for, preset
from tgn_ros.model.encoders import conv_output_size
from tgn_ros.model.postprocess import to_predictions
from tgn_ros.model.registry import MODELS, build_model
from tgn_ros.model.tgn import force_interaction
from tgn_ros.types import Interaction, LightState, NodeType

torch.set_num_threads(1)
pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")
HW = 16
SMALL = dict(raster_height=HW, raster_width=HW, hidden=32, edge_hidden=32)


def small(name="tgn", **kw):
    return preset(name, **{**SMALL, **kw})


def make_inputs(n_actors, n_elements, edges=True, channels=7, hw=HW, seed=0):
    """Synthetic model inputs: actors spread over 30 m, elements = red lights, all actor pairs
    connected plus element <-> actor edges when ``edges``."""
    g = torch.Generator().manual_seed(seed)
    n = n_actors + n_elements
    types = torch.zeros(n, 7)
    types[:n_actors, NodeType.VEHICLE] = 1
    types[n_actors:, NodeType.RED_LIGHT] = 1
    poses = torch.cat([torch.rand(n, 2, generator=g) * 30, (torch.rand(n, 1, generator=g) - 0.5) * 6], 1)
    past = torch.zeros(n, 5, 6)
    vel = torch.rand(n_actors, 1, generator=g) * 10
    t = torch.arange(-4, 1, dtype=torch.float32).reshape(1, 5)
    past[:n_actors, :, 1] = vel * t * 0.5
    past[:n_actors, :, 3] = vel
    past[:n_actors, :, 0] = torch.randn(n_actors, 5, generator=g) * 0.1
    past[..., 4:] = 1
    rasters = (torch.rand(n, channels, hw, hw, generator=g) > 0.8).to(torch.uint8) * 255
    pairs = []
    if edges:
        pairs = [(i, j) for i in range(n_actors) for j in range(n_actors) if i != j]
        for k in range(n_actors, n):
            for a in range(min(n_actors, 2)):
                pairs += [(k, a), (a, k)]
    ei = torch.tensor(pairs, dtype=torch.int64).reshape(-1, 2).t().contiguous()
    return {"node_types": types, "node_poses": poses, "past_states": past, "rasters": rasters, "edge_index": ei}


GRAPHS = [(1, 0, False), (3, 2, False), (4, 2, True), (2, 0, True)]
SCRIPT_CASES = {
    "tgn_recgraph": small(),
    "tgn_rnn": small(decoder="rnn"),
    "tgn_mlp": small(decoder="mlp"),
    "row1_no_light": small("table3_row1"),
    "row2_elements_raster": small("table3_row2"),
    "row3_no_velocity": small("table3_row3"),
    "row4_no_edge_velocity": small("table3_row4"),
    "row5_untyped": small("table3_row5"),
    "row5b_no_types": small("table3_row5b"),
    "tgn_detach": small(detach_edge_probs=True),
    "row9_mlp_no_ip": small("table3_row9"),
    "rasternet": small("rasternet"),
    "spagnn": small("spagnn"),
    "constvel": small("constvel"),
}


@pytest.mark.parametrize("name", list(SCRIPT_CASES))
def test_scripted_matches_eager(name):
    cfg = SCRIPT_CASES[name]
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    scripted = torch.jit.script(model)
    for n_a, n_e, edges in GRAPHS:
        x = make_inputs(n_a, n_e, edges, channels=cfg.raster_channels)
        n, e = n_a + n_e, x["edge_index"].shape[1]
        with torch.no_grad():
            a = model(**x)
            b = scripted(**x)
            probs = torch.softmax(torch.randn(e, 3), 1)
            over = torch.full((n,), -1, dtype=torch.int64)
            c = model.decode(*x.values(), probs, over)
            d = scripted.decode(*x.values(), probs, over)
        assert set(a) == {"traj", "edge_logits", "edge_probs", "light_logits"}
        assert a["traj"].shape == (n, cfg.horizon, 4)
        assert a["edge_logits"].shape == (e, 3) and a["edge_probs"].shape == (e, 3)
        assert a["light_logits"].shape == (n, 3)
        for k in a:
            assert torch.isfinite(a[k]).all(), (name, k)
            torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-5)
            torch.testing.assert_close(c[k], d[k], rtol=1e-5, atol=1e-5)


def test_empty_graph_runs():
    cfg = small()
    model = torch.jit.script(build_model(cfg).eval())
    out = model(**make_inputs(0, 0, False))
    assert out["traj"].shape == (0, 12, 4) and out["edge_probs"].shape == (0, 3)


def test_edge_features_hand_case():
    # A at (0,0) heading north, current node-frame position (0, 2) (2 m ahead), 5 m/s forward;
    # B at (10,0) heading east, at rest.  B frame: y_hat = (1,0) east, x_hat = (0,-1) south.
    poses = torch.tensor([[0.0, 0.0, math.pi / 2], [10.0, 0.0, 0.0]])
    states = torch.tensor([[0.0, 2.0, 0.0, 5.0], [0.0, 0.0, 0.0, 0.0]])
    ei = torch.tensor([[0, 1], [1, 0]])  # A->B, B->A
    f = edge_features(poses, states, ei, 1.0, 1.0, True)
    # A in B's frame: map offset (0,2)-(10,0) = (-10,2): x = (0,-1).(-10,2) = -2, y = (1,0).(-10,2) = -10
    # A's velocity (0,5) map: x = -5 (moving to B's left), y = 0
    torch.testing.assert_close(f[0], torch.tensor([-2.0, -10.0, -5.0, 0.0]))
    # B in A's frame: A x_hat = (1,0), y_hat = (0,1): offset (10,-2) -> (10,-2); rel vel (0,-5) -> (0,-5)
    torch.testing.assert_close(f[1], torch.tensor([10.0, -2.0, 0.0, -5.0]))
    # scaling and the position-only variant
    torch.testing.assert_close(edge_features(poses, states, ei, 10.0, 5.0, False), torch.tensor([[-0.2, -1.0], [1.0, -0.2]]))
    torch.testing.assert_close(edge_features(poses, states, ei, 10.0, 5.0, True)[0], torch.tensor([-0.2, -1.0, -1.0, 0.0]))


def test_frame_rotation_matches_geometry():
    rng = np.random.default_rng(1)
    v, h = rng.normal(size=(6, 2)), rng.uniform(-3, 3, size=6)
    poses = torch.tensor(np.c_[rng.normal(size=(6, 2)), h])
    fr = edge_frames(poses, torch.tensor([[0, 1, 2, 3, 4, 5], [0, 1, 2, 3, 4, 5]]), 1.0, 1.0)
    got = torch.tensor(v).unsqueeze(1).bmm(fr.rot_t).squeeze(1)  # node frame -> map, row form
    np.testing.assert_allclose(got.numpy(), node_to_map_vectors(v, h), atol=1e-12)
    back = got.unsqueeze(1).bmm(fr.rot_dst).squeeze(1)  # map -> (destination) node frame
    np.testing.assert_allclose(back.numpy(), v, atol=1e-12)


# ------------------------------------------------------------------ reference definitions
def typed_edge_reference(edge, e, h, src, dst, probs):
    """Paper eq. 5 by definition: sum_p probs[:, p] * EdgeModel_p(e, h_src, h_dst) -> (E, He)."""
    return sum(probs[:, p:p + 1] * m(e, h, src, dst) for p, m in enumerate(edge.models))


def block_reference(block, e, h, src, dst, probs):
    """One GNN block by definition (eq. 2-3, typed eq. 5-6): edge update, sum aggregation of
    the new edge embeddings, node update -> (e' (E, He), h' (N, H))."""
    if isinstance(block.edge, TypedEdgeModel):
        e_new = typed_edge_reference(block.edge, e, h, src, dst, probs)
    else:
        e_new = block.edge(e, h, src, dst)
    return e_new, block.node(h, aggregate(e_new, dst, h.shape[0]))


def _reference_rollout(dec, h, s0, poses, ei, probs, is_element, use_velocity, pos_scale, vel_scale, dt):
    """RecurrentGraphDecoder by the paper's per-step definition: edge features from the current
    states (elements at s0), every block by ``block_reference``, GRU, head, the state update
    of the decoders module docstring."""
    src, dst = ei[0], ei[1]
    s, out = s0, []
    for _ in range(dec.horizon):
        e = edge_features(poses, torch.where(is_element.unsqueeze(1), s0, s), ei, pos_scale, vel_scale,
                          dec.edge_velocity)
        for block in list(dec.blocks) + list(dec.last):
            e, h = block_reference(block, e, h, src, dst, probs)
        v_in = s[:, 2:4] / vel_scale if use_velocity else torch.zeros_like(s[:, 2:4])
        h = dec.gru(torch.cat([s[:, 0:2] / pos_scale, v_in], 1), h)
        d = dec.head(h)
        if use_velocity:
            vel = s[:, 2:4] + d[:, 2:4] * vel_scale
            pos = s[:, 0:2] + 0.5 * dt * (s[:, 2:4] + vel) + d[:, 0:2] * pos_scale
        else:
            pos = s[:, 0:2] + d[:, 0:2] * pos_scale
            vel = d[:, 0:2] * pos_scale / dt
        s = torch.cat([pos, vel], 1)
        out.append(s)
    return torch.stack(out, 1)


@pytest.mark.parametrize("name", ["tgn", "table3_row5", "table3_row3", "table3_row4"])
@pytest.mark.parametrize("graph", [(4, 2, True), (3, 0, False)])
def test_decoder_rollout_matches_per_step_definition(name, graph):
    """The decoder's prepared-weights rollout (eager and scripted) is the per-step definition,
    with and without edges, typed (edge probabilities) and untyped, with and without velocity;
    gradients agree too (float64, so only the order of operations differs)."""
    torch.manual_seed(3)
    cfg = small(name, decoder_blocks=3)
    torch.set_default_dtype(torch.float64)  # constants such as 1 / pos_scale made in float64 too
    try:
        model = build_model(cfg).train()
    finally:
        torch.set_default_dtype(torch.float32)
    for p in model.decoder.head[2].parameters():  # undo the small output init: a real rollout
        torch.nn.init.normal_(p, std=0.3)
    dec = model.decoder
    x = {k: v.double() if v.is_floating_point() else v for k, v in make_inputs(*graph).items()}
    n, ei = x["node_types"].shape[0], x["edge_index"]
    h = torch.randn(n, cfg.hidden, dtype=torch.float64, requires_grad=True)
    s0 = x["past_states"][:, -1, 0:4]
    probs = torch.softmax(torch.randn(ei.shape[1], 3, dtype=torch.float64), 1)
    is_element = x["node_types"][:, 0] < 0.5
    args = (cfg.use_velocity, float(cfg.pos_scale), float(cfg.vel_scale), float(cfg.dt))
    ref = _reference_rollout(dec, h, s0, x["node_poses"], ei, probs, is_element, *args)
    got = dec(h, s0, x["node_poses"], ei, probs, is_element)
    torch.testing.assert_close(got, ref, rtol=1e-9, atol=1e-9)
    g_ref = torch.autograd.grad(ref.square().sum(), [h] + list(dec.parameters()), allow_unused=True)
    g_got = torch.autograd.grad(got.square().sum(), [h] + list(dec.parameters()), allow_unused=True)
    for a, b in zip(g_ref, g_got):
        assert (a is None) == (b is None)
        if a is not None:
            torch.testing.assert_close(b, a, rtol=1e-9, atol=1e-9)
    scripted = torch.jit.script(dec.eval())
    with torch.no_grad():
        # (TorchScript makes its float constants in float32: 1e-8 relative)
        torch.testing.assert_close(scripted(h, s0, x["node_poses"], ei, probs, is_element), ref, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("typed", [True, False])
def test_step_block_is_the_block_definition(typed):
    """``prepare`` + ``step_block`` / ``step_block_nodes`` (the decoder's path) give the block's
    definition, typed (weighted sum of its P edge models) and untyped; no edges give zeros."""
    torch.manual_seed(0)
    n, e = 5, 9
    h = torch.randn(n, 8, dtype=torch.float64)
    ef = torch.randn(e, 4, dtype=torch.float64)
    src, dst = torch.randint(0, n, (e,)), torch.randint(0, n, (e,))
    probs = torch.softmax(torch.randn(e, 3, dtype=torch.float64), 1)
    block = (TypedGNNBlock(4, 8, 6, 3) if typed else GNNBlock(4, 8, 6)).double()
    for p in block.node.norm.parameters():  # off the LayerNorm's identity init
        torch.nn.init.normal_(p)
    ref_e, ref_h = block_reference(block, ef, h, src, dst, probs)
    w = block.prepare(probs, dst, n)
    got_e, got_h = step_block(w, ef, h, src, dst)
    torch.testing.assert_close(got_e, ref_e, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(got_h, ref_h, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(step_block_nodes(w, ef, h, src, dst), ref_h, rtol=1e-12, atol=1e-12)
    if not typed:
        torch.testing.assert_close(block(ef, h, src, dst, probs)[1], ref_h, rtol=1e-12, atol=1e-12)
    empty = torch.zeros(0, dtype=torch.int64)
    w0 = block.prepare(probs[:0], empty, n)
    torch.testing.assert_close(step_block_nodes(w0, ef[:0], h, empty, empty),
                               block.node(h, torch.zeros(n, 6, dtype=torch.float64)))


def test_edge_model_is_a_linear_over_the_concatenation():
    torch.manual_seed(0)
    n, e = 5, 9
    h = torch.randn(n, 8)
    ef = torch.randn(e, 4)
    src, dst = torch.randint(0, n, (e,)), torch.randint(0, n, (e,))
    m = TypedEdgeModel(4, 8, 6, 3).models[0]
    # the decomposed first layer is a Linear over [e, h_src, h_dst]
    w = torch.cat([m.lin_e.weight, m.lin_src.weight, m.lin_dst.weight], 1)
    full = torch.relu(torch.cat([ef, h[src], h[dst]], 1) @ w.t() + m.lin_e.bias) @ m.lin_out.weight.t() + m.lin_out.bias
    torch.testing.assert_close(m(ef, h, src, dst), full)
    torch.testing.assert_close(m.aggregated(ef, h, src, dst), aggregate(full, dst, n))
    # no edges: zeros, no special case
    empty = torch.zeros(0, dtype=torch.int64)
    assert m.aggregated(ef[:0], h, empty, empty).abs().sum() == 0


def test_registry_covers_every_model_kind():
    assert set(MODELS) == set(MODEL_KINDS)
    for kind, cls in MODELS.items():
        assert type(build_model(small(kind))) is cls
    with pytest.raises(ValueError, match="TrafficGraphNet needs model_kind 'tgn', got 'rasternet'"):
        MODELS["tgn"](small("rasternet"))


def test_edge_probs_override_changes_trajectories():
    torch.manual_seed(0)
    model = build_model(small()).eval()
    x = make_inputs(4, 1, True)
    e = x["edge_index"].shape[1]
    with torch.no_grad():
        base = model(**x)
        same = model.decode(*x.values(), base["edge_probs"], None)
        ign = model.decode(*x.values(), torch.eye(3)[torch.zeros(e, dtype=torch.long)], None)
        yld = model.decode(*x.values(), torch.eye(3)[torch.full((e,), int(Interaction.YIELDING))], None)
    torch.testing.assert_close(same["traj"], base["traj"])
    assert (ign["traj"] - yld["traj"]).abs().max() > 1e-4
    torch.testing.assert_close(yld["edge_probs"][:, 2], torch.ones(e))
    torch.testing.assert_close(ign["edge_logits"], base["edge_logits"])  # logits stay the model's
    with pytest.raises(Exception, match="edge_probs"):
        model.decode(*x.values(), torch.ones(e + 1, 3) / 3, None)


def test_force_interaction_sets_both_directions():
    ei = torch.tensor([[0, 1, 0, 2], [1, 0, 2, 0]])
    probs = torch.full((4, 3), 1 / 3)
    out = force_interaction(ei, probs, 1, 0, int(Interaction.YIELDING))  # 1 yields to 0
    torch.testing.assert_close(out[1], torch.tensor([0.0, 0.0, 1.0]))  # edge 1 -> 0 YIELDING
    torch.testing.assert_close(out[0], torch.tensor([0.0, 1.0, 0.0]))  # edge 0 -> 1 GOING
    torch.testing.assert_close(out[2:], probs[2:])
    assert probs[0, 0] == 1 / 3  # input untouched
    with pytest.raises(ValueError, match="no edge"):
        force_interaction(ei, probs, 1, 2, 0)


def test_untyped_decoder_ignores_edge_probs_override():
    torch.manual_seed(0)
    model = build_model(small("table3_row5")).eval()
    x = make_inputs(3, 1, True)
    e = x["edge_index"].shape[1]
    with torch.no_grad():
        a = model(**x)
        b = model.decode(*x.values(), torch.eye(3)[torch.full((e,), 2)], None)
    torch.testing.assert_close(a["traj"], b["traj"])
    assert a["edge_logits"].abs().sum() == 0
    torch.testing.assert_close(a["edge_probs"], torch.full((e, 3), 1 / 3))


def test_node_type_override_flips_a_light():
    torch.manual_seed(0)
    model = build_model(small()).eval()
    x = make_inputs(3, 1, True)
    over = torch.tensor([-1, -1, -1, int(NodeType.GREEN_LIGHT)])
    flipped = dict(x)
    flipped["node_types"] = x["node_types"].clone()
    flipped["node_types"][3] = torch.eye(7)[NodeType.GREEN_LIGHT]
    with torch.no_grad():
        red = model(**x)
        green = model.decode(*x.values(), None, over)
        ref = model(**flipped)
    torch.testing.assert_close(green["traj"], ref["traj"])
    assert (green["traj"][:2] - red["traj"][:2]).abs().max() > 1e-5  # actors 0, 1 see the light
    with pytest.raises(Exception, match="node_type_override"):
        model.decode(*x.values(), None, torch.tensor([-1, -1, -1, 7]))


def test_no_velocity_rows():
    torch.manual_seed(0)
    x = make_inputs(3, 1, True)
    x2 = dict(x)
    x2["past_states"] = x["past_states"].clone()
    x2["past_states"][:, :, 2:4] += 3.0
    row4 = build_model(small("table3_row4")).eval()  # no velocity anywhere: input velocity is invisible
    row3 = build_model(small("table3_row3")).eval()  # velocity still in the edge features
    with torch.no_grad():
        a, b = row4(**x), row4(**x2)
        c, d = row3(**x), row3(**x2)
    torch.testing.assert_close(a["traj"], b["traj"])
    assert (c["traj"] - d["traj"]).abs().max() > 1e-5
    # output velocity = finite difference of the predicted positions, from the current position
    pos = torch.cat([x["past_states"][:, -1:, 0:2], a["traj"][:, :, 0:2]], 1)
    torch.testing.assert_close(a["traj"][:, :, 2:4], (pos[:, 1:] - pos[:, :-1]) / 0.5)


def test_constant_velocity_by_hand():
    model = build_model(small("constvel"))
    x = make_inputs(1, 0, False, channels=13)
    x["past_states"][0, -1, :4] = torch.tensor([1.0, 2.0, 0.5, 4.0])
    traj = model(**x)["traj"][0]
    torch.testing.assert_close(traj[0], torch.tensor([1.25, 4.0, 0.5, 4.0]))
    torch.testing.assert_close(traj[11], torch.tensor([1.0 + 0.5 * 6, 2.0 + 4.0 * 6, 0.5, 4.0]))


@pytest.mark.parametrize("decoder", ["recgraph", "rnn", "mlp"])
def test_zero_head_output_is_constant_velocity(decoder):
    torch.manual_seed(0)
    model = build_model(small(decoder=decoder)).eval()
    with torch.no_grad():
        model.decoder.head[2].weight.zero_()
        model.decoder.head[2].bias.zero_()
    x = make_inputs(3, 1, True)
    with torch.no_grad():
        traj = model(**x)["traj"]
    s0 = x["past_states"][:, -1, :4]
    k = torch.arange(1, 13).float().reshape(1, 12, 1) * 0.5
    torch.testing.assert_close(traj[:, :, 0:2], s0[:, None, 0:2] + k * s0[:, None, 2:4])
    torch.testing.assert_close(traj[:, :, 2:4], s0[:, None, 2:4].expand(-1, 12, -1))


def test_baselines_drop_element_nodes():
    torch.manual_seed(0)
    model = build_model(small("spagnn")).eval()
    x = make_inputs(3, 2, True, channels=13)
    x_far = dict(x)
    x_far["node_poses"] = x["node_poses"].clone()
    x_far["node_poses"][3:, :2] += 100.0  # moving elements must not matter: they are not in the graph
    with torch.no_grad():
        a, b = model(**x), model(**x_far)
    torch.testing.assert_close(a["traj"], b["traj"])
    assert a["traj"][3:].abs().sum() == 0


def test_cnn_size_any_resolution_and_paper_200():
    assert [conv_output_size(n, 5) for n in (200, 80, 40, 16)] == [7, 3, 2, 1]
    torch.manual_seed(0)
    cfg = preset("tgn")  # paper sizes: hidden 128, 7 x 200 x 200
    assert (cfg.raster_channels, cfg.raster_height, cfg.raster_width) == (7, 200, 200)
    model = build_model(cfg).eval()
    x = make_inputs(2, 0, True, hw=200)
    with torch.no_grad():
        out = model(**x)
    assert out["traj"].shape == (2, 12, 4) and torch.isfinite(out["traj"]).all()
    with pytest.raises(Exception, match="rasters"):
        model(**make_inputs(2, 0, True, hw=80))


def test_all_parameters_get_gradients_in_training():
    torch.manual_seed(0)
    cfg = small()
    model = build_model(cfg).train()
    x = make_inputs(3, 1, True)
    out = model(**x)
    e = x["edge_index"].shape[1]
    loss, _ = losses.total_loss(out, torch.randn(4, 12, 4), torch.ones(4, 12, dtype=torch.bool),
                                torch.tensor([False, False, False, True]), torch.randint(0, 3, (e,)),
                                torch.tensor([-1, -1, -1, 0]), cfg)
    loss.backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert not missing, missing


# ------------------------------------------------------------------------------------ config
def test_presets_cover_table3_and_round_trip():
    rows = [PRESETS[f"table3_row{i}"] for i in range(10)]
    assert rows[0] == PRESETS["tgn"] == ModelConfig()
    assert [r.decoder for r in rows] == ["recgraph"] * 6 + ["rnn", "rnn", "mlp", "mlp"]
    assert [r.interaction_prediction for r in rows] == [True] * 5 + [False, True, False, True, False]
    assert [r.use_velocity for r in rows] == [True, True, True, False, False] + [True] * 5
    assert [r.edge_velocity for r in rows] == [True] * 4 + [False] + [True] * 5
    assert not rows[1].light_prediction and not rows[2].elements_as_nodes and rows[2].raster_channels == 13
    for name, cfg in PRESETS.items():
        assert ModelConfig.from_dict(cfg.to_dict()) == cfg, name
        check_pipeline(cfg, pipeline_for(cfg))  # every preset has a matching default pipeline
    with pytest.raises(ValueError, match="decoder"):
        ModelConfig(decoder="transformer")
    with pytest.raises(ValueError, match="unknown fields"):
        ModelConfig.from_dict({"hiden": 3})
    with pytest.raises(ValueError, match="raster_width"):
        check_pipeline(preset("tgn", raster_width=80), pipeline_for(preset("tgn")))
    with pytest.raises(ValueError, match="elements_as_nodes"):
        check_pipeline(preset("tgn"), pipeline_for(preset("table3_row2")).to_dict())
    assert preset("tgn", pipeline_for(preset("tgn"), resolution=0.5)).raster_height == 80


# ------------------------------------------------------------------------------------ losses
def test_class_weights_from_counts():
    w = losses.class_weights_from_counts([91, 4.5, 4.5])
    assert w == pytest.approx((4.5 / 91, 1.0, 1.0))
    assert losses.class_weights_from_counts([10, 0, 5]) == pytest.approx((0.5, 1.0, 1.0))
    assert losses.class_weights_from_counts([0, 0, 0]) == (1.0, 1.0, 1.0)
    # softer: square-root inverse frequency; power 0 = unweighted
    assert losses.class_weights_from_counts([100, 1, 4], power=0.5) == pytest.approx((0.1, 1.0, 0.5))
    assert losses.class_weights_from_counts([100, 1, 4], power=0.0) == (1.0, 1.0, 1.0)
    with pytest.raises(ValueError):
        losses.class_weights_from_counts([1, 2, 3], power=2.0)


def test_loss_without_labels_is_zero_not_nan():
    cfg = small()
    model = build_model(cfg).train()
    x = make_inputs(2, 0, True)
    out = model(**x)
    loss, parts = losses.total_loss(out, torch.full((2, 12, 4), float("nan")), torch.zeros(2, 12, dtype=torch.bool),
                                    torch.zeros(2, dtype=torch.bool), torch.full((2,), -1), torch.full((2,), -1), cfg)
    assert float(loss.detach()) == 0.0 and all(float(v) == 0.0 for v in parts.values())
    loss.backward()
    # a graph with no edges at all (eval: BatchNorm cannot train on one 1x1 feature map)
    x = make_inputs(1, 0, False)
    out = model.eval()(**x)
    loss, _ = losses.total_loss(out, torch.zeros(1, 12, 4), torch.ones(1, 12, dtype=torch.bool),
                                torch.zeros(1, dtype=torch.bool), torch.zeros(0, dtype=torch.long),
                                torch.full((1,), -1), cfg)
    assert torch.isfinite(loss)


def test_loss_parts_by_hand():
    cfg = small(huber_delta=1.0)
    traj = torch.zeros(2, 12, 4)
    traj[0, :, 0] = 0.5   # actor off by 0.5 in x: huber = 0.125 per entry
    traj[1, :, 1] = 2.0   # element predicted moving by 2: target forced to 0 -> huber 1.5
    future = torch.zeros(2, 12, 4)
    future[1] = float("nan")  # element future ignored
    mask = torch.zeros(2, 12, dtype=torch.bool)
    mask[0, :6] = True
    logits = torch.tensor([[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 3.0]])
    labels = torch.tensor([0, 2, -1])
    light_logits = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    out = {"traj": traj, "edge_logits": logits, "edge_probs": torch.softmax(logits, 1), "light_logits": light_logits}
    loss, parts = losses.total_loss(out, future, mask, torch.tensor([False, True]), labels, torch.tensor([-1, 0]), cfg)
    # 6 actor steps x 4 channels (one channel 0.125) + 12 element steps x 4 (one channel 1.5)
    assert float(parts["traj"]) == pytest.approx((6 * 0.125 + 12 * 1.5) / (18 * 4))
    w = torch.tensor(cfg.interaction_weights)
    ref = torch.nn.functional.cross_entropy(logits, labels, weight=w, ignore_index=-1)
    assert float(parts["interaction"]) == pytest.approx(float(ref))
    assert float(parts["light"]) == pytest.approx(-math.log(math.e / (math.e + 2)))
    assert float(loss) == pytest.approx(float(parts["traj"] + parts["interaction"] + parts["light"]))
    # ablations without the heads: their parts are 0
    _, p2 = losses.total_loss(out, future, mask, torch.tensor([False, True]), labels, torch.tensor([-1, 0]),
                              small("table3_row5", light_prediction=False))
    assert float(p2["interaction"]) == 0.0 and float(p2["light"]) == 0.0
    # positions only without use_velocity
    _, p3 = losses.total_loss(out, future, mask, torch.tensor([False, True]), labels, torch.tensor([-1, 0]),
                              small("table3_row3"))
    assert float(p3["traj"]) == pytest.approx((6 * 0.125 + 12 * 1.5) / (18 * 2))


def test_tiny_overfit():
    torch.manual_seed(0)
    cfg = small(hidden=16, edge_hidden=8, cnn_channels=8)
    model = build_model(cfg).train()
    x = make_inputs(4, 1, True, seed=3)
    n, e = 5, x["edge_index"].shape[1]
    t = torch.arange(1, 13, dtype=torch.float32)
    future = torch.zeros(n, 12, 4)
    speeds = torch.tensor([8.0, 3.0, 0.0, 5.0])
    future[:4, :, 1] = speeds[:, None] * t * 0.5 - 0.02 * t ** 2 * torch.tensor([0.0, 1.0, 0.0, 2.0])[:, None]
    future[:4, :, 0] = 0.1 * t * torch.tensor([1.0, -1.0, 0.0, 0.5])[:, None]
    future[:4, :, 2:4] = torch.gradient(future[:4, :, 0:2], spacing=0.5, dim=1)[0]
    mask = torch.ones(n, 12, dtype=torch.bool)
    is_el = torch.tensor([False] * 4 + [True])
    edge_labels = torch.randint(0, 3, (e,), generator=torch.Generator().manual_seed(1))
    src, dst = x["edge_index"]
    edge_labels[is_el[src] | is_el[dst]] = -1
    light_labels = torch.tensor([-1, -1, -1, -1, int(LightState.RED)])
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    start = time.time()
    hist = []
    for _ in range(100):
        opt.zero_grad()
        loss, _ = losses.total_loss(model(**x), future, mask, is_el, edge_labels, light_labels, cfg)
        loss.backward()
        opt.step()
        hist.append(float(loss.detach()))
    assert all(math.isfinite(v) for v in hist)
    assert hist[0] / np.mean(hist[-10:]) > 5, (hist[0], hist[-10:])
    assert time.time() - start < 20


# ------------------------------------------------------------------------------------ postprocess
def _batch():
    """Two scenes: scene 0 = actor "a" at (10,5) heading north, actor "b" at (10,5) heading east,
    light 7 (red); scene 1 = actor "c" at (0,0) heading west (unknown light 9)."""
    types = np.zeros((5, 7), np.float32)
    types[[0, 1, 3], NodeType.VEHICLE] = 1
    types[2, NodeType.RED_LIGHT] = 1
    types[4, NodeType.UNKNOWN_LIGHT] = 1
    poses = np.array([[10, 5, np.pi / 2], [10, 5, 0], [12, 8, 0], [0, 0, np.pi], [3, 3, 0]], np.float32)
    return GraphBatch(
        node_types=types, node_poses=poses, past_states=np.zeros((5, 5, 6), np.float32),
        rasters=np.zeros((5, 7, HW, HW), np.uint8),
        edge_index=np.array([[0, 1, 2, 3], [1, 0, 0, 4]], np.int64),
        node_scene=np.array([0, 0, 0, 1, 1]), is_actor=np.array([True, True, False, True, False]),
        node_ids=["a", "b", "element:7", "c", "element:9"], element_ids=np.array([-1, -1, 7, -1, 9]),
        scene_stamps=np.array([1.0, 2.0]), scene_sizes=np.array([3, 2]))


def test_to_predictions_by_hand():
    batch = _batch()
    traj = torch.zeros(5, 12, 4)
    traj[:, :, 0] = 1.0                               # 1 m to the node's right
    traj[:, :, 1] = torch.arange(1, 13).float()       # k m ahead
    traj[:, :, 3] = 2.0                               # 2 m/s forward
    edge_probs = torch.tensor([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [0.2, 0.3, 0.5]])
    light_logits = torch.zeros(5, 3)
    light_logits[4, 2] = math.log(2.0)                # GREEN twice as likely as the others
    out = {"traj": traj, "edge_probs": edge_probs, "edge_logits": edge_probs.log(), "light_logits": light_logits}
    p0, p1 = to_predictions(batch, out, frame_id="map", dt=0.5)
    assert p0.stamp == 1.0 and p1.stamp == 2.0 and p0.frame_id == "map" and p0.dt == 0.5
    assert p0.actor_ids == ["a", "b"] and p1.actor_ids == ["c"]
    k = np.arange(1, 13)
    # north-facing: right = +x, ahead = +y
    np.testing.assert_allclose(p0.positions[0], np.stack([11 + 0 * k, 5 + k], 1), atol=1e-5)
    np.testing.assert_allclose(p0.velocities[0], np.tile([0, 2.0], (12, 1)), atol=1e-5)
    # east-facing: right = -y, ahead = +x
    np.testing.assert_allclose(p0.positions[1], np.stack([10 + k, 4 + 0 * k], 1), atol=1e-5)
    # west-facing at the origin: right = +y, ahead = -x
    np.testing.assert_allclose(p1.positions[0], np.stack([-k, 1 + 0 * k], 1), atol=1e-5)
    np.testing.assert_allclose(p1.velocities[0], np.tile([-2.0, 0], (12, 1)), atol=1e-5)
    assert p0.edge_src == ["a", "b", "element:7"] and p0.edge_dst == ["b", "a", "a"]
    assert p1.edge_src == ["c"] and p1.edge_dst == ["element:9"]
    np.testing.assert_allclose(p1.edge_probs, [[0.2, 0.3, 0.5]])
    assert p0.light_ids == [7] and p0.light_input == [LightState.RED]
    np.testing.assert_allclose(p0.light_probs, [[1 / 3] * 3])
    assert p1.light_ids == [9] and p1.light_input == [LightState.UNKNOWN]
    np.testing.assert_allclose(p1.light_probs, [[0.25, 0.25, 0.5]])
    assert p1.light_states == [LightState.GREEN] and p1.light_inferred == [True]
    # input states given per scene win over the node type
    q0, _ = to_predictions(batch, out, light_states_input=[{7: LightState.YELLOW}, None])
    assert q0.light_input == [LightState.YELLOW]
    with pytest.raises(ValueError, match="traj"):
        to_predictions(batch, {**out, "traj": traj[:4]})


def test_map_encoder_eval_chunks_match_one_batch():
    from tgn_ros.model.encoders import MapEncoder

    torch.manual_seed(0)
    enc = MapEncoder(7, 40, 40, 16, cnn_channels=8)
    enc.train()(torch.rand(6, 7, 40, 40))  # move the BatchNorm running statistics off their init
    with torch.no_grad():
        for block in enc.cnn:
            block.bn.weight.uniform_(0.5, 2.0)
            block.bn.bias.normal_()
    enc.eval()
    x = (torch.rand(7, 7, 40, 40) > 0.7).to(torch.uint8) * 255
    with torch.no_grad():
        whole = enc(x)
        enc.eval_chunk = 3  # 7 nodes -> chunks of 3, 3, 1
        chunked = enc(x)
        scripted = torch.jit.script(enc)(x)
    torch.testing.assert_close(chunked, whole)
    torch.testing.assert_close(scripted, whole)
    # eval mode folds BatchNorm into the conv: same as conv -> bn (running stats) -> relu
    block = enc.cnn[0]
    xf = x.float() / 255
    with torch.no_grad():
        ref = torch.relu(torch.nn.functional.batch_norm(block.conv(xf), block.bn.running_mean, block.bn.running_var,
                                                        block.bn.weight, block.bn.bias, False, 0.0, block.bn.eps))
        torch.testing.assert_close(block(xf), ref, rtol=1e-5, atol=1e-6)
    assert MapEncoder(7, 200, 200, 16).eval_chunk == 4  # 32 x 100 x 100 floats per node
