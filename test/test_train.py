"""Training job: runs, checkpoints, resumes deterministically, and scales out with torchrun (gloo)."""
import json
import math
import os
import subprocess
import sys

import pytest
import torch

from tgn_ros.jobs.train import train

from train_helpers import tiny_train_config, tiny_train_dataset
from tgn_ros.model.export import load_checkpoint
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def tiny_dataset(ci_bag, tmp_path_factory):
    return tiny_train_dataset(ci_bag, tmp_path_factory.mktemp("ds_train"))


def test_train_checkpoints_and_resume_is_deterministic(tiny_dataset, tmp_path):
    a = tmp_path / "a"
    r = train(tiny_train_config(tiny_dataset, a), progress=False)
    assert r["done"] and (a / "last.pt").is_file() and (a / "best.pt").is_file()
    ck = load_checkpoint(a / "last.pt")
    assert ck["epoch"] == 2 and ck["model_config"].hidden == 16
    assert ck["extra"]["train_config"]["seed"] == 3
    w = ck["model_config"].interaction_weights
    assert max(w) == pytest.approx(1.0), "class weights come from the training label counts"
    log = (a / "log.csv").read_text().splitlines()
    assert len(log) == 3 and log[0].startswith("epoch")
    head = log[0].split(",")
    # the checkpoint keeps the latest validation ADE so a resumed progress bar can show it
    assert ck["extra"]["last_val_ade"] == pytest.approx(float(log[2].split(",")[head.index("val_ade")]), abs=1e-4)

    # the same run split in two (one epoch, then resume to two) ends with the same weights
    b = tmp_path / "b"
    train(tiny_train_config(tiny_dataset, b, epochs=1), progress=False)
    ck_b = load_checkpoint(b / "last.pt")
    assert ck_b["epoch"] == 1 and math.isfinite(ck_b["extra"]["last_val_ade"])
    r2 = train(tiny_train_config(tiny_dataset, b, epochs=2), progress=False)
    assert r2["resumed"]
    sa, sb = load_checkpoint(a / "last.pt")["model_state"], load_checkpoint(b / "last.pt")["model_state"]
    for k in sa:
        assert torch.equal(sa[k], sb[k]), k
    # finished: running again does nothing
    assert train(tiny_train_config(tiny_dataset, b, epochs=2), progress=False)["done"]


def test_actor_edge_limits_and_weight_power_reach_the_checkpoint(tiny_dataset, tmp_path):
    """--actor-edge-radius / --max-actor-neighbors restrict the stored graphs and are saved with
    the model (so the node builds the same graph); --class-weight-power softens the weights."""
    from tgn_ros.training.dataset import GraphDataset

    out = tmp_path / "lim"
    r = train(tiny_train_config(tiny_dataset, out, epochs=1, actor_edge_radius=30.0, max_actor_neighbors=4,
                   class_weight_power=0.5), progress=False)
    assert r["done"]
    ck = load_checkpoint(out / "last.pt")
    g = ck["pipeline_config"].graph
    assert (g.actor_edge_radius, g.max_actor_neighbors) == (30.0, 4)
    counts = GraphDataset(str(tiny_dataset), "train", max_samples=8, graph=g).label_counts()["interactions"]
    full = GraphDataset(str(tiny_dataset), "train", max_samples=8).label_counts()["interactions"]
    assert counts.sum() < full.sum()
    lo = min(c for c in counts if c > 0)
    expect = tuple((lo / c) ** 0.5 if c > 0 else 1.0 for c in counts)
    assert ck["model_config"].interaction_weights == pytest.approx(expect)


