"""Interaction training options: row 5b (interaction GNN without types), the stop-gradient flag
(``detach_edge_probs``) and teacher forcing (``tgn_ros.model.teacher_forcing``, ``tgn train
--teacher-forcing``)."""
import csv
import json

import numpy as np
import pytest
import torch

from tgn_ros.jobs.ablations import VARIANTS
from tgn_ros.jobs.train import TrainConfig, train

from train_helpers import tiny_train_config, tiny_train_dataset
from tgn_ros.model import losses
from tgn_ros.model.config import PRESETS, preset
from tgn_ros.model.registry import build_model
from tgn_ros.model.teacher_forcing import teacher_edge_probs, teacher_forced_outputs, teacher_forcing_share
from tgn_ros.model.tgn import InteractionModule, NoInteraction
from tgn_ros.types import NodeType

torch.set_num_threads(1)
pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")
SMALL = dict(raster_height=16, raster_width=16, hidden=32, edge_hidden=16)


def small(name="tgn", **kw):
    return preset(name, **{**SMALL, **kw})


def inputs(n_actors=4, n_elements=1, seed=0):
    g = torch.Generator().manual_seed(seed)
    n = n_actors + n_elements
    types = torch.zeros(n, 7)
    types[:n_actors, NodeType.VEHICLE] = 1
    types[n_actors:, NodeType.RED_LIGHT] = 1
    past = torch.randn(n, 5, 6, generator=g)
    past[..., 4:] = 1
    pairs = [(i, j) for i in range(n_actors) for j in range(n_actors) if i != j]
    pairs += [(n_actors, 0), (0, n_actors)]
    return {"node_types": types, "node_poses": torch.randn(n, 3, generator=g) * 10, "past_states": past,
            "rasters": (torch.rand(n, 7, 16, 16, generator=g) > 0.8).to(torch.uint8) * 255,
            "edge_index": torch.tensor(pairs, dtype=torch.int64).t().contiguous()}


# ------------------------------------------------------------------------------ row 5b
def test_row5b_keeps_the_interaction_gnn_without_types():
    cfg = PRESETS["table3_row5b"]
    assert cfg.interaction_prediction and not cfg.interaction_types and not cfg.typed_interactions
    assert PRESETS["tgn"].typed_interactions and not PRESETS["table3_row5"].typed_interactions
    assert ("row5b_no_interaction_types", "table3_row5b", False) in VARIANTS
    torch.manual_seed(0)
    m5b, m5, full = build_model(small("table3_row5b")), build_model(small("table3_row5")), build_model(small())
    assert isinstance(m5b.interaction, InteractionModule) and isinstance(m5.interaction, NoInteraction)
    assert not any(k.startswith("interaction.edge_head") for k in m5b.state_dict())
    # the GNN blocks are the full model's, the decoder is row 5's untyped one
    blocks = {k: v.shape for k, v in m5b.state_dict().items() if k.startswith("interaction.blocks")}
    assert blocks and blocks == {k: v.shape for k, v in full.state_dict().items() if k.startswith("interaction.blocks")}
    assert {k: v.shape for k, v in m5b.state_dict().items() if k.startswith("decoder")} \
        == {k: v.shape for k, v in m5.state_dict().items() if k.startswith("decoder")}
    x = inputs()
    m5b.train()
    out = m5b(**x)
    assert torch.equal(out["edge_logits"], torch.zeros(x["edge_index"].shape[1], 3))
    # the light head gets the GNN's messages: its loss reaches the interaction blocks
    out["light_logits"].sum().backward()
    grads = [p.grad for n, p in m5b.named_parameters() if n.startswith("interaction.blocks")]
    assert all(g is not None for g in grads) and any(float(g.abs().sum()) > 0 for g in grads)
    # no interaction loss, whatever the labels
    e = x["edge_index"].shape[1]
    _, parts = losses.total_loss(m5b(**x), torch.zeros(5, 12, 4), torch.ones(5, 12, dtype=torch.bool),
                                 torch.tensor([False] * 4 + [True]), torch.ones(e, dtype=torch.int64),
                                 torch.full((5,), -1), small("table3_row5b"))
    assert float(parts["interaction"]) == 0.0


# ------------------------------------------------------------------------------ stop-gradient
def _head_grad(cfg):
    torch.manual_seed(0)
    model = build_model(cfg).train()
    x = inputs()
    out = model(**x)
    out["traj"].pow(2).mean().backward()  # trajectory loss only
    return out, [p.grad for n, p in model.named_parameters() if n.startswith("interaction.edge_head")]


def test_detach_edge_probs_stops_the_trajectory_gradient_only():
    out_a, g_attached = _head_grad(small())
    out_d, g_detached = _head_grad(small(detach_edge_probs=True))
    assert any(g is not None and float(g.abs().sum()) > 0 for g in g_attached)
    assert all(g is None or float(g.abs().sum()) == 0 for g in g_detached)
    for k in out_a:  # same weights (same seed): same outputs
        assert torch.equal(out_a[k], out_d[k]), k
    assert not small().detach_edge_probs  # default: the shipped behaviour


