"""Evaluation job on a real (tiny) dataset: every model gets the same actors and a full table."""
import csv
import json

import numpy as np
import pytest

from tgn_ros.config import PipelineConfig, RasterSpec
from tgn_ros.jobs import evaluate
from tgn_ros.jobs.build_dataset import build
from tgn_ros.jobs.train import TrainConfig, train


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


def _same_per_class(got_per_class, want_per_class):
    """tgn evaluate's per-class interaction figures equal a calibration report row's."""
    for c in ("IGNORING", "GOING", "YIELDING"):
        assert got_per_class[c]["support"] == want_per_class[c]["support"]
        for k in ("precision", "recall", "f1"):
            got, want = got_per_class[c][k], want_per_class[c][k]
            assert (got is None and want is None) or got == pytest.approx(want)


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
    md = (out / "eval_table.md").read_text()
    assert md.count("|") > 20
    # by speed band, the model beside constant velocity on the same actors: the bands add up to all speeds
    assert "| all | all speeds | tgn | " + str(counts["tgn"]) + " |" in md and "speed at t (m/s)" in md
    bands = doc["tgn"]["all"]["bands"]
    assert sum(b["n"] for k, b in bands.items() if k != "all speeds") == bands["all speeds"]["n"] == counts["tgn"]
    assert bands["all speeds"]["fde"] == pytest.approx(doc["tgn"]["all"]["fde"], rel=1e-6)
    assert (out / "ade_by_horizon.png").stat().st_size > 1000


def test_evaluate_scores_the_onnx_file_like_the_torchscript_file(trained, tmp_path, capsys):
    """An ``.onnx`` model (ONNX Runtime) gets the TorchScript file's figures on the same actors;
    ``--edge-probs oracle`` needs ``decode`` and is refused for it."""
    from tgn_ros.jobs import export as export_job

    data, run = trained
    pt, ox = tmp_path / "m.pt", tmp_path / "m.onnx"
    assert export_job.main([str(run / "best.pt"), "--out", str(pt)]) == 0
    assert export_job.main([str(pt), "--format", "onnx", "--out", str(ox)]) == 0
    out = tmp_path / "results"
    rc = evaluate.main(["--data", str(data), "--model", f"ts={pt}", "--model", f"onnx={ox}", "--out", str(out),
                        "--batch-scenes", "4", "--threads", "1"])
    assert rc == 0
    doc = json.loads((out / "eval.json").read_text())["results"]
    assert doc["ts"]["all"]["count"] == doc["onnx"]["all"]["count"] > 0
    for key in ("ade", "fde"):
        assert doc["onnx"]["all"][key] == pytest.approx(doc["ts"]["all"][key], abs=1e-4)
    capsys.readouterr()
    assert evaluate.main(["--data", str(data), "--model", f"onnx={ox}", "--out", str(out), "--split", "val",
                          "--edge-probs", "oracle"]) == 2
    assert "ONNX files do not hold" in capsys.readouterr().err


def test_resume_reuses_metrics_of_unchanged_models_only(trained, tmp_path, capsys):
    data, run = trained
    out = tmp_path / "results"
    args = ["--data", str(data), "--model", f"tgn={run / 'best.pt'}", "--constvel", "--out", str(out),
            "--batch-scenes", "4", "--threads", "1", "--resume"]
    assert evaluate.main(args) == 0
    first = (out / "eval_table.md").read_text()
    assert len(list((out / "cache").glob("*.json"))) == 2 and "metrics from" not in capsys.readouterr().err
    assert evaluate.main(args) == 0
    assert capsys.readouterr().err.count("metrics from") == 2
    assert (out / "eval_table.md").read_text() == first
    # another scene limit is another key: run again, not reused
    assert evaluate.main(args + ["--max-scenes", "1"]) == 0
    assert "metrics from" not in capsys.readouterr().err
    assert len(list((out / "cache").glob("*.json"))) == 4


def test_evaluate_rejects_mismatched_pipeline(trained, tmp_path, capsys):
    data, run = trained
    other = tmp_path / "other"
    other.mkdir()
    m = json.loads((data / "manifest.json").read_text())
    m["params"]["pipeline_config"]["raster"]["resolution"] = 1.0
    (other / "manifest.json").write_text(json.dumps(m))
    rc = evaluate.main(["--data", str(other), "--model", f"tgn={run / 'best.pt'}", "--out", str(tmp_path / "r")])
    assert rc == 2 and "no --data folder matches" in capsys.readouterr().err


