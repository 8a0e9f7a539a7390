"""Scene origins: UTM-scale map coordinates lose no precision on the way through the model.

A scene and the same scene shifted by (4.5e6, 5.4e6) m (map and observations) give the same
predictions through the ``Predictor``; with absolute float32 node poses (0.5 m resolution there)
they differed by up to 0.25 m.
"""
import dataclasses

import numpy as np
import pytest

from node_helpers import T0, make_model, scene_observations
from tgn_ros.scene.builtin_scene import builtin_map
from tgn_ros.geometry import LOCAL_RANGE, local_origin, local_points, scene_origins
from tgn_ros.scene.map_format import ControlRegion, MapData
from tgn_ros.model.export import load_model
from tgn_ros.predictor import Predictor

SHIFT = np.array([4.5e6, 5.4e6])


def shifted_map(m: MapData, d: np.ndarray) -> MapData:
    """``m`` with every coordinate moved by ``d`` (2,)."""
    lanes = [dataclasses.replace(l, centerline=l.centerline + d, left_boundary=l.left_boundary + d,
                                 right_boundary=l.right_boundary + d) for l in m.lanes]
    regions = [dataclasses.replace(r, polygon=r.polygon + d) for r in m.turn_regions]
    elements = [dataclasses.replace(e, position=np.asarray(e.position) + d,
                                    control_regions=[ControlRegion(np.asarray(c.start) + d, np.asarray(c.end) + d)
                                                     for c in e.control_regions])
                for e in m.elements]
    return dataclasses.replace(m, lanes=lanes, turn_regions=regions, elements=elements)


def shifted_obs(obs, d):
    return [dataclasses.replace(o, x=o.x + float(d[0]), y=o.y + float(d[1])) for o in obs]


def _predict(model_path: str, shift: np.ndarray, stamp: float):
    p = Predictor(load_model(model_path), shifted_map(builtin_map(), shift), torch_threads=1)
    for k in range(21):
        p.pipeline.add_objects(shifted_obs(scene_observations(T0 + 0.1 * k), shift))
    batch, _ = p.build(stamp)
    return batch, p.infer(batch, stamp)


@pytest.fixture(scope="module", params=["random", "shipped"])
def model_path(request, tmp_path_factory):
    if request.param == "shipped":
        return request.getfixturevalue("shipped_model")
    return make_model(tmp_path_factory.mktemp("origin"))


def test_shifted_scene_gives_the_same_predictions(model_path):
    stamp = T0 + 2.0
    ref_batch, ref = _predict(model_path, np.zeros(2), stamp)
    batch, pred = _predict(model_path, SHIFT, stamp)
    assert ref.actor_ids == pred.actor_ids and len(ref.actor_ids) == 4
    np.testing.assert_array_equal(batch.edge_index, ref_batch.edge_index)
    np.testing.assert_array_equal(batch.rasters, ref_batch.rasters)
    # node poses stay exact map coordinates; the model sees the same offsets as near zero
    np.testing.assert_allclose(batch.node_poses[:, :2] - SHIFT, ref_batch.node_poses[:, :2], atol=1e-6)
    assert batch.node_poses.dtype == np.float64
    origin = batch.scene_origins()[0]
    assert np.all(np.abs(origin - SHIFT) < 200.0) and np.all(origin == np.round(origin))
    assert np.all(ref_batch.scene_origins() == 0.0)
    assert np.abs(batch.model_poses()[:, :2]).max() < 200.0
    # predictions in the map frame again, within a millimetre of the unshifted ones
    assert np.abs(pred.positions - SHIFT - ref.positions).max() < 1e-3
    np.testing.assert_allclose(pred.velocities, ref.velocities, atol=1e-3)
    np.testing.assert_allclose(pred.edge_probs, ref.edge_probs, atol=1e-4)
    np.testing.assert_allclose(pred.light_probs, ref.light_probs, atol=1e-4)


def test_local_origin_rule():
    near = np.array([[0.0, 0.0], [LOCAL_RANGE, -LOCAL_RANGE]])
    assert np.all(local_origin(near) == 0.0)
    assert np.all(local_origin(np.zeros((0, 2))) == 0.0)
    far = np.array([[4.5e6 + 10.2, 5.4e6 - 3.0], [4.5e6 + 30.0, 5.4e6 + 41.0], [np.nan, 1.0]])
    np.testing.assert_array_equal(local_origin(far), [4.5e6 + 20.0, 5.4e6 + 19.0])
    off = local_points(far[:2])
    assert off.dtype == np.float32
    np.testing.assert_allclose(off.astype(np.float64) + local_origin(far), far[:2], atol=1e-5)
    # per scene, chosen by the anchor rows only
    pts = np.concatenate([near, far[:2], [[9e6, 9e6]]])
    scene = np.array([0, 0, 1, 1, 1])
    anchor = np.array([True, True, True, True, False])
    out = scene_origins(pts, scene, 2, anchor=anchor)
    np.testing.assert_array_equal(out, [[0.0, 0.0], [4.5e6 + 20.0, 5.4e6 + 19.0]])
    assert np.all(scene_origins(near, np.zeros(2, np.int64), 1) == 0.0)


def test_near_zero_scenes_keep_the_plain_float32_poses():
    """Maps near zero (every shipped and simulated one) give exactly the tensors they gave before."""
    from tgn_ros.scene.builtin_scene import example_snapshot
    from tgn_ros.config import PipelineConfig, RasterSpec
    from tgn_ros.scene.graph_builder import GraphBuilder

    cfg = PipelineConfig(raster=RasterSpec(resolution=1.0))
    b = GraphBuilder(builtin_map(), cfg).build(example_snapshot())
    assert b.num_nodes > 1
    np.testing.assert_array_equal(b.to_tensors()["node_poses"].numpy(), b.node_poses.astype(np.float32))


def test_edge_limits_on_a_shifted_scene_match_the_dataset_restriction():
    """With actor edge limits the shifted scene keeps the unshifted scene's edges, and restricting
    its full graph the way a dataset does (``local_points`` of the stored poses) gives the same."""
    from tgn_ros.scene.builtin_scene import example_snapshot
    from tgn_ros.config import GraphSpec, PipelineConfig, RasterSpec
    from tgn_ros.scene.edge_limits import edge_keep
    from tgn_ros.scene.graph_builder import GraphBuilder

    def build(m, radius, k):
        cfg = PipelineConfig(raster=RasterSpec(resolution=1.0),
                             graph=GraphSpec(actor_edge_radius=radius, max_actor_neighbors=k))
        return GraphBuilder(m, cfg).build(dataclasses.replace(example_snapshot(map_data=m), ego_id=None))

    m0, m1 = builtin_map(), shifted_map(builtin_map(), SHIFT)
    ref, lim = build(m0, 40.0, 2), build(m1, 40.0, 2)
    assert 0 < ref.num_edges < build(m0, 0.0, 0).num_edges
    np.testing.assert_array_equal(lim.edge_index, ref.edge_index)
    full = build(m1, 0.0, 0)  # a dataset stores its node_poses (float64) and restricts them later
    a = int(full.is_actor.sum())
    keep = edge_keep(full.edge_index, local_points(full.node_poses[:, :2], anchor=full.is_actor), a, 40.0, 2)
    np.testing.assert_array_equal(full.edge_index[:, keep], lim.edge_index)
