"""Counterfactuals (paper 4.4) on the SUMO ``ci`` bag with a seeded random-init model exported by
the real export code: spec parsing, forced interactions and light flips touch exactly what they
should, joint assignments, and the ``tgn whatif`` command."""
import itertools

import numpy as np
import pytest
import torch

from tgn_ros.whatif import counterfactual as cf
from tgn_ros.whatif.counterfactual_specs import parse_force, parse_light
from tgn_ros.types import Interaction, LightState, NodeType

AT = 12.0  # s from the bag start: 3 actors and 4 traffic lights in the ci scene


@pytest.fixture(scope="module", autouse=True)
def _threads():
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    from tgn_ros.jobs.export import main as export_main

    path = tmp_path_factory.mktemp("whatif_model") / "tgn_fast_r2.pt"
    assert export_main(["--random-init", "--config", "tgn_fast", "--resolution", "2.0", "--seed", "0",
                        "--out", str(path)]) == 0
    return path


@pytest.fixture(scope="module")
def model(model_path):
    from tgn_ros.model.export import load_model

    return load_model(model_path)


@pytest.fixture(scope="module")
def scene(ci_bag, model):
    """(record, batch, predictor, stamp) at AT."""
    from msg_adapters.scenario import read_scenario
    from tgn_ros.jobs.whatif import build_graph, resolve_stamp

    record = read_scenario(str(ci_bag))
    stamp = resolve_stamp(AT, record.span)
    batch, predictor = build_graph(record, model, stamp)
    assert batch.is_actor.sum() >= 3 and cf.light_index(batch), "ci scene changed: pick another AT"
    return record, batch, predictor, stamp


def _actors(batch):
    return [batch.node_ids[k] for k in np.flatnonzero(batch.is_actor)]


def _base(model, batch):
    with torch.no_grad():
        return model.module(**batch.to_tensors())


def _edge(batch, a, b):
    rows = {nid: k for k, nid in enumerate(batch.node_ids)}
    src, dst = batch.edge_index
    e = np.flatnonzero((src == rows[a]) & (dst == rows[b]))
    assert len(e) == 1
    return int(e[0])


# ------------------------------------------------------------------------------ parsing
def test_parse_force_and_light():
    assert parse_force("4:yield:2") == ("4", Interaction.YIELDING, "2")
    assert parse_force(" 4:GO:2 ") == ("4", Interaction.GOING, "2")
    assert parse_force("4:Ignore:2") == ("4", Interaction.IGNORING, "2")
    assert parse_force("veh:1:yields:veh:2") == ("veh:1", Interaction.YIELDING, "veh:2")
    assert parse_light("3:green") == (3, LightState.GREEN)
    assert parse_light("element:12:RED") == (12, LightState.RED)
    assert parse_light("7:Unknown") == (7, LightState.UNKNOWN)
    for bad in ("4:yeld:2", "4:yield", ":yield:2", "4:yield:", "4-yield-2", "4:yield:4", ""):
        with pytest.raises(ValueError, match="--force"):
            parse_force(bad)
    for bad in ("3:blue", "x:green", "green", ":green", "3:"):
        with pytest.raises(ValueError, match="--light"):
            parse_light(bad)


# ------------------------------------------------------------------------------ forcing
def test_force_sets_exactly_the_two_edges_and_moves_the_pair(model, scene):
    _, batch, predictor, stamp = scene
    a, b = _actors(batch)[:2]
    base_out = _base(model, batch)
    probs, override = cf.apply_overrides(batch, base_out, [f"{a}:yield:{b}"], [])
    fwd, back = _edge(batch, a, b), _edge(batch, b, a)
    assert probs[fwd].tolist() == [0.0, 0.0, 1.0]   # a -> b YIELDING
    assert probs[back].tolist() == [0.0, 1.0, 0.0]  # b -> a GOING
    others = np.setdiff1d(np.arange(batch.num_edges), [fwd, back])
    assert torch.equal(probs[others], base_out["edge_probs"][others])
    assert (override == -1).all()
    # the same pair said the other way round, and a tuple spec, give the same override
    same, _ = cf.apply_overrides(batch, base_out, [f"{b}:go:{a}"], [])
    assert torch.equal(same, probs)
    tup, _ = cf.apply_overrides(batch, base_out, [(a, Interaction.YIELDING, b)], [])
    assert torch.equal(tup, probs)

    base, pert = cf.counterfactual(model, batch, [f"{a}:yield:{b}"], [])
    # base = the node's own inference path
    ref = predictor.infer(batch, stamp)
    assert base.actor_ids == ref.actor_ids
    np.testing.assert_allclose(base.positions, ref.positions, atol=1e-5)
    # the decoder saw the forced probabilities; every other edge is the model's prediction
    np.testing.assert_allclose(pert.edge_probs[[fwd, back]], [[0, 0, 1], [0, 1, 0]])
    np.testing.assert_allclose(pert.edge_probs[others], base.edge_probs[others], atol=1e-7)
    disp = cf.displacement(base, pert)
    assert max(disp[a][0], disp[b][0]) > 1e-3, disp
    assert set(disp) == set(base.actor_ids)
    # and forcing the opposite gives yet another prediction
    _, opp = cf.counterfactual(model, batch, [f"{b}:yield:{a}"], [])
    assert np.abs(opp.positions - pert.positions).max() > 1e-4


