"""K-mode decoder (ModelConfig.modes): rollout, scripting, winner-takes-all loss, start from a
single-path model, sorted probabilities and the kinematic fallback on every mode."""
import dataclasses

import numpy as np
import pytest
import torch

from test_model import block_reference, make_inputs, small
from tgn_ros.model import losses
from tgn_ros.model.blocks import edge_features
from tgn_ros.model.config import ModelConfig
from tgn_ros.model.decoders import RecurrentGraphDecoder
from tgn_ros.model.export import export_model, load_model
from tgn_ros.model.kinematic_fallback import FallbackSpec, apply_fallback, apply_mode_fallback
from tgn_ros.jobs.export import ONNX_CHECK_TOL, check_onnx
from tgn_ros.model.onnx_export import example_inputs, export_onnx
from tgn_ros.model.onnx_runtime import load_onnx_model
from tgn_ros.model.postprocess import sorted_modes
from tgn_ros.model.registry import build_model
from tgn_ros.training.mode_init import modes_from_single

torch.set_num_threads(1)
pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")


def test_config_modes_round_trip_and_checks():
    one = small()
    assert one.modes == 1 and "modes" not in one.to_dict() and "mode_loss_weight" not in one.to_dict()
    six = small(modes=6, mode_loss_weight=0.5)
    d = six.to_dict()
    assert d["modes"] == 6 and d["mode_loss_weight"] == 0.5
    assert ModelConfig.from_dict(d) == six and ModelConfig.from_dict(one.to_dict()) == one
    with pytest.raises(ValueError, match="modes"):
        small(modes=3, decoder="rnn")
    with pytest.raises(ValueError, match="modes"):
        small("rasternet", modes=3)
    with pytest.raises(ValueError, match="modes"):
        small(modes=0)


def _decoders(seed, graph, rollout):
    """(cfg, K = 3 RecurrentGraphDecoder, single-path one, its inputs (h, s0, node_poses,
    edge_index, probs, is_element)) in float64, the output layers drawn off the small init."""
    torch.manual_seed(seed)
    torch.set_default_dtype(torch.float64)
    try:
        cfg = small(modes=3, mode_rollout=rollout)
        dec = RecurrentGraphDecoder(cfg, typed=True)
        one = RecurrentGraphDecoder(cfg.replace(modes=1), typed=True)
    finally:
        torch.set_default_dtype(torch.float32)
    for p in list(dec.head[2].parameters()) + ([dec.mode_out_weight, dec.mode_out_bias] if dec.shared else []):
        torch.nn.init.normal_(p, std=0.3)  # a real rollout, not the small init
    x = {k: v.double() if v.is_floating_point() else v for k, v in make_inputs(*graph).items()}
    n, ei = x["node_types"].shape[0], x["edge_index"]
    h = torch.randn(n, cfg.hidden, dtype=torch.float64)
    probs = torch.softmax(torch.randn(ei.shape[1], 3, dtype=torch.float64), 1)
    return cfg, dec, one, (h, x["past_states"][:, -1, 0:4], x["node_poses"], ei, probs, x["node_types"][:, 0] < 0.5)


@pytest.mark.parametrize("graph", [(4, 2, True), (3, 0, False)])
def test_each_mode_is_a_single_path_rollout_with_its_own_offset_and_output_layer(graph):
    """Mode m of the K-mode rollout is the single-path decoder run with h + mode_embed[m] and
    the head's output rows of mode m (float64: only the order of operations differs)."""
    cfg, dec, one, (h, s0, poses, ei, probs, is_element) = _decoders(5, graph, "joint")
    n = h.shape[0]
    got = dec(h, s0, poses, ei, probs, is_element)
    assert got.shape == (n, 3, cfg.horizon, 4)
    d = cfg.state_dim
    for m in range(3):
        state = {k: v for k, v in dec.state_dict().items() if k in one.state_dict()}
        state["head.2.weight"] = dec.head[2].weight[m * d:(m + 1) * d]
        state["head.2.bias"] = dec.head[2].bias[m * d:(m + 1) * d]
        one.load_state_dict(state)
        ref = one(h + dec.mode_embed[m], s0, poses, ei, probs, is_element)
        torch.testing.assert_close(got[:, m], ref, rtol=1e-9, atol=1e-9)
    assert not torch.allclose(got[:, 0], got[:, 1])


