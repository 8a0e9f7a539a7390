"""tgn_ros.scene.map_cache: a Lanelet2 .osm converted once, then loaded from its cache file (keyed
by the file's content and the coordinate settings); a corrupt cache is converted again; an
unwritable folder beside the map falls back to the user cache folder."""
import math
import os

import numpy as np
import pytest

from tgn_ros.scene.lanelet2_map import Lanelet2CoordinatesError, Lanelet2ImportError, import_lanelet2
from tgn_ros.scene.map_cache import (CACHE_SUFFIX, Lanelet2Settings, cache_folders, cache_key, load_lanelet2_cached,
                                     user_cache_dir)

LAT0, LON0 = 49.0, 8.4
# offset of the local_x / local_y tags from the metres the lat/lon give (as Autoware's map frame)
LOCAL_X0, LOCAL_Y0 = 3000.0, 70000.0


def _latlon(x, y):
    """Flat-earth lat/lon of (x, y) metres east / north of (LAT0, LON0)."""
    return LAT0 + y / 111_200.0, LON0 + x / (111_200.0 * math.cos(math.radians(LAT0)))


def write_osm(path, local_tags=True, subtype="road"):
    """Two eastbound lanelets 201 -> 202 (x 0..50 and 50..100 m, 3.5 m wide, ``subtype``) and a
    traffic light 300 with its stop line at x = 50 on 201.  Every node has lat/lon (around
    LAT0, LON0) and, with ``local_tags``, local_x / local_y = the same point + (LOCAL_X0, LOCAL_Y0)."""
    nodes, ways = [], []
    nid = [0]

    def node(x, y):
        nid[0] -= 1
        lat, lon = _latlon(x, y)
        tags = f"<tag k='local_x' v='{x + LOCAL_X0}'/><tag k='local_y' v='{y + LOCAL_Y0}'/>" if local_tags else ""
        nodes.append(f"<node id='{nid[0]}' lat='{lat:.10f}' lon='{lon:.10f}'>{tags}</node>")
        return nid[0]

    def way(wid, ids, tags):
        nd = "".join(f"<nd ref='{i}'/>" for i in ids)
        ways.append(f"<way id='{wid}'>{nd}{''.join(f'<tag k={k!r} v={v!r}/>' for k, v in tags.items())}</way>")

    left = [node(x, 1.75) for x in (0, 25, 50, 75, 100)]
    right = [node(x, -1.75) for x in (0, 25, 50, 75, 100)]
    way(101, left[:3], {"type": "line_thin", "subtype": "dashed"})  # 201 and 202 share the points at x = 50
    way(102, right[:3], {"type": "curbstone"})
    way(103, left[2:], {"type": "line_thin", "subtype": "dashed"})
    way(104, right[2:], {"type": "curbstone"})
    way(105, [node(50, -1.75), node(50, 1.75)], {"type": "stop_line"})
    way(106, [node(52, 3.0), node(52, 3.5)], {"type": "traffic_light", "subtype": "red_yellow_green"})
    text = "".join(nodes + ways)

    def lanelet(rid, left, right, extra=""):
        return (f"<relation id='{rid}'><member type='way' ref='{left}' role='left'/><member type='way' "
                f"ref='{right}' role='right'/>{extra}<tag k='type' v='lanelet'/><tag k='subtype' v='{subtype}'/>"
                "<tag k='one_way' v='yes'/><tag k='location' v='urban'/></relation>")

    rels = [lanelet(201, 101, 102, "<member type='relation' ref='300' role='regulatory_element'/>"),
            lanelet(202, 103, 104),
            "<relation id='300'><member type='way' ref='106' role='refers'/><member type='way' ref='105' "
            "role='ref_line'/><tag k='type' v='regulatory_element'/><tag k='subtype' v='traffic_light'/></relation>"]
    with open(path, "w") as f:
        f.write("<?xml version='1.0' encoding='UTF-8'?>\n<osm version='0.6'>" + text + "".join(rels) + "</osm>")
    return str(path)


@pytest.fixture()
def osm(tmp_path):
    d = tmp_path / "maps"
    d.mkdir()
    return write_osm(d / "area.osm")


def _cache_files(folder):
    return sorted(p for p in os.listdir(folder) if p.endswith(CACHE_SUFFIX)) if os.path.isdir(folder) else []


