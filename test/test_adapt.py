"""``tgn adapt``: the split by recording, the checks before any training, a whole run of a tiny
model on tiny synthetic recordings, resuming, the dataset build on 1 and 2 local workers, the
Ray switch and the mixing of other datasets."""
import importlib
import importlib.util
import json
import os
import re
import shutil

import pytest

from adapt_helpers import tiny_model, write_lights_only, write_recording, write_site, write_site_map
from tgn_ros.adaptation.mix import mixed_manifest
from tgn_ros.adaptation.recipe import best_epoch, should_stop
from tgn_ros.adaptation.recordings import AdaptInputError
from tgn_ros.adaptation.split import split_recordings
from tgn_ros.config import PipelineConfig, RasterSpec
from tgn_ros.jobs.adapt import dataset_pipeline, main as adapt_main
from tgn_ros.jobs.build_dataset import build
from tgn_ros.jobs.train import TrainConfig, train
from tgn_ros.model.cv_blend import CVBlend
from tgn_ros.model.export import load_model, write_meta
from tgn_ros.model.onnx_runtime import load_onnx_model
from tgn_ros.training.dataset_shards import read_shard
from tgn_ros.training.parallel import RAY_MISSING, RayUnavailable, resolve_engine

FAST = ["--epochs", "1", "--workers", "1", "--loader-workers", "0", "--threads", "1", "--batch-scenes", "4",
        "--no-progress"]


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """Five 10 s recordings on one map, and a tiny untrained model."""
    root = tmp_path_factory.mktemp("site")
    write_site(str(root / "data"), 5)
    return root / "data", tiny_model(root / "tiny.pt")


def test_split_by_recording_is_deterministic_and_disjoint():
    names = [f"k729_{i:03d}" for i in range(25)]
    split = split_recordings(list(reversed(names)))
    assert split == split_recordings(names)  # the names decide, not their order
    sides = {s: sorted(n for n, v in split.items() if v == s) for s in ("train", "val", "test")}
    assert {s: len(v) for s, v in sides.items()} == {"train": 17, "val": 3, "test": 5}
    assert sides["test"] == [f"k729_{i:03d}" for i in (2, 7, 12, 17, 22)]  # every fifth, spread
    named = split_recordings(names, val=["k729_000"], test=["k729_001", "k729_024"])
    assert [n for n, v in named.items() if v != "train"] == ["k729_000", "k729_001", "k729_024"]
    assert split_recordings(["a", "b", "c"]) == {"a": "train", "b": "test", "c": "val"}
    with pytest.raises(AdaptInputError, match="too few recordings.*a, b"):
        split_recordings(["a", "b"])
    with pytest.raises(AdaptInputError, match="none left to hold out for validation"):
        split_recordings(["a", "b"], rule="info", info_splits={"a": "train", "b": "test"})
    with pytest.raises(AdaptInputError, match="none left to train on"):
        split_recordings(["a", "b", "c"], val=["a"], test=["b", "c"])
    with pytest.raises(AdaptInputError, match="no recording named zz"):
        split_recordings(names, test=["zz"])
    with pytest.raises(AdaptInputError, match="both --val and --test"):
        split_recordings(names, val=["k729_003"], test=["k729_003"])
    info = split_recordings(["a", "b", "c"], rule="info", info_splits={"a": "val", "b": "train", "c": "test"})
    assert info == {"a": "val", "b": "train", "c": "test"}


def test_early_stopping_counts_the_initial_model_as_epoch_0():
    assert best_epoch([2.0, 1.5, 1.6, 1.4]) == 3
    assert best_epoch([1.0, 1.5, 1.2]) == 0 and should_stop([1.0, 1.5, 1.2], 2)
    assert not should_stop([2.0, 1.5, 1.6], 2) and should_stop([2.0, 1.5, 1.6, 1.7], 2)
    assert not should_stop([1.0, 2.0, 3.0, 4.0], 0)
    assert best_epoch([float("nan"), 3.0]) == 1