@pytest.mark.parametrize("graph", [(4, 2, True), (3, 0, False)])
def test_shared_rollout_is_the_single_path_one_and_its_modes_read_its_activations(graph):
    """mode_rollout "shared": row 0 is the single-path decoder's rollout (same weights), mode m
    integrates the state update with its own output layer on that rollout's hidden activations
    of every step (per-step definition, float64)."""
    cfg, dec, one, (h, s0, poses, ei, probs, is_element) = _decoders(6, graph, "shared")
    n = h.shape[0]
    one.load_state_dict({k: v for k, v in dec.state_dict().items() if k in one.state_dict()})
    got = dec(h, s0, poses, ei, probs, is_element)
    assert got.shape == (n, 4, cfg.horizon, 4)
    torch.testing.assert_close(got[:, 0], one(h, s0, poses, ei, probs, is_element), rtol=1e-12, atol=1e-12)
    dt, ps, vs = float(cfg.dt), float(cfg.pos_scale), float(cfg.vel_scale)

    def step(s, d):  # the decoders module docstring's state update, with velocity
        vel = s[:, 2:4] + d[:, 2:4] * vs
        return torch.cat([s[:, 0:2] + 0.5 * dt * (s[:, 2:4] + vel) + d[:, 0:2] * ps, vel], 1)

    s, hk, ref = s0, h, []
    sm = [s0] * 3
    for _ in range(cfg.horizon):
        e = edge_features(poses, torch.where(is_element.unsqueeze(1), s0, s), ei, ps, vs, True)
        for block in list(dec.blocks) + list(dec.last):
            e, hk = block_reference(block, e, hk, ei[0], ei[1], probs)
        hk = dec.gru(torch.cat([s[:, 0:2] / ps, s[:, 2:4] / vs], 1), hk)
        act = torch.relu(dec.head[0](hk))
        w, b = dec.mode_out_weight.reshape(3, 4, -1), dec.mode_out_bias.reshape(3, 4)
        sm = [step(sm[m], act @ w[m].t() + b[m]) for m in range(3)]
        ref.append(torch.stack(sm, 1))
        s = step(s, dec.head[2](act))
    torch.testing.assert_close(got[:, 1:], torch.stack(ref, 2), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("graph", [(4, 2, True), (3, 0, False)])
def test_anchored_rollout_is_the_shared_one_with_its_path_as_mode_0(graph):
    """mode_rollout "anchored" with K modes: the "shared" rollout with K - 1 mode heads, the same
    weights, rows for rows: mode 0 the rollout's own path, then the K - 1 modes."""
    cfg, dec, _, (h, s0, poses, ei, probs, is_element) = _decoders(7, graph, "anchored")
    assert dec.mode_heads == 2 and dec.mode_out_weight.shape[0] == 2 * cfg.state_dim
    torch.set_default_dtype(torch.float64)
    try:
        shared = RecurrentGraphDecoder(cfg.replace(modes=2, mode_rollout="shared"), typed=True)
    finally:
        torch.set_default_dtype(torch.float32)
    shared.load_state_dict(dec.state_dict())
    got = dec(h, s0, poses, ei, probs, is_element)
    assert got.shape == (h.shape[0], 3, cfg.horizon, 4)
    torch.testing.assert_close(got, shared(h, s0, poses, ei, probs, is_element), rtol=0, atol=0)


@pytest.mark.parametrize("rollout", ["joint", "shared", "anchored"])
def test_k_mode_model_scripts_and_traj_is_the_most_likely_mode(rollout):
    torch.manual_seed(0)
    cfg = small(modes=3, mode_rollout=rollout)
    model = build_model(cfg).eval()
    with torch.no_grad():  # scorer output layer off zero: distinct logits
        torch.nn.init.normal_(model.mode_scorer.net[2].weight, std=1.0)
    scripted = torch.jit.script(model)
    for graph in [(4, 2, True), (1, 0, False), (0, 0, False)]:
        x = make_inputs(*graph)
        n = graph[0] + graph[1]
        with torch.no_grad():
            a, b = model(**x), scripted(**x)
        assert set(a) == {"traj", "edge_logits", "edge_probs", "light_logits", "mode_traj", "mode_logits"} \
            | ({"base_traj"} if rollout in ("shared", "anchored") else set())
        assert a["mode_traj"].shape == (n, 3, cfg.horizon, 4) and a["mode_logits"].shape == (n, 3)
        for k in a:
            torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-5)
        if n:
            best = a["mode_logits"].argmax(1)
            torch.testing.assert_close(a["traj"], a["mode_traj"][torch.arange(n), best], rtol=0, atol=0)
            assert len(set(best.tolist())) >= 1 and torch.isfinite(a["mode_traj"]).all()