def test_pairs_dropped_by_edge_limits_count_as_missed():
    """A model whose graph left out labelled pairs is scored as if it predicted IGNORING there."""
    import numpy as np

    from tgn_ros.scene.graph_batch import GraphBatch
    from tgn_ros.evaluation.batch_metrics import Accumulator

    b = GraphBatch(node_types=np.eye(7, dtype=np.float32)[[0, 0]], node_poses=np.zeros((2, 3), np.float32),
                   past_states=np.zeros((2, 5, 6), np.float32), rasters=np.zeros((2, 7, 4, 4), np.uint8),
                   edge_index=np.array([[0, 1], [1, 0]]), node_scene=np.zeros(2, np.int64),
                   is_actor=np.ones(2, bool), node_ids=["a", "b"], element_ids=np.full(2, -1),
                   scene_stamps=np.zeros(1), scene_sizes=np.array([2]), actor_sizes=np.ones((2, 2), np.float32),
                   future=np.zeros((2, 12, 4), np.float32), future_mask=np.zeros((2, 12), bool),
                   edge_labels=np.array([1, 2]), light_labels=np.full(2, -1), light_hidden=np.zeros(2, bool))
    out = {"traj": np.zeros((2, 12, 4), np.float32), "edge_probs": np.array([[0, 1, 0], [0, 0, 1]], np.float32),
           "light_logits": np.zeros((2, 3), np.float32)}
    acc = Accumulator(12)
    acc.add(b, out, True, False, dropped_edge_labels=np.array([5, 2, 0]))
    r = acc.result()["interactions"]
    assert r["count"] == 9
    assert r["per_class"]["GOING"]["recall"] == pytest.approx(1 / 3)      # 1 on the graph, 2 left out
    assert r["per_class"]["YIELDING"]["recall"] == pytest.approx(1.0)
    assert r["per_class"]["GOING"]["precision"] == pytest.approx(1.0)


def test_oracle_and_hard_edge_probs():
    pred = np.array([[0.2, 0.3, 0.5], [0.6, 0.3, 0.1], [0.1, 0.8, 0.1]], np.float32)
    probs = evaluate.oracle_edge_probs(pred, np.array([2, -1, 0]))
    assert probs.tolist()[0] == [0.0, 0.0, 1.0] and probs.tolist()[2] == [1.0, 0.0, 0.0]
    assert np.array_equal(probs[1], pred[1]) and pred[0, 2] == pytest.approx(0.5)
    assert evaluate.hard_edge_probs(pred).tolist() == [[0, 0, 1], [1, 0, 0], [0, 1, 0]]
    assert evaluate.hard_edge_probs(np.zeros((0, 3), np.float32)).shape == (0, 3)


def test_edge_probs_overrides_change_the_decoder_input_not_the_interaction_scores(trained, tmp_path, capsys):
    data, run = trained
    out = tmp_path / "results"  # one folder: a mode must never reuse another mode's cached metrics
    docs = {}
    for mode in ("predicted", "oracle", "hard"):
        assert evaluate.main(["--data", str(data), "--model", f"tgn={run / 'best.pt'}", "--constvel",
                              "--out", str(out), "--batch-scenes", "4", "--threads", "1", "--resume",
                              "--edge-probs", mode]) == 0
        assert "metrics from" not in capsys.readouterr().err
        docs[mode] = json.loads((out / "eval.json").read_text())
        assert docs[mode]["edge_probs"] == mode and docs[mode]["split"] == "test"
    assert "--edge-probs hard" in (out / "eval_table.md").read_text()
    pred = docs["predicted"]["results"]
    for mode in ("oracle", "hard"):
        other = docs[mode]["results"]
        assert other["constant velocity"]["all"]["ade"] == pred["constant velocity"]["all"]["ade"]
        assert other["tgn"]["interactions"] == pred["tgn"]["interactions"]
        assert other["tgn"]["all"]["count"] == pred["tgn"]["all"]["count"]
        assert other["tgn"]["all"]["ade"] != pred["tgn"]["all"]["ade"], "the typed decoder reads the override"


