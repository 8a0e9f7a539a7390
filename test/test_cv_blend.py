"""Speed-dependent blend with constant velocity (tgn_ros.model.cv_blend, model.path_checks,
jobs.fit_cv_blend)."""
import json
import os

import numpy as np
import pytest

from adapt_helpers import tiny_model, write_recording, write_site_map
from tgn_ros.jobs.fit_cv_blend import BlendSet, band_scores, fit_blend, fit_into, main as fit_main, objective
from tgn_ros.model.cv_blend import CVBlend, apply_cv_blend, knots_for_bands
from tgn_ros.model.export import load_model
from tgn_ros.model.kinematic_fallback import FallbackSpec
from tgn_ros.model.path_checks import checked_paths

DT = 0.5
T = DT * np.arange(1, 13)


def _past(speeds):
    past = np.zeros((len(speeds), 5, 6), np.float32)
    past[:, :, 4:6] = 1.0
    past[:, -1, 3] = speeds  # velocity along node-frame y
    return past


def test_blend_checks_its_knots_and_round_trips():
    for speeds, weights in (((), ()), ((1.0, 2.0), (1.0,)), ((2.0, 1.0), (1.0, 1.0)), ((1.0,), (1.5,)),
                            ((float("nan"),), (1.0,)), ((-1.0,), (1.0,))):
        with pytest.raises(ValueError):
            CVBlend(speeds, weights)
    b = CVBlend((1.0, 3.0), (1.0, 0.0), {"sets": ["a"]})
    assert CVBlend.from_meta({"cv_blend": b.to_meta()}) == b
    assert CVBlend.from_meta({}) is None
    with pytest.raises(ValueError):
        CVBlend.from_meta({"cv_blend": [1, 2]})
    np.testing.assert_allclose(b.weight(np.array([0.0, 2.0, 5.0, np.nan])), [1.0, 0.5, 0.0, 1.0])
    assert knots_for_bands([0, 1, 3, 6, 10, 15]) == (0.5, 2.0, 4.5, 8.0, 12.5, 17.5)


def test_blend_moves_each_path_toward_constant_velocity():
    past = _past([2.0, 10.0, 10.0])
    traj = np.zeros((3, 12, 4), np.float32)
    traj[:, :, 0] = 3.0                         # every path 3 m to the side of constant velocity
    traj[:, :, 1] = past[:, -1, 3][:, None] * T
    traj[:, :, 3] = past[:, -1, 3][:, None]
    blend = CVBlend((2.0, 10.0), (1.0, 0.5))
    rows = np.array([True, True, False])        # node 2 is not the model's (an element, a fallback)
    out = apply_cv_blend(traj, past, rows, DT, blend)
    np.testing.assert_allclose(out[0], traj[0])             # weight 1 at 2 m/s: the model's path
    np.testing.assert_allclose(out[1, :, 0], 1.5)           # weight 0.5: halfway to constant velocity
    np.testing.assert_allclose(out[1, :, 1], 10.0 * T, rtol=1e-6)
    np.testing.assert_allclose(out[2], traj[2])
    assert out.dtype == traj.dtype
    modes = np.stack([traj, traj], axis=1)      # (N, K, T, 4): every mode the same way
    np.testing.assert_allclose(apply_cv_blend(modes, past, rows, DT, blend)[:, 1], out)
    assert apply_cv_blend(traj, past, rows, DT, None) is traj


def test_checked_paths_blends_the_model_paths_only():
    past = _past([10.0, 10.0])
    rasters = np.zeros((2, 7, 8, 8), np.uint8)
    traj = np.zeros((2, 12, 4), np.float32)
    traj[:, :, 1] = 10.0 * T
    traj[0, :, 0] = 2.0                         # plausible: 2 m to the side
    traj[1, :, 1] = 10.0 * T + 0.5 * 6.0 * T ** 2  # implausible: 6 m/s^2 -> constant velocity
    spec = FallbackSpec(max_accel=2.0, max_lateral_accel=0.0, standing_speed=0.0)
    out, reason = checked_paths({"traj": traj}, past, rasters, np.ones(2, bool), None, DT, spec,
                                CVBlend((0.0,), (0.25,)))
    assert reason.tolist() == [0, 1]
    np.testing.assert_allclose(out["traj"][0, :, 0], 0.5)   # a quarter of the model's offset
    np.testing.assert_allclose(out["traj"][1, :, 1], 10.0 * T, rtol=1e-6)  # the fallback, unblended
    k = {"traj": traj[:, None].repeat(2, 1)[:, 0], "mode_traj": traj[:, None].repeat(2, 1),
         "mode_logits": np.zeros((2, 2), np.float32)}
    mk, reason_k = checked_paths(k, past, rasters, np.ones(2, bool), None, DT, spec, CVBlend((0.0,), (0.25,)))
    assert reason_k.tolist() == [0, 1]
    np.testing.assert_allclose(mk["mode_traj"][0, 0], out["traj"][0])  # the most likely mode blended
    np.testing.assert_allclose(mk["mode_traj"][0, 1], traj[0])          # the other one the model's
    np.testing.assert_allclose(mk["traj"], mk["mode_traj"][:, 0])
    np.testing.assert_allclose(mk["mode_probs"][1], [1.0, 0.0])


