"""TorchScript export / load round trip, named load errors, checkpoints, the ``tgn export`` job."""
import json
import zipfile

import pytest
import torch

from tgn_ros.config import PipelineConfig, RasterSpec
from tgn_ros.jobs import export as export_job
from tgn_ros.model.config import pipeline_for, preset
from tgn_ros.model.export import (ModelLoadError, build_meta, export_model, load_checkpoint, load_model,
                                  model_from_checkpoint, quiet_torchscript, save_checkpoint)
from tgn_ros.model.registry import build_model
from tgn_ros.types import NodeType

torch.set_num_threads(1)
pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:DeprecationWarning")

RES = 2.0  # 40 m x 40 m field of view at 2 m/px -> 20 x 20 rasters


def small(name="tgn", **kw):
    pipe = pipeline_for(preset(name), resolution=RES)
    return preset(name, pipe, hidden=16, edge_hidden=8, cnn_channels=8, **kw), pipe


def inputs(cfg, n_actors=3, n_elements=1, seed=0):
    g = torch.Generator().manual_seed(seed)
    n = n_actors + n_elements
    types = torch.zeros(n, 7)
    types[:n_actors, NodeType.VEHICLE] = 1
    types[n_actors:, NodeType.STOP_SIGN] = 1
    past = torch.randn(n, 5, 6, generator=g)
    past[..., 4:] = 1
    pairs = [(i, j) for i in range(n_actors) for j in range(n_actors) if i != j]
    pairs += [(k, 0) for k in range(n_actors, n)] + [(0, k) for k in range(n_actors, n)]
    return {"node_types": types, "node_poses": torch.randn(n, 3, generator=g) * 10, "past_states": past,
            "rasters": (torch.rand(n, cfg.raster_channels, cfg.raster_height, cfg.raster_width, generator=g) > 0.7)
            .to(torch.uint8) * 255,
            "edge_index": torch.tensor(pairs, dtype=torch.int64).reshape(-1, 2).t().contiguous()}


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    cfg, pipe = small()
    torch.manual_seed(0)
    model = build_model(cfg)
    path = export_model(model, cfg, pipe, tmp_path_factory.mktemp("m") / "model.pt",
                        extra_meta={"manifest_hash": "abc123", "note": "test"})
    return model.eval(), cfg, pipe, path


@pytest.mark.parametrize("name", ["tgn", "table3_row5b", "table3_row6", "spagnn", "rasternet", "constvel"])
def test_round_trip_outputs_equal(name, tmp_path):
    cfg, pipe = small(name)
    torch.manual_seed(0)
    model = build_model(cfg).train()
    path = export_model(model, cfg, pipe, tmp_path / "m.pt")
    assert model.training  # mode restored
    loaded = load_model(path)
    model.eval()
    for n_a, n_e in ((1, 0), (3, 1), (2, 2)):
        x = inputs(cfg, n_a, n_e)
        with torch.no_grad():
            a, b = model(**x), loaded.module(**x)
        for k in a:
            torch.testing.assert_close(a[k], b[k], rtol=1e-5, atol=1e-5)
    assert loaded.model_config == cfg and loaded.pipeline_config == pipe
    fast = load_model(path, optimize=True)  # frozen + optimized for inference: same outputs
    x = inputs(cfg, 3, 1)
    with torch.no_grad():
        a, b = model(**x), fast.module(**x)
        c = fast.module.decode(*x.values(), None, None)
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(a[k], c[k], rtol=1e-4, atol=1e-5)


def test_metadata_contents_and_decode(exported):
    model, cfg, pipe, path = exported
    loaded = load_model(path)
    meta = loaded.meta
    assert meta["format"] == "tgn_ros.model" and meta["format_version"] == 1
    assert meta["manifest_hash"] == loaded.manifest_hash == "abc123" and meta["extra"] == {"note": "test"}
    assert meta["history"] == 5 and meta["horizon"] == 12 and meta["dt"] == 0.5
    assert meta["raster"] == {"channels": 7, "height": 20, "width": 20, "resolution": RES}
    assert meta["class_names"]["interaction"] == ["IGNORING", "GOING", "YIELDING"]
    assert meta["class_names"]["light"] == ["RED", "YELLOW", "GREEN"]
    assert meta["class_names"]["node_type"][3] == "RED_LIGHT"
    assert PipelineConfig.from_dict(meta["pipeline_config"]) == pipe
    x = inputs(cfg)
    e = x["edge_index"].shape[1]
    probs = torch.eye(3)[torch.full((e,), 2)]
    over = torch.tensor([-1, -1, -1, int(NodeType.YIELD_SIGN)])
    with torch.no_grad():
        a = model.decode(*x.values(), probs, over)
        b = loaded.module.decode(*x.values(), probs, over)
    torch.testing.assert_close(a["traj"], b["traj"])
    with zipfile.ZipFile(path) as zf:
        assert "archive/extra/meta.json" in zf.namelist()