def _with_pair_labels(src, dst):
    """Copy of dataset ``src`` where every 4th labelled actor pair is GOING / YIELDING (the short
    ci recording has hardly any interactions; calibration needs some to fit on)."""
    import shutil

    from tgn_ros.training.dataset_shards import read_shard, write_shard

    dst.mkdir()
    shutil.copy(src / "manifest.json", dst / "manifest.json")
    for shard in {e["shard"] for e in json.loads((src / "manifest.json").read_text())["scenarios"]}:
        doc = read_shard(str(src / shard))
        k = 0
        for s in doc["samples"]:
            ei, lab = s["edge_index"], s["edge_labels"].copy()
            index = {(int(a), int(b)): e for e, (a, b) in enumerate(ei.T)}
            for e, (a, b) in enumerate(ei.T):
                r = index.get((int(b), int(a)))
                if a < b and r is not None and lab[e] >= 0 and lab[r] >= 0:
                    k += 1
                    if k % 4 == 0:
                        lab[e], lab[r] = 1, 2
            s["edge_labels"] = lab
        write_shard(str(dst / shard), doc["samples"], doc["meta"])
    return dst


def test_calibrate_writes_a_rule_that_evaluate_and_the_node_use(trained, tmp_path, capsys):
    """tgn calibrate on the val split: a new model file with the rule (weights unchanged), scored by
    tgn evaluate with the rule's labels: every labelled pair gets converse labels."""
    from tgn_ros.interactions.interaction_decision import InteractionDecision
    from tgn_ros.jobs import calibrate
    from tgn_ros.jobs.export import main as export_main
    from tgn_ros.model.export import load_model

    src, run = trained
    data = _with_pair_labels(src, tmp_path / "ds_pairs")
    model = tmp_path / "m.pt"
    assert export_main([str(run / "best.pt"), "--out", str(model)]) == 0
    out = tmp_path / "m_cal.pt"
    assert calibrate.main([str(model), "--data", str(data), "--out", str(model), "--threads", "1"]) == 2
    assert "--out must differ" in capsys.readouterr().err
    rc = calibrate.main([str(model), "--data", str(data), "--out", str(out), "--threads", "1", "--rule", "pair_margin",
                         "--objective", "f1", "--batch-scenes", "4", "--report", str(tmp_path / "cal.json")])
    assert rc == 0, capsys.readouterr().err
    rep = json.loads((tmp_path / "cal.json").read_text())
    rule = InteractionDecision.from_meta(load_model(out).meta)
    assert rule is not None and rule.threshold == pytest.approx(rep["decision"]["threshold"])
    assert rule.fitted["split"] == "val" and rule.fitted["labelled_edges"] > 0
    fitted = rep["rows"]["pair rule, fitted"]["going_yielding_macro_f1"]
    assert fitted >= rep["rows"]["pair rule, threshold 0"]["going_yielding_macro_f1"] - 1e-12
    assert InteractionDecision.from_meta(load_model(model).meta) is None
    # tgn evaluate scores the calibrated model with its rule: the fitted val figures come back
    res = tmp_path / "res"
    assert evaluate.main(["--data", str(data), "--model", f"raw={model}", "--model", f"cal={out}",
                          "--split", "val", "--out", str(res), "--batch-scenes", "4", "--threads", "1"]) == 0
    doc = json.loads((res / "eval.json").read_text())["results"]
    assert doc["raw"]["interaction_rule"] == "argmax" and doc["cal"]["interaction_rule"].startswith("calibrated")
    pc = doc["cal"]["interactions"]["per_class"]
    want = rep["rows"]["pair rule, fitted"]["per_class"]
    for c in ("GOING", "YIELDING"):
        assert pc[c]["support"] == want[c]["support"]
        for k in ("precision", "recall", "f1"):
            assert (pc[c][k] is None and want[c][k] is None) or pc[c][k] == pytest.approx(want[c][k])
    assert doc["raw"]["all"]["ade"] == pytest.approx(doc["cal"]["all"]["ade"])  # same weights