def _future(n=3, t=12):
    future = torch.zeros(n, t, 4)
    future[:, :, 1] = torch.arange(1, t + 1, dtype=torch.float32) * 2.0  # 4 m/s straight ahead
    return future


def test_winner_takes_all_picks_the_closest_mode_and_trains_it_alone():
    n, t, k = 3, 12, 3
    future = _future(n, t)
    mask = torch.ones(n, t, dtype=torch.bool)
    mask[2, 6:] = False                                  # node 2: only its first 6 steps known
    modes = future.unsqueeze(1).repeat(1, k, 1, 1).clone()
    modes[:, 0, :, 0] += 3.0                             # mode 0: 3 m to the side everywhere
    modes[:, 1, :, 0] += 1.0                             # mode 1: 1 m to the side
    modes[:, 2, :, 0] += torch.linspace(0, 4, t)         # mode 2: drifts to 4 m (mean 2 m)
    modes[0, 2, :, 0] = future[0, :, 0] + 0.5            # node 0: mode 2 is the closest
    modes[2, 0, 6:, 0] = 0.0                             # node 2: mode 0 right where nothing is known
    modes[2, 0, :6, 0] = future[2, :6, 0] + 0.1          # ... and 0.1 m off where it is
    modes.requires_grad_(True)
    is_element = torch.zeros(n, dtype=torch.bool)
    win = losses.winning_modes(modes, future, mask, is_element)
    assert win.tolist() == [2, 1, 0]
    cfg = small(modes=k, interaction_prediction=False, light_prediction=False)
    logits = torch.tensor([[0.0, 1.0, 2.0], [3.0, 0.0, 0.0], [0.0, 0.0, 0.0]], requires_grad=True)
    most = modes.detach()[torch.arange(n), logits.detach().argmax(1)]
    out = {"traj": most, "mode_traj": modes, "mode_logits": logits, "edge_logits": torch.zeros(0, 3),
           "light_logits": torch.zeros(n, 3)}
    loss, parts = losses.total_loss(out, future, mask, is_element, torch.zeros(0, dtype=torch.int64),
                                    torch.full((n,), -1, dtype=torch.int64), cfg)
    ref_traj = losses.trajectory_loss(modes.detach()[torch.arange(n), win], future, mask, is_element, 4,
                                      float(cfg.huber_delta))
    ref_mode = torch.nn.functional.cross_entropy(logits.detach(), win)
    torch.testing.assert_close(parts["traj"], ref_traj)
    torch.testing.assert_close(parts["mode"], ref_mode)
    torch.testing.assert_close(parts["total"], ref_traj + ref_mode)
    loss.backward()
    g = modes.grad.abs().sum(dim=(2, 3))                 # (N, K): only the winners get a gradient
    for i in range(n):
        assert g[i, win[i]] > 0 and all(g[i, m] == 0 for m in range(k) if m != win[i]), (i, g[i])
    assert (logits.grad.sum(1).abs() < 1e-6).all() and logits.grad[0, 2] < 0  # CE pulls the winner up