# ------------------------------------------------------------------------------ teacher forcing
def test_teacher_forcing_schedule_and_probs():
    assert [teacher_forcing_share(0.6, "linear", k, 4) for k in range(4)] == pytest.approx([0.6, 0.4, 0.2, 0.0])
    assert [teacher_forcing_share(0.6, "constant", k, 3) for k in range(3)] == [0.6] * 3
    assert teacher_forcing_share(0.5, "linear", 0, 1) == 0.5
    own = torch.softmax(torch.randn(4, 3), 1)
    got = teacher_edge_probs(own, torch.tensor([2, -1, 0, 1]))
    assert torch.equal(got[0], torch.tensor([0.0, 0.0, 1.0])) and torch.equal(got[1], own[1])
    assert torch.equal(got[2], torch.tensor([1.0, 0.0, 0.0])) and torch.equal(got[3], torch.tensor([0.0, 1.0, 0.0]))
    with pytest.raises(ValueError, match="teacher_forcing"):
        TrainConfig(data="d", out="o", teacher_forcing=1.5)
    with pytest.raises(ValueError, match="schedule"):
        TrainConfig(data="d", out="o", teacher_forcing_schedule="cosine")


def test_teacher_forced_outputs_feed_the_labels_and_keep_train_mode():
    torch.manual_seed(0)
    model = build_model(small()).train()
    x = inputs()
    e = x["edge_index"].shape[1]
    labels = np.full(e, -1, np.int64)
    labels[:3] = [1, 2, 0]
    bn = [m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d)][0]
    before = bn.running_mean.clone()
    with torch.no_grad():  # eval mode: no BatchNorm update
        own = model.eval()(**x)["edge_probs"]
    model.train()
    out = teacher_forced_outputs(model, x, labels)
    assert model.training
    assert torch.equal(out["edge_probs"][:3], torch.eye(3)[[1, 2, 0]])
    torch.testing.assert_close(out["edge_probs"][3:], own[3:])
    assert out["traj"].requires_grad and out["edge_logits"].requires_grad
    # one BatchNorm update (the forced forward), not two
    torch.manual_seed(0)
    ref = build_model(small()).train()
    ref(**x)
    bn_ref = [m for m in ref.modules() if isinstance(m, torch.nn.BatchNorm2d)][0]
    torch.testing.assert_close(bn.running_mean, bn_ref.running_mean)
    assert not torch.equal(bn.running_mean, before)


@pytest.fixture(scope="module")
def tiny_dataset(ci_bag, tmp_path_factory):
    return tiny_train_dataset(ci_bag, tmp_path_factory.mktemp("ds_tf"))


def _log(path):
    with open(path / "log.csv") as f:
        return list(csv.DictReader(f))


def test_train_with_teacher_forcing_and_detach(tiny_dataset, tmp_path, monkeypatch):
    """Teacher forcing runs on the training batches only (in training mode with gradients, never
    in validation): 2 epochs x 2 steps forced at share 1.0, the first epoch's 2 steps under the
    linear schedule, none without it; training is deterministic, so a forced run's different
    losses come from the forcing."""
    calls = []

    def spy(model, inputs, labels):
        calls.append((model.training, torch.is_grad_enabled()))
        return teacher_forced_outputs(model, inputs, labels)

    monkeypatch.setattr("tgn_ros.jobs.train.teacher_forced_outputs", spy)
    plain = train(tiny_train_config(tiny_dataset, tmp_path / "plain"), progress=False)
    again = train(tiny_train_config(tiny_dataset, tmp_path / "plain2"), progress=False)
    assert calls == []
    forced = train(tiny_train_config(tiny_dataset, tmp_path / "tf", teacher_forcing=1.0, teacher_forcing_schedule="constant",
                        detach_edge_probs=True), progress=False)
    assert plain["done"] and forced["done"]
    log = _log(tmp_path / "tf")
    assert [int(r["steps"]) for r in log] == [2, 2]  # steps of each epoch
    assert calls == [(True, True)] * 4
    assert [float(r["train_teacher_forced"]) for r in log] == [1.0, 1.0]
    assert "train_teacher_forced" not in _log(tmp_path / "plain")[0]
    # same seed, same data: the plain run repeats to the last digit, the forced one does not
    losses = lambda run: [{k: v for k, v in r.items() if k != "seconds"} for r in _log(tmp_path / run)]
    assert again["best_val_ade"] == plain["best_val_ade"] and losses("plain2") == losses("plain")
    # forcing alone (no detach) changes the first epoch's trajectory loss
    train(tiny_train_config(tiny_dataset, tmp_path / "tf_only", teacher_forcing=1.0, teacher_forcing_schedule="constant"),
          progress=False)
    assert float(_log(tmp_path / "tf_only")[0]["train_traj"]) != float(_log(tmp_path / "plain")[0]["train_traj"])
    assert forced["best_val_ade"] != plain["best_val_ade"]
    cfg = json.loads((tmp_path / "tf" / "train_config.json").read_text())
    assert cfg["model"]["detach_edge_probs"] and cfg["train"]["teacher_forcing"] == 1.0
    # linear from 1 to 0 over two epochs: every batch forced, then none
    assert len(calls) == 8
    calls.clear()
    train(tiny_train_config(tiny_dataset, tmp_path / "lin", teacher_forcing=1.0), progress=False)
    assert [float(r["train_teacher_forced"]) for r in _log(tmp_path / "lin")] == [1.0, 0.0]
    assert len(calls) == 2
    with pytest.raises(SystemExit, match="typed RecurrentGraphDecoder"):
        train(tiny_train_config(tiny_dataset, tmp_path / "r5", preset="table3_row5", teacher_forcing=0.5), progress=False)