def test_calibrate_picks_the_better_rule_and_evaluate_scores_the_predicted_paths_rule(trained, tmp_path, capsys):
    """--objective f1: --rule best stores the rule with the higher validation macro F1; --rule predicted_paths
    stores that rule, and tgn evaluate with it reproduces the calibration's predicted-paths row."""
    from tgn_ros.interactions.interaction_decision import PAIR_RULE, PATHS_RULE, InteractionDecision
    from tgn_ros.jobs import calibrate
    from tgn_ros.jobs.export import main as export_main
    from tgn_ros.model.export import load_model

    src, run = trained
    data = _with_pair_labels(src, tmp_path / "ds_pairs")
    model = tmp_path / "m.pt"
    assert export_main([str(run / "best.pt"), "--out", str(model)]) == 0
    reps = {}
    for rule in ("best", PATHS_RULE):
        out = tmp_path / f"m_{rule}.pt"
        assert calibrate.main([str(model), "--data", str(data), "--out", str(out), "--threads", "1", "--rule", rule,
                               "--objective", "f1", "--batch-scenes", "4",
                               "--report", str(tmp_path / f"{rule}.json")]) == 0
        reps[rule] = json.loads((tmp_path / f"{rule}.json").read_text())
        assert InteractionDecision.from_meta(load_model(out).meta).rule == reps[rule]["decision"]["rule"]
    rows = reps["best"]["rows"]
    f_pair = rows["pair rule, fitted"]["going_yielding_macro_f1"]
    f_paths = rows["predicted paths (autolabeler v2)"]["going_yielding_macro_f1"]
    assert reps["best"]["decision"]["rule"] == (PATHS_RULE if f_paths > f_pair else PAIR_RULE)
    assert reps[PATHS_RULE]["decision"]["rule"] == PATHS_RULE
    assert reps[PATHS_RULE]["decision"]["fitted"]["pair_margin_macro_f1"] == pytest.approx(f_pair)
    assert "rule predicted_paths" in capsys.readouterr().out
    res = tmp_path / "res"
    assert evaluate.main(["--data", str(data), "--model", f"paths={tmp_path / f'm_{PATHS_RULE}.pt'}", "--split", "val",
                          "--out", str(res), "--batch-scenes", "4", "--threads", "1"]) == 0
    doc = json.loads((res / "eval.json").read_text())["results"]["paths"]
    assert "predicted paths" in doc["interaction_rule"]
    _same_per_class(doc["interactions"]["per_class"], rows["predicted paths (autolabeler v2)"]["per_class"])


def test_evaluate_map_based_rows_beside_the_models(trained, tmp_path, capsys):
    """--map-based: the map-based baseline on the same actors as every model, its most likely path
    and the best of its paths (never worse), in the table and by speed band; a scene without its map
    is an error naming it."""
    data, run = trained
    out = tmp_path / "results"
    rc = evaluate.main(["--data", str(data), "--model", f"tgn={run / 'best.pt'}", "--constvel", "--map-based",
                        "--out", str(out), "--batch-scenes", "4", "--threads", "1"])
    assert rc == 0
    doc = json.loads((out / "eval.json").read_text())["results"]
    assert set(doc) == {"constant velocity", "tgn", "map_based", "map_based, best of paths"}
    counts = {name: r["all"]["count"] for name, r in doc.items()}
    assert len(set(counts.values())) == 1 and counts["map_based"] > 0
    ml, best = doc["map_based"]["all"], doc["map_based, best of paths"]["all"]
    assert 0 < best["ade"] <= ml["ade"] + 1e-9 and best["fde"] <= ml["fde"] + 1e-9
    assert best["cr"] is None and ml["cr"] is not None  # no single path to collide
    bands = doc["map_based, best of paths"]["all"]["bands"]
    assert bands["all speeds"]["fde"] == pytest.approx(best["fde"], rel=1e-9)
    md = (out / "eval_table.md").read_text()
    assert "| map_based, best of paths | " in md and "| all | all speeds | map_based | " in md
    # without the map beside the bag
    m = json.loads((data / "manifest.json").read_text())
    moved = tmp_path / "ds"
    moved.mkdir()
    for e in m["scenarios"]:
        e["bag"] = str(tmp_path / "elsewhere" / "x.mcap")
    for f in data.iterdir():
        if f.is_file() and f.name != "manifest.json":
            (moved / f.name).write_bytes(f.read_bytes())
    (moved / "manifest.json").write_text(json.dumps(m))
    rc = evaluate.main(["--data", str(moved), "--constvel", "--map-based", "--out", str(tmp_path / "r2"),
                        "--batch-scenes", "4", "--threads", "1"])
    assert rc == 2 and "no map" in capsys.readouterr().err