def test_resume_refuses_other_edge_limits_or_weight_power(tiny_dataset, tmp_path):
    out = tmp_path / "r"
    train(tiny_train_config(tiny_dataset, out, epochs=1, actor_edge_radius=30.0, class_weight_power=0.5), progress=False)
    with pytest.raises(SystemExit, match="graphs"):
        train(tiny_train_config(tiny_dataset, out, epochs=2, class_weight_power=0.5), progress=False)  # flags forgotten
    with pytest.raises(SystemExit, match="class-weight-power"):
        train(tiny_train_config(tiny_dataset, out, epochs=2, actor_edge_radius=30.0), progress=False)
    assert train(tiny_train_config(tiny_dataset, out, epochs=2, actor_edge_radius=30.0, class_weight_power=0.5),
                 progress=False)["resumed"]


def test_encoder_lr_scale_moves_the_encoder_less_and_must_match_on_resume(tiny_dataset, tmp_path):
    """--encoder-lr-scale: the encoder's parameter group learns at lr x scale (a tiny scale leaves
    it almost where it started while the rest moves); a resume with another scale is refused."""
    from tgn_ros.jobs.train import param_groups
    from tgn_ros.model.registry import build_model
    from tgn_ros.model.config import preset
    from tgn_ros.config import PipelineConfig

    model = build_model(preset("tgn_fast", PipelineConfig()))
    one = param_groups(model, 1e-3)
    two = param_groups(model, 1e-3, 0.1)
    assert len(one) == 1 and [g["lr"] for g in two] == [pytest.approx(1e-4), 1e-3]
    assert sum(p.numel() for g in two for p in g["params"]) == sum(p.numel() for p in one[0]["params"])
    assert {id(p) for p in two[0]["params"]} == {id(p) for n, p in model.named_parameters() if n.startswith("encoder.")}
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError):
            param_groups(model, 1e-3, bad)
    out = tmp_path / "r"
    init = tmp_path / "init"
    train(tiny_train_config(tiny_dataset, init, epochs=1), progress=False)
    start = load_checkpoint(str(init / "last.pt"))["model_state"]
    train(tiny_train_config(tiny_dataset, out, epochs=1, init=str(init / "last.pt"), encoder_lr_scale=1e-6, lr=1e-2),
          progress=False)
    end = load_checkpoint(str(out / "last.pt"))["model_state"]
    moved = {k: float((end[k].float() - start[k].float()).abs().max()) for k in start if start[k].is_floating_point()}
    assert max(v for k, v in moved.items() if k.startswith("encoder.") and "running" not in k) < 1e-4
    assert max(v for k, v in moved.items() if k.startswith("decoder.")) > 1e-3
    with pytest.raises(SystemExit, match="encoder-lr-scale"):
        train(tiny_train_config(tiny_dataset, out, epochs=2, init=str(init / "last.pt"), lr=1e-2), progress=False)


def test_resume_refuses_another_preset(tiny_dataset, tmp_path):
    train(tiny_train_config(tiny_dataset, tmp_path, epochs=1), progress=False)
    with pytest.raises(SystemExit):
        train(tiny_train_config(tiny_dataset, tmp_path, epochs=2, preset="table3_row8"), progress=False)


def test_init_set_swaps_the_decoder_and_keeps_the_trained_encoder(tiny_dataset, tmp_path, capsys):
    """``--init MODEL --init-set decoder=mlp``: the new model has the MLP decoder, starts from the
    init model's encoder / interaction / light weights (unchanged by a zero-epoch start), and the
    run says how many tensors were newly initialised; a bad override stops with its name."""
    a = tmp_path / "a"
    assert train(tiny_train_config(tiny_dataset, a, epochs=1), progress=False)["done"]
    init = load_checkpoint(a / "best.pt")
    b = tmp_path / "b"
    capsys.readouterr()
    assert train(tiny_train_config(tiny_dataset, b, epochs=1, init=str(a / "best.pt"), init_set="decoder=mlp",
                                   lr=0.0), progress=False)["done"]
    out = capsys.readouterr().out
    assert "--init-set decoder=mlp:" in out and "newly initialised (decoder." in out
    got = load_checkpoint(b / "last.pt")
    assert got["model_config"].decoder == "mlp" and init["model_config"].decoder == "recgraph"
    for k, v in got["model_state"].items():
        if k.startswith("encoder.") and "num_batches_tracked" not in k and "running_" not in k:
            assert torch.equal(v, init["model_state"][k]), k
    with pytest.raises(SystemExit, match="--init-set: unknown ModelConfig field 'decodr'"):
        train(tiny_train_config(tiny_dataset, tmp_path / "c", init=str(a / "best.pt"), init_set="decodr=mlp"),
              progress=False)