@pytest.mark.parametrize("bad", ["no_ground_truth", "too_short", "other_map", "too_few"])
def test_bad_input_is_an_error_naming_the_recording_before_training(site, tmp_path, capsys, bad):
    data, model = site
    folder = tmp_path / "data"
    if bad == "too_few":
        os.makedirs(folder)
        m, _ = write_site_map(str(folder))
        for i in range(2):
            write_recording(str(folder), f"rec_{i}", m, index=i)
        expect = r"too few recordings to hold out validation and test ones: 2 \(rec_0, rec_1\)"
    else:
        shutil.copytree(data, folder)
        if bad == "no_ground_truth":
            write_lights_only(str(folder), "lights_only")
            expect = r"recording lights_only \(.*lights_only.mcap\): no ground truth"
        elif bad == "too_short":
            m, _ = write_site_map(str(folder))
            write_recording(str(folder), "short_one", m, seconds=6.0)
            expect = "recording short_one .*too short: its longest track spans 5.9 s, one sample needs 8 s"
        else:
            m, _ = write_site_map(str(folder), name="other", with_light=False)
            write_recording(str(folder), "elsewhere", m, map_file="other.json.gz")
            expect = "recording elsewhere .*on another map"
    out = tmp_path / "out"
    args = [str(folder), "--out", str(out), "--init", model, "--map", str(folder / "map.json.gz")] + FAST
    assert adapt_main(args) == 2
    err = capsys.readouterr().err
    assert re.search(expect, err), err
    assert not (out / "dataset").exists() and not (out / "train").exists()
    if bad == "too_short":  # left out by name, the rest passes the checks
        assert adapt_main(args + ["--exclude", "short_one", "--stop-after", "check"]) == 0
        assert "recording short_one left out (--exclude)" in capsys.readouterr().err


def test_adapt_runs_resumes_and_records_what_it_adapted_on(site, tmp_path, capsys):
    data, model = site
    out = tmp_path / "out"
    m, _ = write_site_map(str(tmp_path))  # scenes from elsewhere, built at the model's pipeline
    others = [write_recording(str(tmp_path), f"other_{i}", m, index=i) for i in range(2)]
    build(others, str(tmp_path / "mix"), dataset_pipeline(load_model(model).pipeline_config), 0.5, 1, progress=False)
    base = [str(data), "--out", str(out), "--init", model, "--test", "rec_4", "--mix", str(tmp_path / "mix")] + FAST
    # dataset only, then one epoch trained by `tgn train` with the written command (as torchrun would)
    assert adapt_main(base + ["--epochs", "2", "--stop-after", "dataset"]) == 0
    assert not (out / "train").exists()
    command = (out / "train_command.txt").read_text().split()
    assert command[:2] == ["tgn", "train"] and "--init" in command and "--preset" in command
    manifest = json.loads((out / "dataset" / "manifest.json").read_text())
    sides = {e["name"]: e["split"] for e in manifest["scenarios"]}
    assert sides == {"rec_0": "train", "rec_1": "train", "rec_2": "val", "rec_3": "train"}  # rec_4: test only
    flags = dict(zip(command[2::2], command[3::2]))
    cfg = TrainConfig(data=flags["--data"], out=flags["--out"], preset=flags["--preset"], epochs=1,
                      batch_scenes=4, lr=3e-4, workers=0, threads=1, init=model, class_weight_power=0.5,
                      element_drop_prob=0.7, state_noise_pos=0.3, state_noise_vel=1.0, state_drop_prob=0.1,
                      actor_edge_radius=0.0, max_actor_neighbors=0,
                      encoder_lr_scale=float(flags["--encoder-lr-scale"]))
    assert train(cfg, progress=False)["done"]
    capsys.readouterr()
    assert adapt_main(base + ["--epochs", "2"]) == 0
    err = capsys.readouterr().err
    assert "[dataset] complete, skipped" in err and "report:" in err
    mixed = json.loads((out / "stages.json").read_text())["stages"]["dataset"]["mix"]
    trained = json.loads((out / "train" / "train_config.json").read_text())["train_samples"]
    assert mixed["mixed_samples"] > 0 and trained == mixed["site_train_samples"] + mixed["mixed_samples"]
    log = (out / "train" / "log.csv").read_text().splitlines()
    assert [r.split(",")[0] for r in log[1:]] == ["1", "2"]  # epoch 1 was not trained again
    meta = load_model(str(out / "model.pt")).meta["extra"]["adaptation"]
    assert meta["recordings"] == {"train": ["rec_0", "rec_1", "rec_3"], "val": ["rec_2"], "test": ["rec_4"]}
    assert meta["init"] == "tiny.pt" and len(meta["recording_sha256"]) == 5
    assert load_onnx_model(str(out / "model.onnx")).meta["extra"]["adaptation"]["recordings"] == meta["recordings"]
    # one val recording holds too few samples to fit a blend on, and the initial model has none
    blend = json.loads((out / "stages.json").read_text())["stages"]["blend"]
    assert blend["blended"] is False and "too few" in blend["reason"]
    assert CVBlend.from_meta(load_model(str(out / "model.pt")).meta) is None
    report = json.loads((out / "report.json").read_text())
    assert len(report["val"]) == 3 and report["chosen_epoch"] == meta["chosen_epoch"]
    assert meta["chosen_epoch"] == best_epoch([v["ade"] for v in report["val"]])
    assert meta["val_ade"] == report["val"][meta["chosen_epoch"]]["ade"]
    rows = report["test"]["metrics"]["all"]
    assert {"adapted", "initial", "constant velocity", "map_based"} <= set(rows) and rows["adapted"]["n"] > 0
    assert "moving" in report["test"]["speed_bands"]
    md = (out / "report.md").read_text()
    assert "| all | adapted |" in md and "rec_4" in md and "By speed band" in md
    assert (out / "fde_by_speed_band.png").stat().st_size > 0 and (out / "eval" / "fde_by_subset.png").is_file()
    # the same command again: every stage skipped, nothing retrained
    stamp = os.path.getmtime(out / "model.pt")
    assert adapt_main(base + ["--epochs", "2"]) == 0
    err = capsys.readouterr().err
    for stage in ("dataset", "train", "export", "calibrate", "blend", "onnx", "evaluate"):
        assert f"[{stage}] complete, skipped" in err
    assert os.path.getmtime(out / "model.pt") == stamp
    # a model stage that runs again makes the ones after it run again (the ONNX file, the evaluation)
    log = json.loads((out / "stages.json").read_text())
    del log["stages"]["blend"]
    (out / "stages.json").write_text(json.dumps(log))
    assert adapt_main(base + ["--epochs", "2"]) == 0
    err = capsys.readouterr().err
    assert "[calibrate] complete, skipped" in err and "[blend] complete, skipped" not in err
    assert "[onnx] complete, skipped" not in err and "[evaluate] complete, skipped" not in err
    assert {"blend", "onnx", "evaluate"} <= set(json.loads((out / "stages.json").read_text())["stages"])
    # other settings in the same folder are refused
    assert adapt_main(base + ["--epochs", "2", "--seed", "1"]) == 2
    assert "other settings (seed)" in capsys.readouterr().err


