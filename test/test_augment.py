"""Training-time augmentations: element removal, tracker noise, gaps (tgn_ros.training.augment)."""
import copy

import numpy as np
import pytest

from tgn_ros.training.augment import drop_elements, drop_states, jitter_states, select_nodes
from tgn_ros.scene.builtin_scene import builtin_map, example_snapshot
from tgn_ros.config import PipelineConfig, RasterSpec
from tgn_ros.geometry import map_to_node_points
from tgn_ros.scene.graph_batch import collate
from tgn_ros.scene.graph_builder import GraphBuilder


@pytest.fixture(scope="module")
def two_scenes():
    b = GraphBuilder(builtin_map(), PipelineConfig(raster=RasterSpec(resolution=1.0)))
    scenes = [b.build(example_snapshot(0.0)), b.build(example_snapshot(3.0))]
    for s in scenes:  # labels: a straight future in each node frame
        n = s.num_nodes
        s.future = np.zeros((n, 12, 4), np.float32)
        s.future[:, :, 1] = np.arange(1, 13)
        s.future_mask = np.ones((n, 12), bool)
        s.edge_labels = np.arange(s.num_edges) % 3
        s.light_labels = np.full(n, -1)
        s.light_hidden = np.zeros(n, bool)
    return collate(scenes)


def test_select_nodes_renumbers_edges_and_keeps_labels(two_scenes):
    b = two_scenes
    keep = b.is_actor.copy()
    out = select_nodes(b, keep)
    out.validate()
    assert out.num_nodes == int(keep.sum()) and not (~out.is_actor).any()
    assert list(out.scene_sizes) == [int((keep & (b.node_scene == s)).sum()) for s in range(2)]
    src, dst = b.edge_index
    both = keep[src] & keep[dst]
    assert out.num_edges == int(both.sum())
    np.testing.assert_array_equal(out.edge_labels, b.edge_labels[both])
    # the kept edges join the same node ids as before
    ids = np.array(b.node_ids)
    new_ids = np.array(out.node_ids)
    assert [tuple(x) for x in zip(new_ids[out.edge_index[0]], new_ids[out.edge_index[1]])] == \
        [tuple(x) for x in zip(ids[src[both]], ids[dst[both]])]


def test_drop_elements_all_or_nothing_per_scene(two_scenes):
    assert (~two_scenes.is_actor).sum() > 0
    none = drop_elements(two_scenes, np.random.default_rng(0), 0.0)
    assert none is two_scenes
    gone = drop_elements(two_scenes, np.random.default_rng(0), 1.0)
    assert gone.is_actor.all() and gone.num_nodes == int(two_scenes.is_actor.sum())
    counts = set()
    for seed in range(20):
        out = drop_elements(two_scenes, np.random.default_rng(seed), 0.5)
        per_scene = tuple(int((~out.is_actor & (out.node_scene == s)).sum()) for s in range(2))
        full = tuple(int((~two_scenes.is_actor & (two_scenes.node_scene == s)).sum()) for s in range(2))
        assert all(p in (0, f) for p, f in zip(per_scene, full))
        counts.add(per_scene)
    assert len(counts) > 1  # it is random, scene by scene


def test_jitter_moves_the_origin_consistently(two_scenes):
    b = copy.deepcopy(two_scenes)
    before = b.past_states.copy()
    fut_before = b.future.copy()
    poses_before = b.node_poses.copy()
    jitter_states(b, np.random.default_rng(1), 0.3, 0.5)
    actor = b.is_actor
    # the current state stays at the node origin; elements are untouched
    np.testing.assert_allclose(b.past_states[actor, -1, :2], 0.0, atol=1e-6)
    np.testing.assert_array_equal(b.past_states[~actor], before[~actor])
    assert np.abs(b.past_states[actor, :, 2:4] - before[actor, :, 2:4]).max() > 0
    # the future, moved into the new node frame, is the same map-frame path
    for row in np.flatnonzero(actor)[:3]:
        yaw = float(poses_before[row, 2])
        old = fut_before[row, :, :2]
        new = b.future[row, :, :2]
        c, s = np.cos(yaw), np.sin(yaw)
        to_map = lambda p, pose: pose[:2] + np.stack([p[:, 0] * s + p[:, 1] * c, -p[:, 0] * c + p[:, 1] * s], 1)
        np.testing.assert_allclose(to_map(old, poses_before[row]), to_map(new, b.node_poses[row]), atol=1e-4)
        # and agrees with the project's own transform
        np.testing.assert_allclose(map_to_node_points(to_map(new, b.node_poses[row])[None],
                                                      b.node_poses[row:row + 1, :2].astype(float),
                                                      b.node_poses[row:row + 1, 2].astype(float))[0], new, atol=1e-4)


def test_drop_states_never_the_current_state(two_scenes):
    b = copy.deepcopy(two_scenes)
    drop_states(b, np.random.default_rng(2), 1.0)
    actor = b.is_actor
    assert (b.past_states[actor, :-1, 4] == 0).all()
    assert (b.past_states[actor, -1, 4] == 1).all()
