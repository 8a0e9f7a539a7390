"""Actor-edge limits (radius, k nearest): hand-computed cases, builder and dataset agree."""
import numpy as np
import pytest

from tgn_ros.config import GraphSpec, PipelineConfig, RasterSpec
from tgn_ros.scene.edge_limits import actor_pair_keep, actor_pairs, edge_keep
from tgn_ros.scene.graph_builder import GraphBuilder
from tgn_ros.scene.map_format import ControlRegion, MapData, TrafficElement
from tgn_ros.types import ActorHistories, ElementKind, SceneSnapshot

# four actors on a line: x = 0, 10, 20, 100
LINE = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [100.0, 0.0]])


def all_pairs(a):
    src, dst = np.nonzero(~np.eye(a, dtype=bool))
    return src, dst


def kept_pairs(src, dst, keep):
    return set(zip(src[keep].tolist(), dst[keep].tolist()))


@pytest.mark.parametrize("radius,k", [(0.0, 1), (15.0, 0), (30.0, 3), (0.0, 8), (80.0, 8), (0.0, 60), (25.0, 2)])
def test_actor_pairs_equal_the_per_edge_rule(radius, k):
    """The builder's one-matrix pairs = ``actor_pair_keep`` over all pairs, in the same order,
    also with many tied distances (integer grid positions) and duplicate positions."""
    rng = np.random.default_rng(k + int(radius))
    for pos in (rng.integers(0, 6, size=(40, 2)).astype(np.float32) * 10.0,
                rng.uniform(0, 200, size=(50, 2)).astype(np.float32), LINE, LINE[:2]):
        src, dst = all_pairs(len(pos))
        keep = actor_pair_keep(src, dst, pos, radius, k)
        got = actor_pairs(pos, radius, k)
        np.testing.assert_array_equal(got[0], src[keep])
        np.testing.assert_array_equal(got[1], dst[keep])


def test_radius_only():
    src, dst = all_pairs(4)
    keep = actor_pair_keep(src, dst, LINE, radius=15.0, max_neighbors=0)
    assert kept_pairs(src, dst, keep) == {(0, 1), (1, 0), (1, 2), (2, 1)}
    keep = actor_pair_keep(src, dst, LINE, radius=20.0, max_neighbors=0)   # 20 m is kept (<=)
    assert (0, 2) in kept_pairs(src, dst, keep) and (2, 3) not in kept_pairs(src, dst, keep)


def test_nearest_neighbour_cap_is_symmetric_and_tie_keeps_row_order():
    src, dst = all_pairs(4)
    # nearest of 0 -> 1; of 1 -> 0 (tie 0 / 2 at 10 m: lower row); of 2 -> 1; of 3 -> 2
    keep = actor_pair_keep(src, dst, LINE, radius=0.0, max_neighbors=1)
    assert kept_pairs(src, dst, keep) == {(0, 1), (1, 0), (1, 2), (2, 1), (2, 3), (3, 2)}
    both = actor_pair_keep(src, dst, LINE, radius=50.0, max_neighbors=1)   # and the radius drops {2, 3}
    assert kept_pairs(src, dst, both) == {(0, 1), (1, 0), (1, 2), (2, 1)}
    # k >= A - 1 or no limits: everything
    assert actor_pair_keep(src, dst, LINE, 0.0, 3).all() and actor_pair_keep(src, dst, LINE, 0.0, 0).all()


def test_edge_count_is_linear_in_actors():
    rng = np.random.default_rng(0)
    for a in (16, 64, 256):
        pos = rng.uniform(-200, 200, (a, 2))
        src, dst = all_pairs(a)
        n = int(actor_pair_keep(src, dst, pos, 0.0, 8).sum())
        assert 8 * a <= n <= 2 * 8 * a