def test_an_epoch_worse_than_the_initial_model_on_val_is_not_kept(site, tmp_path, capsys):
    data, tiny = site
    blend = CVBlend((1.0, 10.0), (0.9, 0.2))
    model = str(write_meta(tiny, tmp_path / "tiny_blend.pt", {"cv_blend": blend.to_meta()}))
    out = tmp_path / "out"
    head = [str(data), "--out", str(out), "--init", model, "--lr", "5", "--patience", "1", "--epochs", "3"]
    assert adapt_main(head + ["--stop-after", "export"] + FAST[2:]) == 0
    assert "[train] epoch 0 chosen" in capsys.readouterr().err
    log = (out / "train" / "log.csv").read_text().splitlines()
    assert len(log) == 2  # one epoch, worse on val: stopped (patience 1)
    init, adapted = load_model(model).module.state_dict(), load_model(str(out / "model_uncalibrated.pt")).module.state_dict()
    assert all(bool((init[k] == adapted[k]).all()) for k in init)
    assert load_model(str(out / "model_uncalibrated.pt")).meta["extra"]["adaptation"]["chosen_epoch"] == 0
    assert not (out / "model.pt").exists()  # --stop-after export
    # too few val samples to fit a blend on: the initial model's is kept, in both files
    assert adapt_main(head + ["--stop-after", "onnx"] + FAST[2:]) == 0
    assert "the initial model's is kept" in capsys.readouterr().err
    assert json.loads((out / "stages.json").read_text())["stages"]["blend"]["blended"] == "initial"
    assert CVBlend.from_meta(load_model(str(out / "model.pt")).meta) == blend
    assert CVBlend.from_meta(load_onnx_model(str(out / "model.onnx")).meta) == blend