def test_calibrate_precision_objective_gates_every_set_or_abstains(trained, tmp_path):
    """--objective precision (default) on two sets: each rule's gate keeps GOING / YIELDING precision
    >= --min-precision on both, the stored rule is the one the report names, and tgn evaluate with it
    reproduces the gated row; a precision no gate reaches makes the model abstain."""
    from tgn_ros.interactions.interaction_decision import PAIR_RULE, PATHS_RULE, InteractionDecision
    from tgn_ros.jobs import calibrate
    from tgn_ros.jobs.export import main as export_main
    from tgn_ros.model.export import load_model

    src, run = trained
    data = _with_pair_labels(src, tmp_path / "ds_pairs")
    model = tmp_path / "m.pt"
    assert export_main([str(run / "best.pt"), "--out", str(model)]) == 0
    out = tmp_path / "m_prec.pt"
    assert calibrate.main([str(model), "--data", str(data), "--data", str(data), "--out", str(out), "--threads", "1",
                           "--rule", PAIR_RULE, "--min-precision", "0.3", "--batch-scenes", "4",
                           "--report", str(tmp_path / "prec.json")]) == 0
    rep = json.loads((tmp_path / "prec.json").read_text())
    assert len(rep["sets"]) == 2 and rep["decision"]["fitted"]["min_precision"] == 0.3
    rule = InteractionDecision.from_meta(load_model(out).meta)
    gate = rep["rows"]["pair rule, precision gate"]
    if rule.abstain:
        assert gate["threshold"] is None and gate["marked_going"] == 0
    else:
        assert rule.rule == PAIR_RULE and rule.threshold == pytest.approx(gate["threshold"])
        for s in rep["sets"].values():
            pc = s["rows"]["pair rule, precision gate"]["per_class"]
            assert all(pc[c]["precision"] is None or pc[c]["precision"] >= 0.3 for c in ("GOING", "YIELDING"))
        res = tmp_path / "res"
        assert evaluate.main(["--data", str(data), "--model", f"cal={out}", "--split", "val", "--out", str(res),
                              "--batch-scenes", "4", "--threads", "1"]) == 0
        pc = json.loads((res / "eval.json").read_text())["results"]["cal"]["interactions"]["per_class"]
        one = next(iter(rep["sets"].values()))["rows"]["pair rule, precision gate"]["per_class"]  # the set given twice
        assert pc["GOING"]["support"] == one["GOING"]["support"] == gate["per_class"]["GOING"]["support"] // 2
        assert pc["GOING"]["recall"] == pytest.approx(one["GOING"]["recall"])
    # precision 1.0 on labels no rule gets all right: the stored rule abstains, publishing nothing
    off = tmp_path / "m_off.pt"
    assert calibrate.main([str(model), "--data", str(data), "--out", str(off), "--threads", "1",
                           "--min-precision", "1.0", "--batch-scenes", "4", "--report", str(tmp_path / "off.json")]) == 0
    rep = json.loads((tmp_path / "off.json").read_text())
    rule = InteractionDecision.from_meta(load_model(off).meta)
    gates = [rep["rows"][f"{r}, precision gate"]["threshold"] for r in ("pair rule", "predicted paths",
                                                                         "predicted modes")]
    assert rule.abstain == all(g is None for g in gates)
    if rule.abstain:
        assert rule.rule == PATHS_RULE and rep["rows"]["predicted paths, precision gate"]["marked_going"] == 0


def test_evaluate_scores_several_futures_for_every_predictor(trained, tmp_path):
    """A K = 3 model (fine-tuned from the single-path one) with its modes, the single-path model,
    constant velocity (K = 1) and map_based (its paths and confidences): minADE_K / minFDE_K never
    above the most likely path's ADE / FDE, miss rate and brier-minFDE, the path deviation at 1, 2,
    3 and 5 s, and the table of several futures."""
    data, run = trained
    k_run = tmp_path / "k3"
    assert train(TrainConfig(data=str(data), out=str(k_run), epochs=1, batch_scenes=4, workers=0, threads=1,
                             max_train_samples=8, max_val_samples=4, init=str(run / "best.pt"), modes=3),
                 progress=False)["done"]
    out = tmp_path / "results"
    rc = evaluate.main(["--data", str(data), "--model", f"tgn={run / 'best.pt'}", "--model", f"k3={k_run / 'best.pt'}",
                        "--constvel", "--map-based", "--out", str(out), "--batch-scenes", "4", "--threads", "1"])
    assert rc == 0
    doc = json.loads((out / "eval.json").read_text())["results"]
    mm = {name: r["all"]["multimodal"] for name, r in doc.items()}
    assert mm["k3"]["k"] == 3 and mm["tgn"]["k"] == 1 and mm["constant velocity"]["k"] == 1
    assert mm["map_based, best of paths"]["k"] >= 1
    for name, r in mm.items():
        assert r["count"] == doc[name]["all"]["count"] > 0, name
        assert r["ade"] == pytest.approx(doc[name]["all"]["ade"], rel=1e-6) or name == "map_based, best of paths"
        assert r["min_ade"] <= r["ade"] + 1e-9 and r["min_fde"] <= r["fde"] + 1e-9, name
        assert 0.0 <= r["miss_rate"] <= 1.0 and r["brier_min_fde"] >= r["min_fde"] - 1e-9, name
        assert set(r["deviation"]) == {"1s", "2s", "3s", "5s"}
        if r["deviation_count"]:
            d = [r["deviation"][h] for h in ("1s", "2s", "3s", "5s")]
            assert all(x >= 0 for x in d), name
    one = mm["tgn"]
    assert one["min_ade"] == pytest.approx(one["ade"]) and one["brier_min_fde"] == pytest.approx(one["fde"])
    assert mm["k3"]["brier_min_fde"] > mm["k3"]["min_fde"]  # confidences below 1
    md = (out / "eval_table.md").read_text()
    assert "Several futures" in md and "| k3 | 3 | " in md and "| map_based | " in md