def _scene():
    rows = [("a", 0.0), ("b", 10.0), ("c", 20.0), ("d", 100.0)]
    T = 5
    pos = np.zeros((4, T, 2))
    pos[:, :, 0] = np.array([x for _, x in rows])[:, None]
    acts = ActorHistories(0.0, [r[0] for r in rows], ["car"] * 4, pos, np.zeros((4, T, 2)),
                          np.ones((4, T), bool), np.zeros(4), np.tile([4.5, 1.8], (4, 1)))
    sign = TrafficElement(7, ElementKind.STOP_SIGN, np.array([95.0, 0.0]),
                          [ControlRegion(np.array([95.0, 0.0]), np.array([95.0, 10.0]))])
    return MapData("t", "map", [], [], [sign]), SceneSnapshot(0.0, acts)


def _builder(m, radius, k):
    return GraphBuilder(m, PipelineConfig(raster=RasterSpec(resolution=1.0),
                                          graph=GraphSpec(actor_edge_radius=radius, max_actor_neighbors=k)))


def test_builder_limits_equal_filtering_the_full_graph():
    m, snap = _scene()
    full = _builder(m, 0.0, 0).build(snap)
    lim = _builder(m, 15.0, 0).build(snap)
    assert full.num_edges == 4 * 3 + 2                       # all pairs + stop sign <-> d
    # actor pairs within 15 m in row-major order, then the element edges untouched
    assert lim.edge_index.T.tolist() == [[0, 1], [1, 0], [1, 2], [2, 1], [4, 3], [3, 4]]
    keep = edge_keep(full.edge_index, full.node_poses[:, :2], 4, 15.0, 0)
    assert np.array_equal(full.edge_index[:, keep], lim.edge_index)


def test_dataset_serves_limits_of_a_model(tmp_path):
    """A dataset built with all pairs serves a model's limits exactly; a limited one refuses others."""
    from tgn_ros.training.dataset import GraphDataset
    from tgn_ros.training.dataset_shards import pack_sample, write_shard
    import json

    m, snap = _scene()
    for name, (radius, k) in {"full": (0.0, 0), "lim": (15.0, 0)}.items():
        b = _builder(m, radius, k).build(snap)
        b.future = np.zeros((b.num_nodes, 12, 4), np.float32)
        b.future_mask = np.ones((b.num_nodes, 12), bool)
        src, dst = b.edge_index
        b.edge_labels = np.where(b.is_actor[src] & b.is_actor[dst], 0, -1).astype(np.int64)
        b.light_labels = np.full((b.num_nodes,), -1, np.int64)
        b.light_hidden = np.zeros((b.num_nodes,), bool)
        root = tmp_path / name
        root.mkdir()
        write_shard(str(root / "s.pkl"), [pack_sample(b)], {})
        cfg = PipelineConfig(raster=RasterSpec(resolution=1.0),
                             graph=GraphSpec(actor_edge_radius=radius, max_actor_neighbors=k))
        (root / "manifest.json").write_text(json.dumps({
            "params": {"pipeline_config": cfg.to_dict()},
            "scenarios": [{"name": "s", "split": "train", "shard": "s.pkl"}]}))
    want = GraphSpec(actor_edge_radius=15.0)
    served = GraphDataset(str(tmp_path / "full"), "train", graph=want)[0]
    built = GraphDataset(str(tmp_path / "lim"), "train", graph=want)[0]
    assert np.array_equal(served.edge_index, built.edge_index)
    assert np.array_equal(served.edge_labels, built.edge_labels)
    assert served.meta["dropped_edge_labels"].tolist() == [8, 0, 0]   # 12 labelled pairs, 4 kept
    assert "dropped_edge_labels" not in built.meta
    assert GraphDataset(str(tmp_path / "full"), "train", graph=want).label_counts()["interactions"][0] == 4
    assert GraphDataset(str(tmp_path / "full"), "train").label_counts()["interactions"][0] == 12
    with pytest.raises(ValueError, match="cannot serve"):
        GraphDataset(str(tmp_path / "lim"), "train", graph=GraphSpec())