def test_export_refuses_mismatched_pipeline(tmp_path):
    cfg, _ = small()
    other = PipelineConfig(raster=RasterSpec(resolution=1.0))
    with pytest.raises(ValueError, match="raster_height"):
        export_model(build_model(cfg), cfg, other, tmp_path / "m.pt")
    assert not (tmp_path / "m.pt").exists()


# ------------------------------------------------------------------------------------ load errors
_SCRIPTED = {}


def _save_with_meta(model, path, meta_text):
    if id(model) not in _SCRIPTED:  # script once per model: keeps the parametrized cases fast
        _SCRIPTED[id(model)] = torch.jit.script(model.eval())
    scripted = _SCRIPTED[id(model)]
    with quiet_torchscript():
        if meta_text is None:
            torch.jit.save(scripted, str(path))
        else:
            torch.jit.save(scripted, str(path), _extra_files={"meta.json": meta_text})
    return path


def test_load_errors_name_the_file(exported, tmp_path):
    model, cfg, pipe, path = exported
    data = path.read_bytes()

    missing = tmp_path / "nope.pt"
    with pytest.raises(ModelLoadError, match="nope.pt.*not found"):
        load_model(missing)
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"this is not a model" * 100)
    with pytest.raises(ModelLoadError, match="junk.pt.*not a TorchScript archive"):
        load_model(junk)
    cut = tmp_path / "cut.pt"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelLoadError, match="cut.pt"):
        load_model(cut)
    # flip bytes inside a stored member: the zip's CRC check catches it
    corrupt = tmp_path / "corrupt.pt"
    with zipfile.ZipFile(path) as zf:
        info = max(zf.infolist(), key=lambda i: i.file_size)
    buf = bytearray(data)
    start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra) + 64
    buf[start:start + 16] = bytes(16)
    corrupt.write_bytes(bytes(buf))
    with pytest.raises(ModelLoadError, match="corrupt.pt"):
        load_model(corrupt)
    no_meta = _save_with_meta(model, tmp_path / "nometa.pt", None)
    with pytest.raises(ModelLoadError, match="nometa.pt.*no meta.json"):
        load_model(no_meta)
    bad_json = _save_with_meta(model, tmp_path / "badjson.pt", "{not json")
    with pytest.raises(ModelLoadError, match="badjson.pt.*not valid JSON"):
        load_model(bad_json)


@pytest.mark.parametrize("change, message", [
    (lambda m: m.update(format_version=99), "unsupported format_version 99"),
    (lambda m: m.update(format="other"), "format is 'other'"),
    (lambda m: m.pop("model_config"), "lacks fields"),
    (lambda m: m["model_config"].update(hiden=3), "unknown fields"),
    (lambda m: m["model_config"].update(decoder="gpt"), "decoder"),
    (lambda m: m["model_config"].update(raster_width=64), "raster_width"),
    (lambda m: m["pipeline_config"]["raster"].update(resolution=0.5), "raster_height"),
    (lambda m: m["pipeline_config"].update(raster={"colour": 1}), "bad pipeline_config"),
    (lambda m: m.update(horizon=10), "horizon"),
    (lambda m: m["class_names"].update(light=["GREEN", "YELLOW", "RED"]), "class_names"),
    (lambda m: m.update(manifest_hash=5), "manifest_hash"),
])
def test_bad_metadata_is_a_load_error(exported, tmp_path, change, message):
    model, cfg, pipe, _ = exported
    meta = json.loads(json.dumps(build_meta(cfg, pipe)))
    change(meta)
    path = _save_with_meta(model, tmp_path / "bad.pt", json.dumps(meta))
    with pytest.raises(ModelLoadError, match=message) as info:
        load_model(path)
    assert "bad.pt" in str(info.value)