def test_bad_ids_name_the_culprit(model, scene):
    _, batch, _, _ = scene
    a, b = _actors(batch)[:2]
    base_out = _base(model, batch)
    with pytest.raises(ValueError, match="'99999' is not an actor"):
        cf.apply_overrides(batch, base_out, [f"{a}:yield:99999"], [])
    elem = next(batch.node_ids[k] for k in np.flatnonzero(~batch.is_actor))
    with pytest.raises(ValueError, match="traffic element, not an actor"):
        cf.apply_overrides(batch, base_out, [f"{a}:yield:{elem}"], [])
    with pytest.raises(ValueError, match="contradictory forces"):
        cf.apply_overrides(batch, base_out, [f"{a}:yield:{b}", f"{b}:yield:{a}"], [])
    with pytest.raises(ValueError, match="traffic light 99999 is not in the graph"):
        cf.apply_overrides(batch, base_out, [], ["99999:green"])
    types = np.argmax(batch.node_types, axis=1)
    signs = [int(batch.element_ids[k]) for k in np.flatnonzero(~batch.is_actor) if types[k] == NodeType.STOP_SIGN]
    if signs:
        with pytest.raises(ValueError, match=f"element {signs[0]} is a stop sign"):
            cf.apply_overrides(batch, base_out, [], [f"{signs[0]}:green"])


# ------------------------------------------------------------------------------ lights
def test_light_flip_changes_only_that_node(model, scene):
    _, batch, _, _ = scene
    lights = cf.light_index(batch)
    lid, row = sorted(lights.items())[0]
    types = np.argmax(batch.node_types, axis=1)
    new = LightState.GREEN if types[row] != NodeType.GREEN_LIGHT else LightState.RED
    base_out = _base(model, batch)
    probs, override = cf.apply_overrides(batch, base_out, [], [f"{lid}:{new.name.lower()}"])
    expect = np.full(batch.num_nodes, -1)
    expect[row] = NodeType.GREEN_LIGHT if new == LightState.GREEN else NodeType.RED_LIGHT
    assert override.tolist() == expect.tolist()
    assert torch.equal(probs, base_out["edge_probs"])  # no force: edge probabilities untouched

    res = cf.counterfactual_outputs(model, batch, [], [(lid, new)])
    k = res.perturbed.light_ids.index(lid)
    assert res.perturbed.light_input[k] == new and res.base.light_input[k] != new
    assert [s for i, s in enumerate(res.perturbed.light_input) if i != k] == \
        [s for i, s in enumerate(res.base.light_input) if i != k]
    # the flip reaches the model: embeddings, hence edge probabilities and trajectories, change
    assert np.abs(res.perturbed.edge_probs - res.base.edge_probs).max() > 1e-6
    assert np.abs(res.perturbed.positions - res.base.positions).max() > 1e-6


def test_force_on_top_of_a_light_flip_keeps_the_flipped_scenes_probabilities(model, scene):
    _, batch, _, _ = scene
    a, b = _actors(batch)[:2]
    lid = sorted(cf.light_index(batch))[0]
    res = cf.counterfactual_outputs(model, batch, [f"{a}:go:{b}"], [f"{lid}:unknown"])
    t = batch.to_tensors()
    with torch.no_grad():
        flipped = model.module.decode(t["node_types"], t["node_poses"], t["past_states"], t["rasters"],
                                      t["edge_index"], None, res.node_type_override)["edge_probs"]
    fwd, back = _edge(batch, a, b), _edge(batch, b, a)
    others = np.setdiff1d(np.arange(batch.num_edges), [fwd, back])
    assert res.edge_probs[fwd].tolist() == [0.0, 1.0, 0.0] and res.edge_probs[back].tolist() == [0.0, 0.0, 1.0]
    assert torch.allclose(res.edge_probs[others], flipped[others], atol=1e-7)


# ------------------------------------------------------------------------------ joint assignments
def _pair_q(batch, p, a, b):
    """q over (a goes, a yields, ignore) by hand: mean of the two directed edges."""
    f, r = p[_edge(batch, a, b)], p[_edge(batch, b, a)]
    return np.array([(f[1] + r[2]) / 2, (f[2] + r[1]) / 2, (f[0] + r[0]) / 2])


