"""Evaluation job on a real (tiny) dataset: every model gets the same actors and a full table."""
import csv
import json

import numpy as np
import pytest

from tgn_ros.config import PipelineConfig, RasterSpec
from tgn_ros.jobs import evaluate
from tgn_ros.jobs.build_dataset import build
from tgn_ros.jobs.train import TrainConfig, train

pytest.importorskip("msg_adapters.scenario")


@pytest.fixture(scope="module")
def trained(ci_bag, tmp_path_factory):
    root = tmp_path_factory.mktemp("eval")
    data = root / "ds"
    build([str(ci_bag)], str(data), PipelineConfig(raster=RasterSpec(resolution=2.0)), stride=1.0,
          workers=1, progress=False)
    m = json.loads((data / "manifest.json").read_text())
    e = m["scenarios"][0]
    m["scenarios"] = [dict(e, split="train"), dict(e, split="val"), dict(e, split="test")]
    (data / "manifest.json").write_text(json.dumps(m))
    run = root / "run"
    train(TrainConfig(data=str(data), out=str(run), epochs=1, batch_scenes=4, workers=0, hidden=16,
                      max_train_samples=8, max_val_samples=4, threads=1), progress=False)
    return data, run


def test_evaluate_writes_comparable_table(trained, tmp_path):
    data, run = trained
    out = tmp_path / "results"
    rc = evaluate.main(["--data", str(data), "--model", f"tgn={run / 'best.pt'}", "--constvel",
                        "--out", str(out), "--batch-scenes", "4", "--threads", "1"])
    assert rc == 0
    doc = json.loads((out / "eval.json").read_text())["results"]
    assert set(doc) == {"constant velocity", "tgn"}
    counts = {name: r["all"]["count"] for name, r in doc.items()}
    assert len(set(counts.values())) == 1 and counts["tgn"] > 0, "every model is scored on the same actors"
    for r in doc.values():
        assert r["all"]["ade"] > 0 and r["all"]["fde"] >= 0 and len(r["all"]["ade_by_horizon"]) == 12
        # ADE is the mean of the per-horizon errors, FDE the last one
        assert r["all"]["ade"] == pytest.approx(np.mean(r["all"]["ade_by_horizon"]), rel=1e-6)
        assert r["all"]["fde"] == pytest.approx(r["all"]["ade_by_horizon"][-1], rel=1e-6)
    assert "interactions" in doc["tgn"] and "interactions" not in doc["constant velocity"]
    rows = list(csv.reader((out / "eval_table.csv").open()))
    assert rows[0][0] == "model" and len(rows) == 3
    assert (out / "eval_table.md").read_text().count("|") > 20
    assert (out / "ade_by_horizon.png").stat().st_size > 1000


def test_evaluate_rejects_mismatched_pipeline(trained, tmp_path, capsys):
    data, run = trained
    other = tmp_path / "other"
    other.mkdir()
    m = json.loads((data / "manifest.json").read_text())
    m["params"]["pipeline_config"]["raster"]["resolution"] = 1.0
    (other / "manifest.json").write_text(json.dumps(m))
    rc = evaluate.main(["--data", str(other), "--model", f"tgn={run / 'best.pt'}", "--out", str(tmp_path / "r")])
    assert rc == 2 and "no --data folder matches" in capsys.readouterr().err
