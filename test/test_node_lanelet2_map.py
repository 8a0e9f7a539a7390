"""tgn_node with a Lanelet2 .osm as map_path (in-process over rclpy, as Autoware ships its map):
converted at the first start and cached, the second start loads the cache in under 2 s; the
coordinates from map_origin_lat / map_origin_lon or the map's local_x / local_y tags, said at
start-up; bad maps are fatal start-up errors naming the file and the parameter to set.  The
Autoware sample map of the shared samples (../shared/samples beside the repository) starts it."""
import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from node_helpers import ROOT, T0, Harness, domain_for_test, make_model, rclpy_context
from test_map_cache import LAT0, LOCAL_X0, LON0, write_osm

SAMPLES = os.path.join(os.path.dirname(ROOT), "shared", "samples", "lanelet2")
AUTOWARE_SAMPLE_MAP = os.path.join(SAMPLES, "autoware_sample_map.osm")


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    return make_model(tmp_path_factory.mktemp("lanelet2_node"))


@pytest.fixture(scope="module")
def ctx():
    with rclpy_context(41) as c:
        yield c


def _start(ctx, **params):
    """A started ``TgnNode`` (destroyed at once): (its MapLoad, its map)."""
    from rclpy.parameter import Parameter

    from tgn_ros.ros import TgnNode

    node = TgnNode(context=ctx, start_timer=False,
                   parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    try:
        return node.map_load, node.map
    finally:
        node.destroy_node()


def _start_error(ctx, **params) -> str:
    from tgn_ros.ros import StartupError

    with pytest.raises(StartupError) as info:
        _start(ctx, **params)
    return str(info.value)


def test_an_osm_map_path_is_converted_once_then_loaded_from_the_cache(ctx, model, tmp_path):
    osm = write_osm(tmp_path / "area.osm")
    cache = str(tmp_path / "cache")
    first, m = _start(ctx, model_path=model, map_path=osm, map_cache_dir=cache)
    assert not first.cache_hit and first.cache_path.startswith(cache)
    assert "local_x / local_y tags" in first.note and "converted in" in first.note
    lanes = m.lane_by_id()
    assert set(lanes) == {"201", "202"} and lanes["201"].allows_vehicles and lanes["201"].successors == ["202"]
    assert [e.id for e in m.elements] == [300]
    assert min(l.centerline[:, 0].min() for l in m.lanes) == pytest.approx(LOCAL_X0, abs=0.01)
    second, m2 = _start(ctx, model_path=model, map_path=osm, map_cache_dir=cache)
    assert second.cache_hit and second.cache_path == first.cache_path and "from the cache" in second.note
    assert second.seconds < 2.0, second.note
    assert m2.to_dict() == m.to_dict()
    # the origin parameters: the lat/lon projected, another cache entry
    projected, m3 = _start(ctx, model_path=model, map_path=osm, map_cache_dir=cache, map_origin_lat=LAT0,
                           map_origin_lon=LON0)
    assert not projected.cache_hit
    assert "lat/lon projected (local_cartesian) around the origin 49.0, 8.4" in projected.note
    assert m3.lane_by_id()["201"].centerline[0] == pytest.approx([0.0, 0.0], abs=0.3)


def test_the_default_cache_lies_beside_the_map(ctx, model, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    osm = write_osm(tmp_path / "area.osm")
    first, _ = _start(ctx, model_path=model, map_path=osm)
    assert os.path.dirname(first.cache_path) == str(tmp_path)
    assert _start(ctx, model_path=model, map_path=osm)[0].cache_hit


def test_a_corrupt_cache_file_is_converted_again(ctx, model, tmp_path):
    osm = write_osm(tmp_path / "area.osm")
    cache = str(tmp_path / "cache")
    first, _ = _start(ctx, model_path=model, map_path=osm, map_cache_dir=cache)
    with open(first.cache_path, "w") as f:
        f.write('{"format": "tgn_map", "version": 2, "lanes": [{"id": 1}]')  # cut short
    again, m = _start(ctx, model_path=model, map_path=osm, map_cache_dir=cache)
    assert not again.cache_hit and "did not load" in again.note and "converted again" in again.note
    assert len(m.lanes) == 2


def test_bad_osm_maps_are_start_up_errors_naming_the_file_and_the_parameter(ctx, model, tmp_path):
    cache = str(tmp_path / "cache")
    garbage = tmp_path / "garbage.osm"
    garbage.write_text("<osm><node id='1'")
    msg = _start_error(ctx, model_path=model, map_path=str(garbage), map_cache_dir=cache)
    assert str(garbage) in msg and "not readable" in msg and "set map_path" in msg
    walk = write_osm(tmp_path / "walk.osm", subtype="walkway")
    msg = _start_error(ctx, model_path=model, map_path=walk, map_cache_dir=cache)
    assert walk in msg and "no vehicle lanelets" in msg and "set map_path" in msg
    latlon = write_osm(tmp_path / "latlon.osm", local_tags=False)
    msg = _start_error(ctx, model_path=model, map_path=latlon, map_cache_dir=cache)
    assert latlon in msg and "lies in lat/lon" in msg and "set map_origin_lat and map_origin_lon" in msg
    # one of the two origin parameters left at 0: the map lies hundreds of km from that origin
    msg = _start_error(ctx, model_path=model, map_path=latlon, map_cache_dir=cache, map_origin_lat=LAT0)
    assert latlon in msg and "km from map_origin_lat / map_origin_lon 49.0, 0.0" in msg
    assert "map_projection" in _start_error(ctx, model_path=model, map_path=latlon, map_projection="mercator")
    # with the origin it starts
    assert len(_start(ctx, model_path=model, map_path=latlon, map_cache_dir=cache, map_origin_lat=LAT0,
                      map_origin_lon=LON0)[1].lanes) == 2


def test_a_lat_lon_map_without_origin_is_a_fatal_line_and_exit_1(model, tmp_path):
    latlon = write_osm(tmp_path / "latlon.osm", local_tags=False)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_for_test(42)), XDG_CACHE_HOME=str(tmp_path / "xdg"))
    proc = subprocess.run([sys.executable, "-m", "tgn_ros.ros", "--ros-args", "-p", f"model_path:={model}",
                           "-p", f"map_path:={latlon}"], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 1, proc.stderr[-3000:]
    fatal = [line for line in proc.stderr.splitlines() if "FATAL" in line]
    assert len(fatal) == 1 and latlon in fatal[0] and "map_origin_lat" in fatal[0], proc.stderr[-3000:]
    assert "Traceback" not in proc.stderr


def test_the_autoware_sample_map_starts_the_node_and_loads_from_the_cache(ctx, model, tmp_path):
    assert os.path.isfile(AUTOWARE_SAMPLE_MAP), f"the shared sample map {AUTOWARE_SAMPLE_MAP} is missing"
    root = ET.parse(AUTOWARE_SAMPLE_MAP).getroot()

    def tags(el):
        return {t.get("k"): t.get("v") for t in el.findall("tag")}

    relations = root.findall("relation")
    lanelets = {r.get("id") for r in relations if tags(r).get("type") == "lanelet"}
    roads = [r for r in relations if tags(r).get("type") == "lanelet" and tags(r).get("subtype") == "road"]
    signals = {r.get("id") for r in relations if tags(r).get("subtype") == "traffic_light"}
    # the traffic lights of the roads (those of crosswalk lanelets only are pedestrian signals)
    lights = {int(m.get("ref")) for r in roads for m in r.findall("member")
              if m.get("role") == "regulatory_element" and m.get("ref") in signals}
    cache = str(tmp_path / "cache")
    first, m = _start(ctx, model_path=model, map_path=AUTOWARE_SAMPLE_MAP, map_cache_dir=cache)
    ids = {l.id for l in m.lanes}
    assert lanelets <= ids and roads and {l.id for l in m.lanes if l.allows_vehicles} >= {r.get("id") for r in roads}
    assert lights and lights <= {e.id for e in m.elements}  # Autoware's traffic_light_group_id addresses them
    assert m.driving_side == "left"  # a Japanese map: traffic keeps left
    assert m.crosswalks and not first.cache_hit and "local_x / local_y tags" in first.note
    # the second start (from the cache) runs cycles: two cars along the longest vehicle lane
    lane = max((l for l in m.lanes if l.allows_vehicles), key=lambda l: _length(l.centerline))
    assert _length(lane.centerline) > 35.0  # the cars stay on it for the 1.5 s
    h = Harness({"model_path": model, "map_path": AUTOWARE_SAMPLE_MAP, "map_cache_dir": cache}, domain_for_test(43))
    try:
        second = h.node.map_load
        cycles = h.drive(T0, T0 + 1.5, 0.1, objects_fn=lambda t: _cars_along(lane.centerline, t))
    finally:
        h.close()
    print(f"Autoware sample map loading: first start {first.seconds:.3f} s (converted), "
          f"second {second.seconds:.3f} s (cache)")
    assert second.cache_hit and second.seconds < 2.0, second.note
    traj = cycles[T0 + 1.5]["trajectories"]
    assert sorted(traj.joint_names) == ["1", "2"]
    xy = np.array([[tr.translation.x, tr.translation.y] for p in traj.points for tr in p.transforms])
    assert len(xy) == 2 * len(traj.points) and np.isfinite(xy).all()
    x0, y0, x1, y1 = m.bounds()
    assert (xy[:, 0] > x0 - 100).all() and (xy[:, 0] < x1 + 100).all() and (xy[:, 1] > y0 - 100).all()


def _length(poly):
    return float(np.hypot(*np.diff(poly, axis=0).T).sum())


def _cars_along(poly, t):
    """MarkerArray at ``t``: cars 1 and 2 along ``poly`` (N, 2) at 6 m/s, 5 m and 20 m from its start at T0."""
    from msg_adapters.objects import encode_marker_objects
    from tgn_ros.types import ObjectObservation

    s_of = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poly, axis=0).T))])
    obs = []
    for tid, s0 in (("1", 5.0), ("2", 20.0)):
        s = min(s0 + 6.0 * (t - T0), s_of[-1] - 0.5)
        x, y = np.interp(s, s_of, poly[:, 0]), np.interp(s, s_of, poly[:, 1])
        dx, dy = np.interp(s + 0.5, s_of, poly[:, 0]) - x, np.interp(s + 0.5, s_of, poly[:, 1]) - y
        obs.append(ObjectObservation(tid, "car", t, float(x), float(y), float(np.arctan2(dy, dx))))
    return encode_marker_objects(obs, t, "map")


