"""Dataset building from a real SUMO bag through the node's pipeline, labels and loading."""
import os

import numpy as np
import pytest

from tgn_ros.config import PipelineConfig, RasterSpec
from tgn_ros.tracking.recording import interpolate_track
from tgn_ros.training.dataset import GraphDataset, first_match, parse_repeat
from tgn_ros.training.dataset_shards import pack_sample, unpack_sample
from tgn_ros.geometry import node_to_map_points
from tgn_ros.scene.graph_batch import collate
from tgn_ros.jobs.build_dataset import build
from msg_adapters.scenario import read_scenario
from tgn_ros.types import Interaction, NodeType


CONFIG = PipelineConfig(raster=RasterSpec(resolution=1.0))


@pytest.fixture(scope="module")
def dataset(ci_bag, tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    manifest = build([str(ci_bag)], str(out), CONFIG, stride=0.5, workers=1, progress=False)
    return out, manifest


@pytest.fixture(scope="module")
def record(ci_bag):
    return read_scenario(str(ci_bag))


def test_manifest_and_resume(dataset, ci_bag):
    out, manifest = dataset
    assert manifest["complete"] and len(manifest["scenarios"]) == 1
    e = manifest["scenarios"][0]
    assert e["samples"] > 5 and e["actor_samples"] > 10
    assert e["split"] in ("train", "val", "test") and e["bag_sha256"]
    assert manifest["params"]["pipeline_config"]["raster"]["resolution"] == 1.0
    shard = os.path.join(out, e["shard"])
    mtime = os.path.getmtime(shard)
    again = build([str(ci_bag)], str(out), CONFIG, stride=0.5, workers=1, progress=False)
    assert os.path.getmtime(shard) == mtime, "a finished scenario must be skipped on resume"
    assert again["scenarios"][0]["samples"] == e["samples"]


def test_stride_for_a_matching_bag(dataset, ci_bag, tmp_path):
    e0 = dataset[1]["scenarios"][0]
    m = build([str(ci_bag)], str(tmp_path), CONFIG, stride=0.5, workers=1, progress=False,
              stride_for=[("nothing*", 5.0), (os.path.basename(str(ci_bag))[:3] + "*", 0.25)])
    e = m["scenarios"][0]
    assert m["params"]["stride_for"] == [["nothing*", 5.0], [os.path.basename(str(ci_bag))[:3] + "*", 0.25]]
    assert e["stride"] == 0.25 and e0["stride"] == 0.5
    assert e["samples"] > e0["samples"]  # twice the cycles of the same recording


def test_changed_parameters_rebuild(dataset, ci_bag, tmp_path):
    other = PipelineConfig(raster=RasterSpec(resolution=2.0))
    m = build([str(ci_bag)], str(tmp_path), other, stride=1.0, workers=1, progress=False)
    assert m["params"]["stride"] == 1.0
    assert m["scenarios"][0]["samples"] < dataset[1]["scenarios"][0]["samples"]


def test_future_labels_match_recorded_positions(dataset, record):
    out, manifest = dataset
    ds = GraphDataset(str(out), manifest["scenarios"][0]["split"])
    checked = 0
    for i in range(len(ds)):
        b = ds[i]
        t = float(b.scene_stamps[0])
        for row in np.flatnonzero(b.is_actor):
            st, xy = record.tracks[b.node_ids[row]]
            fut_map = node_to_map_points(b.future[row:row + 1, :, :2].astype(float),
                                         b.node_poses[row:row + 1, :2].astype(float),
                                         b.node_poses[row:row + 1, 2].astype(float))[0]
            for k in np.flatnonzero(b.future_mask[row]):
                tk = t + 0.5 * (k + 1)
                j = int(np.argmin(np.abs(st - tk)))
                assert abs(st[j] - tk) < 0.051
                assert np.allclose(fut_map[k], xy[j], atol=0.05 + 20 * abs(st[j] - tk)), (b.node_ids[row], k)
                checked += 1
        elem = ~b.is_actor
        assert np.all(b.future[elem] == 0) and np.all(b.future_mask[elem])
    assert checked > 100


def test_edge_and_light_labels(dataset):
    out, manifest = dataset
    ds = GraphDataset(str(out), manifest["scenarios"][0]["split"])
    lights_seen = hidden_seen = 0
    for i in range(len(ds)):
        b = ds[i]
        src, dst = b.edge_index
        aa = b.is_actor[src] & b.is_actor[dst]
        assert np.all(b.edge_labels[~aa] == -1)
        assert set(np.unique(b.edge_labels[aa])) <= {-1, 0, 1, 2}
        pair = {(int(s), int(d)): int(l) for s, d, l in zip(src, dst, b.edge_labels)}
        for (s, d), l in pair.items():
            if l == Interaction.GOING:
                assert pair[(d, s)] == Interaction.YIELDING
        types = np.argmax(b.node_types, axis=1)
        is_light = types >= NodeType.RED_LIGHT
        assert np.all(b.light_labels[~is_light] == -1)
        assert np.array_equal(b.light_hidden, types == NodeType.UNKNOWN_LIGHT)
        known = is_light & ~b.light_hidden
        # a visible light's true state is its node type
        expect = {NodeType.RED_LIGHT: 0, NodeType.YELLOW_LIGHT: 1, NodeType.GREEN_LIGHT: 2}
        for row in np.flatnonzero(known):
            assert b.light_labels[row] == expect[NodeType(types[row])]
        lights_seen += int(is_light.sum())
        hidden_seen += int((b.light_hidden & (b.light_labels >= 0)).sum())
    assert lights_seen > 0 and hidden_seen > 0, "the ci preset hides lights: their truth must be labelled"


def test_pack_roundtrip_and_dataloader(dataset):
    import torch

    out, manifest = dataset
    ds = GraphDataset(str(out), manifest["scenarios"][0]["split"])
    b = ds[0]
    again = unpack_sample(pack_sample(b))
    assert np.array_equal(again.rasters, b.rasters) and set(np.unique(b.rasters)) <= {0, 255}
    assert np.array_equal(again.edge_index, b.edge_index)
    loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=False, num_workers=2, collate_fn=collate)
    batches = list(loader)
    assert sum(x.num_scenes for x in batches) == len(ds)
    first = batches[0]
    first.validate()
    assert first.future.shape == (first.num_nodes, 12, 4) and first.edge_labels.shape == (first.num_edges,)