def test_shared_rollout_path_is_trained_as_a_single_path():
    torch.manual_seed(0)
    cfg = small(modes=3, mode_rollout="shared")
    model = build_model(cfg).train()
    x = make_inputs(3, 1, True)
    out = model(**x)
    n, e = 4, x["edge_index"].shape[1]
    future, mask = _future(n), torch.ones(n, 12, dtype=torch.bool)
    is_element = torch.tensor([False, False, False, True])
    args = (future, mask, is_element, torch.full((e,), -1, dtype=torch.int64), torch.full((n,), -1, dtype=torch.int64))
    loss, parts = losses.total_loss(out, *args, cfg)
    ref = losses.trajectory_loss(out["base_traj"], future, mask, is_element, 4, float(cfg.huber_delta))
    torch.testing.assert_close(parts["base"], ref.detach())
    torch.testing.assert_close(parts["total"], parts["traj"] + parts["mode"] + parts["base"]
                               + parts["interaction"] + parts["light"])
    loss.backward()
    assert model.decoder.mode_out_weight.grad.abs().sum() > 0 and model.decoder.head[2].weight.grad.abs().sum() > 0


def test_mode_loss_trains_the_scorer_not_the_paths():
    """The mode cross-entropy alone: gradients reach the scorer and the encoder, not the decoder
    (the scorer reads the paths detached)."""
    torch.manual_seed(0)
    cfg = small(modes=3)
    model = build_model(cfg).train()
    with torch.no_grad():
        torch.nn.init.normal_(model.mode_scorer.net[2].weight, std=1.0)
    out = model(**make_inputs(3, 1, True))
    torch.nn.functional.cross_entropy(out["mode_logits"], torch.tensor([0, 1, 2, 0])).backward()
    assert model.mode_scorer.net[0].weight.grad.abs().sum() > 0
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.encoder.parameters())
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in model.decoder.parameters())


def test_mode_loss_skips_elements_and_unobserved_actors():
    n, k = 3, 2
    future = _future(n)
    mask = torch.ones(n, 12, dtype=torch.bool)
    mask[1] = False                                      # node 1: no future at all
    is_element = torch.tensor([False, False, True])
    modes = future.unsqueeze(1).repeat(1, k, 1, 1).clone()
    modes[:, 1] += 5.0
    cfg = small(modes=k, interaction_prediction=False, light_prediction=False)
    logits = torch.tensor([[0.0, 0.0], [5.0, -5.0], [-5.0, 5.0]])
    out = {"traj": modes[:, 0], "mode_traj": modes, "mode_logits": logits, "edge_logits": torch.zeros(0, 3),
           "light_logits": torch.zeros(n, 3)}
    _, parts = losses.total_loss(out, future, mask, is_element, torch.zeros(0, dtype=torch.int64),
                                 torch.full((n,), -1, dtype=torch.int64), cfg)
    # only node 0 (an actor with a future) is scored: CE of equal logits = log 2
    assert float(parts["mode"]) == pytest.approx(np.log(2.0), abs=1e-6)
    with pytest.raises(ValueError, match="mode_traj"):
        losses.total_loss(dict(out, mode_logits=logits[:, :1]), future, mask, is_element,
                          torch.zeros(0, dtype=torch.int64), torch.full((n,), -1, dtype=torch.int64), cfg)