def test_joint_assignments_sorted_masses_and_distinct_trajectories(model, scene):
    _, batch, _, _ = scene
    joint = cf.joint_assignments(model, batch, top_k=5, max_edges=3)
    masses = [j.probability for j in joint]
    assert len(joint) == 5
    assert masses == sorted(masses, reverse=True) and all(m > 0 for m in masses)
    assert sum(masses) <= 1 + 1e-9
    keys = [tuple(sorted(j.assignment.items())) for j in joint]
    assert len(set(keys)) == len(keys), "assignments repeat"
    for x, y in itertools.combinations(joint, 2):
        assert np.abs(x.predictions.positions - y.predictions.positions).max() > 1e-6
    # mass = product of the pairs' q (mean rule), the decoder saw those pairs one-hot both ways
    base_p = _base(model, batch)["edge_probs"].numpy().astype(np.float64)
    for j in joint:
        mass = 1.0
        pairs = {tuple(sorted((s, d), key=batch.node_ids.index)) for s, d in j.assignment}
        assert len(j.assignment) == 2 * len(pairs) == 6
        for a, b in pairs:
            lab = j.assignment[(a, b)]
            assert j.assignment[(b, a)] == {Interaction.GOING: Interaction.YIELDING,
                                            Interaction.YIELDING: Interaction.GOING,
                                            Interaction.IGNORING: Interaction.IGNORING}[lab]
            mass *= _pair_q(batch, base_p, a, b)[{Interaction.GOING: 0, Interaction.YIELDING: 1,
                                                   Interaction.IGNORING: 2}[lab]]
            e = _edge(batch, a, b)
            assert j.predictions.edge_probs[e].tolist() == np.eye(3)[int(lab)].tolist()
        assert j.probability == pytest.approx(mass, rel=1e-6)
    # all 3**3 assignments: masses sum to one
    every = cf.joint_assignments(model, batch, top_k=100, max_edges=3)
    assert len(every) == 27 and sum(j.probability for j in every) == pytest.approx(1.0, abs=1e-9)
    # nothing uncertain enough (threshold 0) -> the model's own prediction, mass 1
    (only,) = cf.joint_assignments(model, batch, top_k=5, ignore_threshold=0.0)
    assert only.probability == 1.0 and only.assignment == {}
    base = cf.counterfactual(model, batch)[0]
    np.testing.assert_allclose(only.predictions.positions, base.positions, atol=1e-5)
    with pytest.raises(ValueError, match="max_edges"):
        cf.joint_assignments(model, batch, max_edges=11)


def test_joint_assignments_keep_forced_pairs_fixed(model, scene):
    _, batch, _, _ = scene
    a, b = _actors(batch)[:2]
    joint = cf.joint_assignments(model, batch, top_k=3, max_edges=6, forces=[f"{a}:yield:{b}"])
    fwd = _edge(batch, a, b)
    for j in joint:
        assert (a, b) not in j.assignment and (b, a) not in j.assignment
        assert j.predictions.edge_probs[fwd].tolist() == [0.0, 0.0, 1.0]


# ------------------------------------------------------------------------------ tgn whatif
def test_whatif_cli_writes_pngs(ci_bag, model_path, scene, tmp_path, capsys):
    from tgn_ros.jobs.whatif import main

    _, batch, _, _ = scene
    a, b = _actors(batch)[:2]
    lid = sorted(cf.light_index(batch))[0]
    out = tmp_path / "whatif.png"
    rc = main([str(ci_bag), "--at", str(AT), "--force", f"{a}:yield:{b}", "--light", f"{lid}:green",
               "--model", str(model_path), "--out", str(out), "--enumerate", "3"])
    text = capsys.readouterr().out
    assert rc == 0
    assert out.stat().st_size > 10_000
    assert (tmp_path / "whatif_joint.png").stat().st_size > 10_000
    assert f"forced: {a} yields to {b}" in text and "mean displacement change over 3 actors" in text
    assert "#3 mass" in text and "masses assume independent pairs" in text


@pytest.mark.parametrize("extra, message", [
    (["--force", "{a}:yield:99999"], "'99999' is not an actor"),
    (["--force", "{a}:yeld:{b}"], "bad --force spec"),
    (["--light", "99999:green"], "traffic light 99999 is not in the graph"),
    (["--light", "1:purple"], "bad --light spec"),
    (["--at", "500"], "outside the bag"),
])
def test_whatif_cli_errors_exit_2(ci_bag, model_path, scene, tmp_path, capsys, extra, message):
    from tgn_ros.jobs.whatif import main

    _, batch, _, _ = scene
    a, b = _actors(batch)[:2]
    argv = [str(ci_bag), "--at", str(AT), "--model", str(model_path), "--out", str(tmp_path / "x.png")]
    argv += [x.format(a=a, b=b) for x in extra]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "x.png").exists()