def _set(name, speed, model_err, n=40):
    """A BlendSet of ``n`` samples at ``speed`` whose model path is ``model_err`` m beside the truth
    and whose constant velocity is 1 m on the other side (the node's and the baseline's alike)."""
    gt = np.zeros((n, 12, 2))
    gt[:, :, 1] = speed * T
    model, cv = gt.copy(), gt.copy()
    model[:, :, 0] += model_err
    cv[:, :, 0] -= 1.0
    band = {2.0: 1, 12.0: 4}[speed]
    return BlendSet(name, gt, model, cv, cv.copy(), np.full(n, speed), np.full(n, band))


def test_fit_keeps_the_model_where_it_wins_and_constant_velocity_where_it_loses():
    sets = [_set("a", 2.0, 0.2), _set("b", 12.0, 3.0)]
    blend = fit_blend(sets, step=0.05, min_samples=20)
    # the truth lies between the model (m off to one side) and CV (1 m to the other), at
    # w = 1 / (1 + m): slow, 0.2 m off, 0.83 (mostly the model); fast, 3 m off, 0.25 (mostly CV)
    np.testing.assert_allclose(blend.weight(np.array([2.0, 12.0])), [1 / 1.2, 0.25], atol=0.03)
    model_only = CVBlend((0.0,), (1.0,))
    assert objective(sets, blend, 20) < objective(sets, model_only, 20)
    scores = band_scores(sets, blend, 20)
    assert set(scores) == {"a / 1-3", "b / 10-15"} and all(v < 1.0 for v in scores.values())
    assert band_scores(sets, blend, 41) == {}      # too few samples in every cell
    with pytest.raises(ValueError, match="too few"):
        fit_into("unused.pt", sets, "unused_out.pt", min_samples=41)


def test_fit_cv_blend_job_writes_the_blend_the_predictor_applies(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    m, _ = write_site_map(str(site))
    for i in range(2):
        bag = write_recording(str(site), f"rec_{i}", m, index=i)
        info_path = bag + ".info.json"
        with open(info_path) as f:
            info = json.load(f)
        info["split"] = "val"
        with open(info_path, "w") as f:
            json.dump(info, f)
    model = tiny_model(tmp_path / "tiny.pt")
    out = tmp_path / "blended.pt"
    report = tmp_path / "report.json"
    assert fit_main([model, "--data", str(site), "--out", str(out), "--min-samples", "1",
                     "--report", str(report)]) == 0
    lm = load_model(str(out))
    blend = CVBlend.from_meta(lm.meta)
    assert blend is not None and len(blend.speeds) == 6 and blend.fitted["sets"] == ["site"]
    assert blend.fitted["score_blend"] <= blend.fitted["score_model"]
    rows = json.load(open(report))["rows"]
    assert {r["band"] for r in rows} >= {"all speeds"}
    # the input model is kept, the weights are the same, and bad arguments are refused
    assert load_model(model).meta.get("cv_blend") is None
    assert fit_main([model, "--data", str(site), "--out", model]) == 2
    assert fit_main([model, "--data", str(tmp_path / "none"), "--out", str(tmp_path / "x.pt")]) == 1
    assert not os.path.exists(tmp_path / "x.pt")


def test_predictor_applies_the_model_blend_on_the_map_frame_paths(tmp_path):
    """Predictor(cv_blend=True) on a model with a blend = c + w (m - c) of its own paths (m) and
    constant velocity (c, a blend of weight 0), the step to the map frame being affine."""
    from msg_adapters.scenario import read_scenario
    from tgn_ros.evaluation.runner import predict_record
    from tgn_ros.model.export import write_meta

    site = tmp_path / "site"
    site.mkdir()
    m, _ = write_site_map(str(site))
    rec = read_scenario(write_recording(str(site), "rec", m, index=3))
    model = tiny_model(tmp_path / "tiny.pt")
    blend = CVBlend((0.5, 8.0), (0.9, 0.3))
    path = write_meta(model, tmp_path / "blended.pt", {"cv_blend": blend.to_meta()})
    lm = load_model(str(path))
    spec = FallbackSpec(max_accel=0.0, max_lateral_accel=0.0, standing_speed=0.0)
    own = predict_record(rec, lm, cv_blend=False, fallback=spec)
    flat = predict_record(rec, lm, cv_blend=CVBlend((0.0,), (0.0,)), fallback=spec)
    mixed = predict_record(rec, lm, fallback=spec)
    checked = 0
    for a, c, b in zip(own, flat, mixed):
        assert a.actor_ids == c.actor_ids == b.actor_ids
        if not a.actor_ids:
            continue
        speed = np.linalg.norm(c.positions[:, 1] - c.positions[:, 0], axis=-1) / DT
        w = blend.weight(speed)[:, None, None]
        np.testing.assert_allclose(b.positions, c.positions + w * (a.positions - c.positions), atol=1e-3)
        checked += len(a.actor_ids)
    assert checked > 0