@pytest.mark.parametrize("rollout", ["joint", "shared", "anchored"])
def test_k_modes_start_from_the_single_path_model(rollout):
    """modes_from_single: mode 0 is the single-path prediction, the logits are equal (so the most
    likely path is mode 0's), the other modes start near it and apart from it; without noise
    every mode is the single path."""
    torch.manual_seed(1)
    single = build_model(small()).eval()
    for p in single.decoder.head[2].parameters():
        torch.nn.init.normal_(p, std=0.05)
    k_model = build_model(small(modes=3, mode_rollout=rollout)).eval()
    fresh = modes_from_single(k_model, single.state_dict(), noise=0.05, seed=0)
    assert fresh and all(name.startswith("mode_scorer.") for name in fresh)
    x = make_inputs(4, 2, True)
    with torch.no_grad():
        ref = single(**x)["traj"]
        out = k_model(**x)
    torch.testing.assert_close(out["mode_traj"][:, 0], ref, rtol=1e-5, atol=1e-5)
    if rollout in ("shared", "anchored"):
        torch.testing.assert_close(out["base_traj"], ref, rtol=0, atol=0)
    if rollout == "anchored":  # mode 0 is the rollout's own path
        torch.testing.assert_close(out["mode_traj"][:, 0], out["base_traj"], rtol=0, atol=0)
    torch.testing.assert_close(out["traj"], out["mode_traj"][:, 0], rtol=0, atol=0)
    assert torch.equal(out["mode_logits"], torch.zeros_like(out["mode_logits"]))
    gap = (out["mode_traj"][:4, 1:] - out["mode_traj"][:4, :1]).norm(dim=-1).amax()
    assert 1e-4 < float(gap) < 5.0, float(gap)
    modes_from_single(k_model, single.state_dict(), noise=0.0)
    with torch.no_grad():
        same = k_model(**x)["mode_traj"]
    for m in range(3):
        torch.testing.assert_close(same[:, m], ref, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="no modes"):
        modes_from_single(single, single.state_dict())


def test_sorted_modes_are_probabilities_most_likely_first():
    rng = np.random.default_rng(0)
    modes = rng.normal(size=(4, 3, 12, 4)).astype(np.float32)
    logits = np.array([[0.0, 2.0, 1.0], [1.0, 1.0, 1.0], [-3.0, 5.0, 5.0], [0.5, 0.1, 0.2]], np.float32)
    traj = modes[np.arange(4), np.argmax(logits, axis=1)]
    got, probs = sorted_modes({"traj": traj, "mode_traj": modes, "mode_logits": logits})
    np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-12)
    assert (np.diff(probs, axis=1) <= 0).all()
    assert np.argsort(-logits[0]).tolist() == [1, 2, 0]
    np.testing.assert_array_equal(got[0], modes[0, [1, 2, 0]])
    np.testing.assert_array_equal(got[:, 0], traj)  # the first mode is the model's traj (ties: first)
    np.testing.assert_allclose(probs[1], 1 / 3)
    single, ones = sorted_modes({"traj": traj})
    assert single.shape == (4, 1, 12, 4) and (ones == 1).all()
    with pytest.raises(ValueError, match="mode_logits"):
        sorted_modes({"traj": traj, "mode_traj": modes, "mode_logits": logits[:, :2]})


def test_per_actor_fallback_replaces_every_mode_and_leaves_one():
    dt, t = 0.5, 0.5 * np.arange(1, 13)
    past = np.zeros((3, 5, 6), np.float32)
    past[:, :, 4:6] = 1.0
    past[:, -1, 3] = 10.0
    rasters = np.zeros((3, 7, 8, 8), np.uint8)
    rasters[:, 6, 4, 4] = 255
    modes = np.zeros((3, 2, 12, 4), np.float32)
    modes[:, :, :, 1] = 10.0 * t
    modes[1, 1, :, 1] = 10.0 * t + 0.5 * 3.0 * t ** 2     # actor 1's second mode: beyond 2 m/s^2
    probs = np.array([[0.7, 0.3], [0.6, 0.4], [0.5, 0.5]])
    spec = FallbackSpec(max_accel=2.0, standing_speed=0.0, mode_votes=1)
    out, p, reason = apply_mode_fallback(modes, probs, past, rasters, np.array([True, True, False]), dt, spec)
    assert reason.tolist() == [0, 1, 0]
    np.testing.assert_array_equal(out[[0, 2]], modes[[0, 2]])
    np.testing.assert_allclose(out[1, :, :, 1], np.broadcast_to(10.0 * t, (2, 12)), rtol=1e-6)
    np.testing.assert_array_equal(p[1], [1.0, 0.0])
    np.testing.assert_array_equal(p[[0, 2]], probs[[0, 2]])
    # one mode: the single-path fallback exactly
    one, r1 = apply_fallback(modes[:, 1], past, rasters, np.ones(3, bool), dt, spec)
    one_k, _, r_k = apply_mode_fallback(modes[:, 1:], np.ones((3, 1)), past, rasters, np.ones(3, bool), dt, spec)
    np.testing.assert_array_equal(one_k[:, 0], one)
    assert r1.tolist() == r_k.tolist() == [0, 1, 0]


