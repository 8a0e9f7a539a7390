"""Where the model runs (``tgn_ros.model.device``): the node parameter ``device`` and
``tgn evaluate --device``.  This machine has no GPU, so the GPU requests must fail clearly and
``auto`` must fall back to the CPU; ``run_model`` on the CPU is unchanged."""
import pytest
import torch

from tgn_ros.model.device import module_device, resolve_device
from tgn_ros.predictor import run_model


def test_resolve_device_cpu_and_auto_without_gpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device(" CPU ") == torch.device("cpu")
    assert resolve_device("auto") == torch.device("cpu")


def test_resolve_device_gpu_requests_fail_clearly_without_gpu(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for name in ("cuda", "cuda:0", "cuda:3"):
        with pytest.raises(ValueError, match="no usable GPU"):
            resolve_device(name)
    with pytest.raises(ValueError, match="must be an integer"):
        resolve_device("cuda:first")
    with pytest.raises(ValueError, match="expected one of"):
        resolve_device("tpu")


def test_resolve_device_with_a_gpu_checks_the_index(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    assert resolve_device("auto") == torch.device("cuda", 0)
    assert resolve_device("cuda") == torch.device("cuda", 0)
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    with pytest.raises(ValueError, match="out of range"):
        resolve_device("cuda:2")


def test_module_device():
    assert module_device(torch.nn.Linear(2, 2)) == torch.device("cpu")
    assert module_device(torch.nn.ReLU()) == torch.device("cpu")  # no tensors
    assert module_device(object()) == torch.device("cpu")        # e.g. an ONNX Runtime runner
    meta = torch.nn.Linear(2, 2, device="meta")
    assert module_device(meta) == torch.device("meta")


class _Echo(torch.nn.Module):
    """A stand-in model: traj from the node poses, edge outputs from the edge index."""

    def forward(self, node_types, node_poses, past_states, rasters, edge_index):
        n, e = node_poses.shape[0], edge_index.shape[1]
        traj = node_poses[:, None, :2].repeat(1, 12, 2)
        return {"traj": traj, "light_logits": node_types[:, :3],
                "edge_logits": edge_index.t().float().repeat(1, 2)[:, :3], "edge_probs": torch.ones(e, 3)}


def _inputs(n=3, e=4):
    g = torch.Generator().manual_seed(0)
    return {"node_types": torch.eye(7)[torch.zeros(n, dtype=torch.long)],
            "node_poses": torch.randn(n, 3, generator=g), "past_states": torch.randn(n, 5, 6, generator=g),
            "rasters": torch.zeros(n, 7, 4, 4, dtype=torch.uint8),
            "edge_index": torch.randint(0, n, (2, e), generator=g)}


def test_run_model_on_the_cpu_is_the_same_with_or_without_the_device():
    x = _inputs()
    a = run_model(_Echo(), x, node_bucket=4, edge_bucket=8)
    b = run_model(_Echo(), x, node_bucket=4, edge_bucket=8, device=torch.device("cpu"))
    assert set(a) == set(b)
    for k in a:
        assert a[k].device.type == "cpu" and torch.equal(a[k], b[k]), k
    assert a["traj"].shape == (3, 12, 4) and a["edge_logits"].shape == (4, 3)


def test_evaluate_rejects_a_gpu_it_does_not_have(tmp_path, capsys, monkeypatch):
    from tgn_ros.jobs import evaluate

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    rc = evaluate.main(["--data", str(tmp_path), "--constvel", "--out", str(tmp_path / "r"), "--device", "cuda"])
    assert rc == 2 and "--device: device 'cuda': no usable GPU" in capsys.readouterr().err