def test_two_local_workers_build_the_same_shards_as_one(site, tmp_path):
    data, _ = site
    bags = sorted(str(p) for p in data.glob("*.mcap"))[:3]
    config = PipelineConfig(raster=RasterSpec(resolution=4.0))
    splits = {bags[0]: "val"}
    one = build(bags, str(tmp_path / "one"), config, 1.0, workers=1, progress=False, splits=splits)
    two = build(bags, str(tmp_path / "two"), config, 1.0, workers=2, progress=False, splits=splits)
    strip = lambda m: [{k: v for k, v in e.items() if k != "seconds"} for e in m["scenarios"]]
    assert strip(one) == strip(two) and one["scenarios"][0]["split"] == "val"
    for e in one["scenarios"]:
        a = (tmp_path / "one" / e["shard"]).read_bytes()
        assert a == (tmp_path / "two" / e["shard"]).read_bytes(), e["shard"]
        assert len(read_shard(str(tmp_path / "one" / e["shard"]))["samples"]) == e["samples"] > 0


def test_ray_tasks_build_the_same_shards_as_one_local_worker(site, tmp_path):
    """The Ray engine (where Ray is installed: the optional extra; skipped otherwise): one task
    per recording on a local Ray instance gives the shards and entries of one local worker."""
    if importlib.util.find_spec("ray") is None:
        pytest.skip("Ray not installed")
    ray = importlib.import_module("ray")
    data, _ = site
    bags = sorted(str(p) for p in data.glob("*.mcap"))[:3]
    config = PipelineConfig(raster=RasterSpec(resolution=4.0))
    one = build(bags, str(tmp_path / "one"), config, 1.0, workers=1, progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, ignore_reinit_error=True)
    try:
        on_ray = build(bags, str(tmp_path / "ray"), config, 1.0, workers=1, progress=False, engine="ray")
    finally:
        ray.shutdown()
    strip = lambda m: [{k: v for k, v in e.items() if k != "seconds"} for e in m["scenarios"]]
    assert strip(one) == strip(on_ray) and len(one["scenarios"]) == 3
    for e in one["scenarios"]:
        assert (tmp_path / "one" / e["shard"]).read_bytes() == (tmp_path / "ray" / e["shard"]).read_bytes(), e["shard"]


def test_ray_is_optional():
    said = []
    assert resolve_engine("auto", log=said.append, installed=False) == "local" and said == [RAY_MISSING]
    assert resolve_engine("auto", installed=True) == "ray"
    assert resolve_engine("off", installed=True) == "local"
    with pytest.raises(RayUnavailable):
        resolve_engine("on", installed=False)


def _fake_dataset(folder, shards, pipeline, split="train"):
    os.makedirs(folder)
    entries = [{"name": f"s{i}", "shard": f"s{i}.pkl", "split": split, "samples": n} for i, n in enumerate(shards)]
    with open(os.path.join(folder, "manifest.json"), "w") as f:
        json.dump({"params": {"stride": 1.0, "pipeline_config": pipeline}, "scenarios": entries}, f)


def test_mix_reaches_the_share_and_refuses_other_settings(tmp_path):
    pipe = PipelineConfig(raster=RasterSpec(resolution=1.0)).to_dict()
    _fake_dataset(str(tmp_path / "site"), [50, 50], pipe)
    _fake_dataset(str(tmp_path / "sumo"), [10] * 20, pipe)
    m = mixed_manifest(str(tmp_path / "site"), [str(tmp_path / "sumo")], 0.3, 0, str(tmp_path / "mixed"))
    mixed = [e for e in m["scenarios"] if e.get("mixed_from")]
    assert m["mix"]["mixed_samples"] == 50 and len(mixed) == 5 and abs(m["mix"]["share"] - 50 / 150) < 1e-9
    assert all(os.path.isabs(e["shard"]) for e in m["scenarios"])
    again = mixed_manifest(str(tmp_path / "site"), [str(tmp_path / "sumo")], 0.3, 0, str(tmp_path / "mixed2"))
    assert again["scenarios"] == m["scenarios"]  # seeded
    other = PipelineConfig(raster=RasterSpec(resolution=2.0)).to_dict()
    _fake_dataset(str(tmp_path / "coarse"), [10], other)
    with pytest.raises(AdaptInputError, match="coarse: built with other settings.*raster.resolution"):
        mixed_manifest(str(tmp_path / "site"), [str(tmp_path / "coarse")], 0.3, 0, str(tmp_path / "mixed3"))