def test_modes_fine_tune_from_a_single_path_checkpoint(tiny_dataset, tmp_path, capsys):
    """``--init SINGLE --modes 3``: every shared weight loaded, each mode's output layer a copy of
    the single head, mode 0 without an offset; a training epoch logs the mode loss and the best
    of three paths (never worse than the most likely one); --modes on a K-mode model stops."""
    a = tmp_path / "a"
    assert train(tiny_train_config(tiny_dataset, a, epochs=1), progress=False)["done"]
    init = load_checkpoint(a / "best.pt")["model_state"]
    b = tmp_path / "b"
    capsys.readouterr()
    assert train(tiny_train_config(tiny_dataset, b, epochs=1, init=str(a / "best.pt"), modes=3, lr=0.0),
                 progress=False)["done"]
    assert "--modes 3 from the single-path" in capsys.readouterr().out
    got = load_checkpoint(b / "last.pt")
    assert got["model_config"].modes == 3
    state = got["model_state"]
    for k, v in init.items():
        if k.startswith("decoder.head.2."):
            assert torch.equal(state[k], v.repeat(3, *([1] * (v.dim() - 1)))), k
        elif "running_" not in k and "num_batches_tracked" not in k:
            assert torch.equal(state[k], v), k
    assert torch.equal(state["decoder.mode_embed"][0], torch.zeros_like(state["decoder.mode_embed"][0]))
    assert float(state["decoder.mode_embed"][1:].abs().max()) > 0
    c = tmp_path / "c"
    assert train(tiny_train_config(tiny_dataset, c, epochs=1, init=str(a / "best.pt"), modes=3), progress=False)["done"]
    head, row = [line.split(",") for line in (c / "log.csv").read_text().splitlines()]
    log = dict(zip(head, row))
    assert math.isfinite(float(log["train_mode"])) and float(log["train_mode"]) > 0
    assert float(log["val_min_ade"]) <= float(log["val_ade"]) + 1e-6
    # the shared rollout: the single head kept, its output layer copied into every mode's
    e = tmp_path / "e"
    assert train(tiny_train_config(tiny_dataset, e, epochs=1, init=str(a / "best.pt"), modes=3, lr=0.0,
                                   init_set="mode_rollout=shared"), progress=False)["done"]
    st = load_checkpoint(e / "last.pt")["model_state"]
    w = init["decoder.head.2.weight"]
    assert torch.equal(st["decoder.head.2.weight"], w) and torch.equal(st["decoder.mode_out_weight"][:w.shape[0]], w)
    assert not torch.equal(st["decoder.mode_out_weight"][w.shape[0]:], w.repeat(2, 1))
    with pytest.raises(SystemExit, match="has 3 modes, not --modes 2"):  # resuming asks for the same K
        train(tiny_train_config(tiny_dataset, c, epochs=2, init=str(a / "best.pt"), modes=2), progress=False)
    with pytest.raises(SystemExit, match="starts from a single-path model only"):
        train(tiny_train_config(tiny_dataset, tmp_path / "d", init=str(c / "last.pt"), modes=2), progress=False)
    # anchored and frozen: only the modes' output layers and the scorer move, mode 0 stays the single path
    f = tmp_path / "f"
    capsys.readouterr()
    assert train(tiny_train_config(tiny_dataset, f, epochs=1, init=str(a / "best.pt"), modes=3, lr=1e-2,
                                   init_set="mode_rollout=anchored", freeze_base=True), progress=False)["done"]
    assert "--freeze-base: 6 tensors train" in capsys.readouterr().out
    st = load_checkpoint(f / "last.pt")["model_state"]
    assert st["decoder.mode_out_weight"].shape[0] == 2 * w.shape[0]  # K - 1 mode heads
    for k, v in init.items():  # BatchNorm statistics included
        assert torch.equal(st[k], v), k
    assert not torch.equal(st["decoder.mode_out_weight"], w.repeat(2, 1))
    assert float(st["mode_scorer.net.2.weight"].abs().max()) > 0
    with pytest.raises(SystemExit, match="without --freeze-base"):
        train(tiny_train_config(tiny_dataset, c, epochs=2, init=str(a / "best.pt"), modes=3, freeze_base=True),
              progress=False)
    with pytest.raises(SystemExit, match="--freeze-base: .*no mode output layers"):
        train(tiny_train_config(tiny_dataset, tmp_path / "g", epochs=1, init=str(a / "best.pt"), modes=3,
                                freeze_base=True), progress=False)