# ------------------------------------------------------------------------------------ checkpoints
def test_checkpoint_round_trip_and_errors(tmp_path):
    cfg, pipe = small()
    torch.manual_seed(1)
    model = build_model(cfg)
    opt = torch.optim.Adam(model.parameters())
    path = save_checkpoint(tmp_path / "c.ckpt", model, cfg, pipe, manifest_hash="h1", optimizer=opt, epoch=3, step=40)
    ckpt = load_checkpoint(path)
    assert ckpt["model_config"] == cfg and ckpt["pipeline_config"] == pipe
    assert ckpt["manifest_hash"] == "h1" and ckpt["epoch"] == 3 and ckpt["step"] == 40 and "optimizer_state" in ckpt
    restored, _ = model_from_checkpoint(path)
    x = inputs(cfg)
    with torch.no_grad():
        torch.testing.assert_close(restored(**x)["traj"], model.eval()(**x)["traj"])
    with pytest.raises(ModelLoadError, match="missing.ckpt.*not found"):
        load_checkpoint(tmp_path / "missing.ckpt")
    (tmp_path / "junk.ckpt").write_bytes(b"\x00" * 50)
    with pytest.raises(ModelLoadError, match="junk.ckpt.*cannot be read"):
        load_checkpoint(tmp_path / "junk.ckpt")
    torch.save({"hello": 1}, tmp_path / "other.ckpt")
    with pytest.raises(ModelLoadError, match="other.ckpt.*not a tgn_ros checkpoint"):
        load_checkpoint(tmp_path / "other.ckpt")
    bad = torch.load(path, weights_only=True)
    bad["model_config"]["hidden"] = 32  # weights no longer fit
    torch.save(bad, tmp_path / "mismatch.ckpt")
    with pytest.raises(ModelLoadError, match="mismatch.ckpt.*do not fit"):
        model_from_checkpoint(tmp_path / "mismatch.ckpt")


# ------------------------------------------------------------------------------------ tgn export
def test_export_job_random_init_is_seeded(tmp_path, capsys):
    args = ["--random-init", "--config", "table3_row8", "--resolution", str(RES), "--set", "hidden=16",
            "--set", "edge_hidden=8", "--set", "cnn_channels=8"]
    assert export_job.main(args + ["--seed", "3", "--out", str(tmp_path / "a.pt")]) == 0
    assert export_job.main(args + ["--seed", "3", "--out", str(tmp_path / "b.pt")]) == 0
    assert export_job.main(args + ["--seed", "4", "--out", str(tmp_path / "c.pt")]) == 0
    assert "wrote" in capsys.readouterr().out
    a, b, c = (load_model(tmp_path / f"{k}.pt") for k in "abc")
    assert a.model_config.decoder == "mlp" and a.model_config.raster_height == 20
    assert a.meta["extra"]["random_init"] is True and a.meta["extra"]["seed"] == 3
    x = inputs(a.model_config)
    with torch.no_grad():
        ta, tb, tc = (m.module(**x)["traj"] for m in (a, b, c))
    torch.testing.assert_close(ta, tb)
    assert (ta - tc).abs().max() > 1e-6


def test_export_job_from_checkpoint_and_errors(tmp_path, capsys):
    cfg, pipe = small("table3_row2")
    torch.manual_seed(2)
    model = build_model(cfg)
    save_checkpoint(tmp_path / "c.ckpt", model, cfg, pipe, manifest_hash="m42", epoch=7)
    assert export_job.main([str(tmp_path / "c.ckpt"), "--out", str(tmp_path / "m.pt")]) == 0
    loaded = load_model(tmp_path / "m.pt")
    assert loaded.manifest_hash == "m42" and loaded.meta["extra"]["epoch"] == 7
    assert loaded.pipeline_config.raster.elements_in_raster and loaded.model_config.raster_channels == 13
    x = inputs(cfg, 2, 0)
    with torch.no_grad():
        torch.testing.assert_close(loaded.module(**x)["traj"], model.eval()(**x)["traj"])
    capsys.readouterr()
    assert export_job.main([str(tmp_path / "none.ckpt"), "--out", str(tmp_path / "x.pt")]) == 2
    assert "none.ckpt" in capsys.readouterr().err
    assert export_job.main(["--random-init", "--config", "nope", "--out", str(tmp_path / "x.pt")]) == 2
    assert "unknown --config" in capsys.readouterr().err
    assert export_job.main(["--random-init", "--set", "hidden", "--out", str(tmp_path / "x.pt")]) == 2
    assert export_job.main(["--out", str(tmp_path / "x.pt")]) == 2
    assert not (tmp_path / "x.pt").exists()


def test_shipped_model_weights_fit_this_code(shipped_model, tmp_path):
    """The shipped model's weights load strictly into ``build_model`` of its config, and that
    model (eager, and scripted again by this code) gives the shipped module's outputs."""
    shipped = load_model(shipped_model)
    model = build_model(shipped.model_config).eval()
    derived = set(dict(model.named_buffers())) - set(model.state_dict())  # non-persistent: from the config
    state = {k: v for k, v in shipped.module.state_dict().items() if k not in derived}
    model.load_state_dict(state, strict=True)
    again = load_model(export_model(model, shipped.model_config, shipped.pipeline_config, tmp_path / "again.pt"))
    x = inputs(shipped.model_config, n_actors=6, n_elements=2)
    with torch.no_grad():
        ref = shipped.module(**x)
        for out in (model(**x), again.module(**x)):
            for k in ref:
                tol = 1e-5 if k == "mode_traj" else 1e-6  # K modes: float32 order of operations
                torch.testing.assert_close(out[k], ref[k], rtol=tol, atol=tol)