def test_calibrate_modes_rule_on_a_k_mode_model_and_evaluate_reproduces_it(trained, tmp_path):
    """A K = 3 model: --rule predicted_modes stores the modes rule (ungated with --objective f1,
    gated with the precision objective), and tgn evaluate with it reproduces the calibration's rows."""
    from tgn_ros.interactions.interaction_decision import MODES_RULE, InteractionDecision
    from tgn_ros.jobs import calibrate
    from tgn_ros.jobs.export import main as export_main
    from tgn_ros.model.export import load_model

    src, run = trained
    data = _with_pair_labels(src, tmp_path / "ds_pairs")
    k_run = tmp_path / "k3"
    assert train(TrainConfig(data=str(data), out=str(k_run), epochs=1, batch_scenes=4, workers=0, threads=1,
                             max_train_samples=8, max_val_samples=4, init=str(run / "best.pt"), modes=3),
                 progress=False)["done"]
    model = tmp_path / "k3.pt"
    assert export_main([str(k_run / "best.pt"), "--out", str(model)]) == 0
    for objective, pairs, row in (("f1", "off", "predicted modes (autolabeler v2)"),
                                  ("precision", "off", "predicted modes, precision gate"),
                                  ("precision", "on", "predicted modes, precision gate, element pairs")):
        out = tmp_path / f"k3_{objective}_{pairs}.pt"
        report = tmp_path / f"{objective}_{pairs}.json"
        assert calibrate.main([str(model), "--data", str(data), "--out", str(out), "--threads", "1", "--rule",
                               MODES_RULE, "--objective", objective, "--min-precision", "0.2", "--batch-scenes", "4",
                               "--element-pairs", pairs, "--report", str(report)]) == 0
        rep = json.loads(report.read_text())
        rule = InteractionDecision.from_meta(load_model(out).meta)
        assert rule.rule == MODES_RULE and rule.needs_modes
        assert (rule.min_confidence is None) == (objective == "f1" or rule.abstain)
        assert rule.element_pairs == (pairs == "on" and not rule.abstain)
        res = tmp_path / f"res_{objective}_{pairs}"
        assert evaluate.main(["--data", str(data), "--model", f"cal={out}", "--split", "val", "--out", str(res),
                              "--batch-scenes", "4", "--threads", "1"]) == 0
        doc = json.loads((res / "eval.json").read_text())["results"]["cal"]
        _same_per_class(doc["interactions"]["per_class"], rep["rows"][row]["per_class"])