def test_replay_with_an_osm_map_scores_its_metrics(model, tmp_path):
    """``tgn replay BAG --map X.osm --metrics``: the metrics' ground truth reads the lights of the
    map the node converted (the .osm itself is no tgn_map)."""
    from msg_adapters.bag import BagWriter
    from msg_adapters.scenario import TOPIC_OBJECTS
    from tgn_ros.jobs.replay import main as replay_main
    from tgn_ros.scene.map_cache import Lanelet2Settings, load_lanelet2_cached

    osm = write_osm(tmp_path / "area.osm")
    m = load_lanelet2_cached(osm, Lanelet2Settings(), cache_dir=str(tmp_path / "cache")).map
    lane = max((l for l in m.lanes if l.allows_vehicles), key=lambda l: _length(l.centerline))
    bag = tmp_path / "drive.mcap"
    with BagWriter(bag) as w:
        w.add_topic(TOPIC_OBJECTS, "visualization_msgs/msg/MarkerArray")
        for k in range(31):  # 3 s at 10 Hz
            t = T0 + 0.1 * k
            w.write(TOPIC_OBJECTS, _cars_along(lane.centerline, t), int(round(t * 1e9)))
    out = tmp_path / "out.mcap"
    rc = replay_main([str(bag), "--out", str(out), "--model", model, "--map", osm, "--metrics",
                      "--param", f"map_cache_dir={tmp_path / 'cache'}", "--no-progress", "--no-foxglove"])
    assert rc == 0
    metrics = (tmp_path / "metrics.md").read_text()
    assert "ADE" in metrics and "map_based" in metrics  # the map-based baseline on the converted map