def test_mode_fallback_drops_failing_modes_and_counts_their_votes():
    """A failing second mode is dropped (probability 0, the rest renormalised, moved last), a failing
    most likely mode sends the actor to constant velocity, and so do ``mode_votes`` failing modes."""
    dt, t = 0.5, 0.5 * np.arange(1, 13)
    past = np.zeros((3, 5, 6), np.float32)
    past[:, :, 4:6] = 1.0
    past[:, -1, 3] = 10.0
    rasters = np.zeros((3, 7, 8, 8), np.uint8)
    modes = np.zeros((3, 3, 12, 4), np.float32)
    modes[:, :, :, 1] = 10.0 * t
    modes[:, 2, :, 1] = 9.0 * t
    fast = 10.0 * t + 0.5 * 3.0 * t ** 2  # beyond 2 m/s^2
    modes[0, 1, :, 1] = fast       # actor 0: its second mode fails
    modes[1, 0, :, 1] = fast       # actor 1: its most likely mode fails
    probs = np.array([[0.5, 0.3, 0.2], [0.6, 0.3, 0.1], [0.4, 0.4, 0.2]])
    spec = FallbackSpec(max_accel=2.0, standing_speed=0.0, mode_votes=2)
    out, p, reason = apply_mode_fallback(modes, probs, past, rasters, np.ones(3, bool), dt, spec)
    assert reason.tolist() == [0, 1, 0]
    np.testing.assert_allclose(p[0], [0.5 / 0.7, 0.2 / 0.7, 0.0])
    np.testing.assert_array_equal(out[0, :2], modes[0, [0, 2]])
    np.testing.assert_allclose(out[0, 2, :, 1], 10.0 * t, rtol=1e-6)  # the dropped mode: no NaN
    np.testing.assert_allclose(out[1, :, :, 1], np.broadcast_to(10.0 * t, (3, 12)), rtol=1e-6)
    np.testing.assert_array_equal(p[1], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(out[2], modes[2])
    np.testing.assert_array_equal(p[2], probs[2])
    # one vote: actor 0 falls back too
    _, p_a, r_a = apply_mode_fallback(modes, probs, past, rasters, np.ones(3, bool), dt,
                                      FallbackSpec(max_accel=2.0, standing_speed=0.0, mode_votes=1))
    assert r_a.tolist() == [1, 1, 0] and p_a[0].tolist() == [1.0, 0.0, 0.0]
    # two of actor 2's other modes fail: two votes send it to constant velocity, none (0) only drops them
    two = modes.copy()
    two[2, 1:, :, 1] = fast
    _, p2, r2 = apply_mode_fallback(two, probs, past, rasters, np.ones(3, bool), dt, spec)
    assert r2.tolist() == [0, 1, 1] and p2[2].tolist() == [1.0, 0.0, 0.0]
    _, p0, r0 = apply_mode_fallback(two, probs, past, rasters, np.ones(3, bool), dt,
                                    FallbackSpec(max_accel=2.0, standing_speed=0.0, mode_votes=0))
    assert r0.tolist() == [0, 1, 0] and p0[2].tolist() == [1.0, 0.0, 0.0] and p0[0].tolist() == p[0].tolist()
    # the standing check reads the graph per mode: an element neighbour keeps every mode
    slow = past.copy()
    slow[:, -1, 3] = 0.1
    ei = np.array([[0, 2], [2, 0]])  # actor 0 <-> node 2 (an element)
    still, _, r_s = apply_mode_fallback(modes[:, :, :1] * 0, probs, slow, rasters, np.array([True, True, False]), dt,
                                        FallbackSpec(max_accel=0.0, max_lateral_accel=0.0), ei)
    assert r_s.tolist() == [0, 3, 0]


def _k_model_files(tmp_path, k=3, rollout="joint"):
    """A small random K-mode model exported as TorchScript and ONNX, with distinct mode logits."""
    from test_onnx import small as onnx_small
    cfg, pipe = onnx_small(modes=k, mode_rollout=rollout)
    torch.manual_seed(2)
    model = build_model(cfg).eval()
    with torch.no_grad():
        torch.nn.init.normal_(model.mode_scorer.net[2].weight, std=1.0)
        torch.nn.init.normal_(model.decoder.head[2].weight, std=0.05)
        if rollout in ("shared", "anchored"):
            torch.nn.init.normal_(model.decoder.mode_out_weight, std=0.05)
    pt = export_model(model, cfg, pipe, tmp_path / "model.pt", extra_meta={"manifest_hash": "m"})
    onnx_path = export_onnx(model, cfg, pipe, tmp_path / "model.onnx", meta=load_model(pt).meta)
    return model, cfg, load_model(pt), load_onnx_model(onnx_path)


@pytest.mark.parametrize("rollout", ["joint", "shared", "anchored"])
def test_torchscript_and_onnx_give_the_eager_modes(tmp_path, rollout):
    model, cfg, ts, ox = _k_model_files(tmp_path, rollout=rollout)
    assert ts.model_config.modes == 3 and ox.model_config.modes == 3
    # tgn export's check compares the ONNX outputs only (a shared rollout's base_traj is not one)
    assert check_onnx(model, cfg, ox) <= ONNX_CHECK_TOL
    for n_a, n_e in ((1, 0), (3, 2), (9, 4)):
        x = example_inputs(cfg, n_a, n_e, seed=7 * n_a + n_e)
        with torch.no_grad():
            ref = model(**x)
            got_ts = ts.module(**x)
        got_ox = ox.module(**x)
        assert set(got_ts) == set(ref) and set(got_ox) == set(ref) - {"base_traj"}  # ONNX: what inference reads
        for got in (got_ts, got_ox):
            for k, v in ref.items():
                if k not in got:
                    continue
                assert got[k].shape == v.shape, k
                if not v.numel():
                    continue
                scale = max(1.0, float(v.abs().max()) / 50.0) if "traj" in k else 1.0
                assert float((got[k] - v).abs().max()) <= 1e-5 * scale, (n_a, n_e, k)


@pytest.mark.parametrize("rollout", ["joint", "shared"])
def test_predictor_returns_sorted_modes_and_objects_carry_every_mode(tmp_path, rollout):
    """The Predictor (TorchScript and ONNX, padded graphs): K modes per actor, probabilities
    descending and summing to 1, ``positions`` the first mode; every_object hands them on as
    path sets; an actor the fallback replaces has one path of probability 1."""
    from node_helpers import T0, make_map, scene_observations
    from tgn_ros.predictor import Predictor
    from tgn_ros.scene.map_format import load_map

    _, cfg, ts, ox = _k_model_files(tmp_path, rollout=rollout)
    m = load_map(make_map(tmp_path))
    preds = {}
    for name, lm in (("ts", ts), ("onnx", ox)):
        p = Predictor(lm, m, torch_threads=1, fallback=FallbackSpec(max_accel=0.0, max_lateral_accel=0.0, standing_speed=0.0))
        for k in range(21):
            p.pipeline.add_objects(scene_observations(T0 + 0.1 * k))
        preds[name] = pred = p.step(T0 + 2.0).predictions
        a = len(pred.actor_ids)
        assert a >= 2 and pred.mode_positions.shape == (a, 3, cfg.horizon, 2) and pred.mode_probs.shape == (a, 3)
        np.testing.assert_allclose(pred.mode_probs.sum(axis=1), 1.0, atol=1e-9)
        assert (np.diff(pred.mode_probs, axis=1) <= 0).all() and (pred.mode_probs[:, 0] < 0.999).all()
        np.testing.assert_array_equal(pred.positions, pred.mode_positions[:, 0])
        every = pred.every_object()
        assert every.mode_positions is None
        for r, aid in enumerate(pred.actor_ids):
            paths, conf = every.path_sets[aid]
            np.testing.assert_array_equal(paths, pred.mode_positions[r])
            np.testing.assert_array_equal(conf, pred.mode_probs[r])
    np.testing.assert_allclose(preds["onnx"].mode_positions, preds["ts"].mode_positions, atol=1e-4)
    np.testing.assert_allclose(preds["onnx"].mode_probs, preds["ts"].mode_probs, atol=1e-5)
    # an envelope no learned path fits (no margin, 1e-6 m/s^2): replaced actors have one path
    for votes in (1, 0):  # no votes: an actor keeps the modes that pass, confidences renormalised
        p = Predictor(ts, m, torch_threads=1, fallback=FallbackSpec(max_accel=1e-6, margin=0.0, standing_speed=0.0,
                                                                    mode_votes=votes))
        for k in range(21):
            p.pipeline.add_objects(scene_observations(T0 + 0.1 * k))
        pred = p.step(T0 + 2.0).predictions
        assert "implausible" in pred.fallback
        for r, why in enumerate(pred.fallback):
            paths, conf = pred.paths_of(r)
            if why:
                assert paths.shape == (1, cfg.horizon, 2) and conf.tolist() == [1.0]
                np.testing.assert_array_equal(paths[0], pred.positions[r])
            elif votes == 1:
                assert paths.shape == (3, cfg.horizon, 2)
            else:
                assert 1 <= paths.shape[0] <= 3 and conf.sum() == pytest.approx(1.0) and (np.diff(conf) <= 0).all()
                np.testing.assert_array_equal(paths[0], pred.positions[r])


def test_modes_are_mirrored_back_on_a_left_hand_map_and_dropped_when_not_finite(tmp_path):
    """driving_side left (the model sees the mirrored scene): every mode comes back in the real
    map frame like the most likely path (mode 0 = positions); an actor with a non-finite mode is
    dropped with its modes (``drop_non_finite``), the others keep theirs."""
    from node_helpers import T0, make_map, scene_observations
    from tgn_ros.predictions import drop_non_finite
    from tgn_ros.predictor import Predictor
    from tgn_ros.scene.map_format import load_map

    _, cfg, ts, _ = _k_model_files(tmp_path)
    m = load_map(make_map(tmp_path))
    preds = {}
    for side in ("right", "left"):
        p = Predictor(ts, m, torch_threads=1, driving_side=side, fallback=FallbackSpec(max_accel=0.0, max_lateral_accel=0.0, standing_speed=0.0))
        assert p.mirror == (side == "left")
        for k in range(21):
            p.pipeline.add_objects(scene_observations(T0 + 0.1 * k))
        preds[side] = p.step(T0 + 2.0).predictions
    left = preds["left"]
    np.testing.assert_array_equal(left.mode_positions[:, 0], left.positions)
    # every mode's first step lies nearer the actor's real position than its mirror image (y -> -y)
    cur = left.current_poses[:, None, :2]
    far = np.abs(left.current_poses[:, 1]) > 10.0
    assert far.any()
    real = np.linalg.norm(left.mode_positions[:, :, 0] - cur, axis=-1)[far]
    image = np.linalg.norm(left.mode_positions[:, :, 0] - cur * [1.0, -1.0], axis=-1)[far]
    assert (real < image).all()
    bad = dataclasses.replace(left, mode_positions=left.mode_positions.copy())
    bad.mode_positions[1, 2, 5, 0] = np.nan
    kept, drops = drop_non_finite(bad)
    assert drops["output.non_finite_actor"] == 1 and kept.actor_ids == [left.actor_ids[0]] + left.actor_ids[2:]
    np.testing.assert_array_equal(kept.mode_positions, left.mode_positions[[0] + list(range(2, len(left.actor_ids)))])
    np.testing.assert_array_equal(kept.mode_probs[0], left.mode_probs[0])