def test_calibrate_element_pairs_keep_the_pairs_a_traffic_element_regulates(trained, tmp_path, monkeypatch):
    """--element-pairs auto: where the confident wrong labels are between vehicles without a traffic
    element neighbour, the rule restricted to element pairs reaches the precision and is stored
    (version 3); off: the unrestricted rule, whose gate must then lie above every wrong label."""
    from tgn_ros.interactions.interaction_decision import PATHS_RULE, InteractionDecision
    from tgn_ros.jobs import calibrate
    from tgn_ros.jobs.export import main as export_main
    from tgn_ros.model.export import load_model

    _, run = trained
    model = tmp_path / "m.pt"
    assert export_main([str(run / "best.pt"), "--out", str(model)]) == 0
    n = 40
    margin = np.linspace(0.1, 4.0, n)
    regulated = np.arange(n) % 3 == 0                  # every third pair has an element neighbour each
    cand = np.ones(n, np.int64)                         # every pair a GOING candidate, right only where
    labels = np.where(regulated, 1, 0).astype(np.int64)  # an element regulates it (the top pair among them)
    e = calibrate.LabelledEdges("recs (v2)", labels, margin, cand, cand, cand, cand, margin, regulated, 1)
    empty = calibrate.LabelledEdges("recs (v1)", *(np.zeros(0, t) for t in (np.int64, np.float64, np.int64, np.int64,
                                                                           np.int64, np.int64, np.float64, bool)))
    monkeypatch.setattr(calibrate, "recording_edges", lambda lm, d, split: [empty, e])
    recs = tmp_path / "recs"
    recs.mkdir()
    got = {}
    for pairs, confidence in (("auto", 0.95), ("off", 0.0), ("off", 0.95)):
        out = tmp_path / f"{pairs}_{confidence}.pt"
        rep = calibrate.calibrate(str(model), [str(recs)], str(out), rule=PATHS_RULE, labels="v2", element_pairs=pairs,
                                  precision_confidence=confidence)
        got[pairs, confidence] = (InteractionDecision.from_meta(load_model(out).meta), rep)
    auto, rep = got["auto", 0.95]  # 14 of 14 right: precise with 95 % confidence
    assert auto.element_pairs and not auto.abstain and auto.to_meta()["version"] == 3
    row = rep["rows"]["predicted paths, precision gate, element pairs"]
    assert row["marked_going"] == regulated.sum() and row["per_class"]["GOING"]["precision"] == 1.0
    off, rep = got["off", 0.0]  # the top 4 pairs hold 2 right ones; below them precision stays under 0.5
    assert not off.element_pairs and margin[-5] < off.min_confidence < margin[-4]
    assert rep["rows"]["predicted paths, precision gate"]["marked_going"] == 4
    sure, rep = got["off", 0.95]  # 2 of 4 (or 1 of 1) right is no precision of 0.5 with 95 % confidence
    assert sure.abstain and rep["decision"]["fitted"]["precision_confidence"] == 0.95


def test_calibrate_labels_picks_the_recordings_autolabel_versions(trained, tmp_path, monkeypatch):
    """--labels v2: a recording folder gives its v2 set only, so a v1 set no gate makes precise
    enough does not make the model abstain; both (default) keeps the two."""
    from tgn_ros.jobs import calibrate
    from tgn_ros.jobs.export import main as export_main
    from tgn_ros.model.export import load_model
    from tgn_ros.interactions.interaction_decision import InteractionDecision

    _, run = trained
    model = tmp_path / "m.pt"
    assert export_main([str(run / "best.pt"), "--out", str(model)]) == 0
    n = 40
    margin = np.linspace(0.1, 4.0, n)
    going = np.arange(n) >= 20                        # v2: the confident half is GOING, as predicted
    pred = np.where(going, 1, 0).astype(np.int64)
    none = np.zeros(n, bool)  # no pair with an element neighbour: the element-pair variants publish nothing
    v1 = calibrate.LabelledEdges("recs (v1)", np.where(going, 0, 1).astype(np.int64), margin, pred, pred, pred, pred,
                                 margin, none, 1)
    v2 = calibrate.LabelledEdges("recs (v2)", pred.copy(), margin, pred, pred, pred, pred, margin, none, 1)
    monkeypatch.setattr(calibrate, "recording_edges", lambda lm, d, split: [v1, v2])
    recs = tmp_path / "recs"
    recs.mkdir()
    both = calibrate.calibrate(str(model), [str(recs)], str(tmp_path / "both.pt"))
    only = calibrate.calibrate(str(model), [str(recs)], str(tmp_path / "v2.pt"), labels="v2")
    assert set(both["sets"]) == {"recs (v1)", "recs (v2)"} and set(only["sets"]) == {"recs (v2)"}
    assert InteractionDecision.from_meta(load_model(tmp_path / "both.pt").meta).abstain
    rule = InteractionDecision.from_meta(load_model(tmp_path / "v2.pt").meta)
    assert not rule.abstain and rule.fitted["recording_labels"] == "v2"
    with pytest.raises(ValueError):
        calibrate.calibrate(str(model), [str(recs)], str(tmp_path / "x.pt"), labels="v3")