def test_second_load_comes_from_the_cache_beside_the_map(osm, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    first = load_lanelet2_cached(osm, Lanelet2Settings())
    assert not first.cache_hit and "converted in" in first.note and "local_x / local_y tags" in first.note
    assert os.path.dirname(first.cache_path) == os.path.dirname(osm)  # next to the .osm, its folder writable
    assert _cache_files(os.path.dirname(osm)) == [os.path.basename(first.cache_path)]
    assert not os.path.exists(tmp_path / "xdg")
    lanes = first.map.lane_by_id()
    assert set(lanes) == {"201", "202"} and lanes["201"].successors == ["202"]
    np.testing.assert_allclose(lanes["201"].centerline[[0, -1]], [[LOCAL_X0, LOCAL_Y0], [LOCAL_X0 + 50, LOCAL_Y0]],
                               atol=0.01)  # the tags, not the projected lat/lon
    assert first.map.projection == {"type": "local_xy_tags"} and [e.id for e in first.map.elements] == [300]
    second = load_lanelet2_cached(osm, Lanelet2Settings())
    assert second.cache_hit and second.cache_path == first.cache_path and "from the cache" in second.note
    assert second.map.to_dict() == first.map.to_dict()
    assert second.seconds < 2.0


def test_the_key_follows_the_content_and_the_settings(osm, tmp_path):
    tags, origin = Lanelet2Settings(), Lanelet2Settings((LAT0, LON0))
    key = cache_key(osm, tags)
    assert key == cache_key(osm, Lanelet2Settings()) and len(key) == 16
    assert len({key, cache_key(osm, origin), cache_key(osm, Lanelet2Settings((LAT0, LON0), "utm")),
                cache_key(osm, Lanelet2Settings((LAT0 + 0.001, LON0)))}) == 4
    copy = tmp_path / "copy.osm"
    copy.write_bytes(open(osm, "rb").read())
    assert cache_key(str(copy), tags) == key  # the content, not the name
    copy.write_bytes(open(osm, "rb").read().replace(b"v='urban'", b"v='nonurban'", 1))
    assert cache_key(str(copy), tags) != key
    # a changed file is converted again, beside the first cache file
    cache = tmp_path / "cache"
    a = load_lanelet2_cached(osm, tags, str(cache))
    b = load_lanelet2_cached(str(copy), tags, str(cache))
    assert not a.cache_hit and not b.cache_hit and len(_cache_files(cache)) == 2


def test_origin_parameters_project_the_lat_lon_and_are_cached_apart(osm, tmp_path):
    cache = str(tmp_path / "cache")
    tags = load_lanelet2_cached(osm, Lanelet2Settings(), cache)
    projected = load_lanelet2_cached(osm, Lanelet2Settings((LAT0, LON0)), cache)
    assert not projected.cache_hit and "around the origin 49.0, 8.4" in projected.note
    assert projected.map.projection == {"type": "local_cartesian", "origin_lat": LAT0, "origin_lon": LON0}
    np.testing.assert_allclose(projected.map.lane_by_id()["201"].centerline[[0, -1]], [[0, 0], [50, 0]], atol=0.3)
    assert load_lanelet2_cached(osm, Lanelet2Settings((LAT0, LON0)), cache).cache_hit
    assert load_lanelet2_cached(osm, Lanelet2Settings(), cache).cache_path == tags.cache_path


def test_a_corrupt_or_foreign_cache_file_is_converted_again(osm, tmp_path):
    cache = str(tmp_path / "cache")
    first = load_lanelet2_cached(osm, Lanelet2Settings(), cache)
    with open(first.cache_path, "wb") as f:
        f.write(b"\x1f\x8b not a gzip stream")
    again = load_lanelet2_cached(osm, Lanelet2Settings(), cache)
    assert not again.cache_hit and again.cache_path == first.cache_path
    assert f"the cache file {first.cache_path} did not load" in again.note and "converted again" in again.note
    assert again.map.to_dict() == first.map.to_dict()
    assert load_lanelet2_cached(osm, Lanelet2Settings(), cache).cache_hit  # rewritten
    # a readable map under the key whose projection is not the settings' (a copied file)
    other = load_lanelet2_cached(osm, Lanelet2Settings((LAT0, LON0)), str(tmp_path / "other"))
    os.replace(other.cache_path, first.cache_path)
    foreign = load_lanelet2_cached(osm, Lanelet2Settings(), cache)
    assert not foreign.cache_hit and "holds another projection" in foreign.note
    assert foreign.map.projection == {"type": "local_xy_tags"}


def test_a_folder_that_cannot_be_written_falls_back_to_the_user_cache(osm, tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert user_cache_dir() == str(tmp_path / "xdg" / "tgn_ros")
    assert cache_folders(osm) == [os.path.dirname(osm), user_cache_dir()]
    # the cache file's name beside the map is taken by a folder: writing there fails as in a
    # read-only folder (and for root too, whom permission bits do not stop)
    beside = os.path.join(os.path.dirname(osm), f"area.{cache_key(osm, Lanelet2Settings())}{CACHE_SUFFIX}")
    os.mkdir(beside)
    first = load_lanelet2_cached(osm, Lanelet2Settings())
    assert first.cache_path == os.path.join(user_cache_dir(), os.path.basename(beside))
    assert f"cannot write {beside}" in first.note
    second = load_lanelet2_cached(osm, Lanelet2Settings())
    assert second.cache_hit and second.cache_path == first.cache_path
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/dir")  # not absolute: ignored (XDG spec)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert user_cache_dir() == str(tmp_path / "home" / ".cache" / "tgn_ros")


def test_nowhere_to_write_keeps_the_converted_map_uncached(osm, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    got = load_lanelet2_cached(osm, Lanelet2Settings(), str(blocker / "cache"))
    assert not got.cache_hit and got.cache_path == "" and "not cached (cannot write" in got.note
    assert len(got.map.lanes) == 2


def test_bad_maps_are_errors_naming_the_file(tmp_path):
    garbage = tmp_path / "garbage.osm"
    garbage.write_text("this is not XML")
    with pytest.raises(Lanelet2ImportError, match="garbage.osm.*not readable"):
        load_lanelet2_cached(str(garbage), Lanelet2Settings(), str(tmp_path / "c"))
    walk = write_osm(tmp_path / "walk.osm", subtype="crosswalk")
    with pytest.raises(Lanelet2ImportError, match="walk.osm.*no vehicle lanelets"):
        load_lanelet2_cached(walk, Lanelet2Settings(), str(tmp_path / "c"))
    latlon = write_osm(tmp_path / "latlon.osm", local_tags=False)
    with pytest.raises(Lanelet2CoordinatesError, match=r"latlon.osm.*lies in lat/lon \(14 of 14 points"):
        load_lanelet2_cached(latlon, Lanelet2Settings(), str(tmp_path / "c"))
    assert _cache_files(tmp_path / "c") == []
    # the same file with an origin converts; the offline default (auto) takes its first point
    assert not load_lanelet2_cached(latlon, Lanelet2Settings((LAT0, LON0)), str(tmp_path / "c")).cache_hit
    assert import_lanelet2(latlon).projection["type"] == "local_cartesian"