def test_torchrun_two_processes_gloo(tiny_dataset, tmp_path):
    torchrun = os.path.join(os.path.dirname(sys.executable), "torchrun")
    assert os.path.exists(torchrun), f"{torchrun} is missing (torch, in requirements.txt, installs it)"
    out = tmp_path / "ddp"
    env = dict(os.environ, OMP_NUM_THREADS="1")
    proc = subprocess.run(
        [torchrun, "--standalone", "--nproc_per_node", "2", "-m", "tgn_ros.cli", "train",
         "--data", str(tiny_dataset), "--out", str(out), "--epochs", "1", "--batch-scenes", "2",
         "--workers", "0", "--hidden", "16", "--max-train-samples", "8", "--max-val-samples", "4",
         "--threads", "1"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    cfg = json.loads((out / "train_config.json").read_text())
    assert cfg["world_size"] == 2
    assert load_checkpoint(out / "last.pt")["epoch"] == 1


def test_mask_lights_hides_visible_lights_keeps_labels():
    import numpy as np

    from tgn_ros.scene.graph_batch import GraphBatch
    from tgn_ros.jobs.train import mask_lights
    from tgn_ros.types import NodeType

    types = [NodeType.VEHICLE, NodeType.RED_LIGHT, NodeType.GREEN_LIGHT, NodeType.UNKNOWN_LIGHT, NodeType.STOP_SIGN]
    n = len(types)
    onehot = np.eye(7, dtype=np.float32)[types]
    b = GraphBatch(onehot, np.zeros((n, 3), np.float32), np.zeros((n, 5, 6), np.float32),
                   np.zeros((n, 1, 2, 2), np.uint8), np.zeros((2, 0), np.int64), np.zeros(n, np.int64),
                   np.array([True, False, False, False, False]), [str(i) for i in range(n)],
                   np.arange(n), np.zeros(1), np.array([n]), light_labels=np.array([-1, 0, 2, 1, -1]),
                   light_hidden=np.array([False, False, False, True, False]))
    assert mask_lights(b, np.random.default_rng(0), 1.0) == 2
    t = np.argmax(b.node_types, axis=1)
    assert t.tolist() == [NodeType.VEHICLE, NodeType.UNKNOWN_LIGHT, NodeType.UNKNOWN_LIGHT,
                          NodeType.UNKNOWN_LIGHT, NodeType.STOP_SIGN]
    assert b.light_labels.tolist() == [-1, 0, 2, 1, -1] and np.allclose(b.node_types.sum(1), 1)
    assert mask_lights(b, np.random.default_rng(0), 0.0) == 0
    assert onehot[1, NodeType.RED_LIGHT] == 1.0, "the caller's arrays are not modified"