def test_interpolate_track_masks_gaps():
    st = np.array([0.0, 0.1, 0.2, 1.0, 1.1])
    xy = np.stack([st * 10, np.zeros(5)], 1)
    pos, vel, valid = interpolate_track(st, xy, np.array([0.15, 0.6, 1.05, 2.0]))
    assert valid.tolist() == [True, False, True, False]
    assert pos[0, 0] == pytest.approx(1.5) and vel[0, 0] == pytest.approx(10.0, rel=0.05)


def test_repeat_draws_matching_scenarios_k_times(dataset):
    out, manifest = dataset
    entry = manifest["scenarios"][0]
    once = GraphDataset(str(out), entry["split"])
    thrice = GraphDataset(str(out), entry["split"], repeat=parse_repeat(f"no_such_*=5;{entry['name'][:3]}*=3"))
    other = GraphDataset(str(out), entry["split"], repeat=parse_repeat("no_such_*=5"))
    assert len(once) > 0 and len(thrice) == 3 * len(once) and len(other) == len(once)
    assert np.array_equal(thrice[len(once)].future, once[0].future)
    assert first_match("USA_US101-1_1_T-1", parse_repeat("USA_*=4;*=2"), 1) == 4
    assert first_match("grid", parse_repeat("USA_*=4"), 1) == 1
    for bad in ("USA_*", "USA_*=0", "=3", "USA_*=x"):
        with pytest.raises(ValueError, match="GLOB=K"):
            parse_repeat(bad)
