"""Tiny synthetic site recordings and a tiny model for the ``tgn adapt`` tests (tests only)."""
import os

from msg_adapters.recording import InputFrame, write_input_bag
from test_import_real import LAT0, LON0, write_osm, write_tracks
from tgn_ros.importers.recording import import_track_file
from tgn_ros.jobs.export import main as export_main
from tgn_ros.scene.lanelet2_map import import_lanelet2
from tgn_ros.scene.map_format import save_map
from tgn_ros.types import LightState


def car_rows(track, speed, n, x0, y0=0.0):
    """``n`` 10 Hz rows of a car driving east from (x0, y0) at ``speed`` m/s (INTERACTION format)."""
    return [(track, k, 100 * k, "Car", x0 + speed * 0.1 * k, y0, speed, 0.0, 0.0, 4.5, 1.8) for k in range(n)]


def write_site_map(folder, name="map", with_light=True):
    """A Lanelet2 map (two eastbound lanelets, 100 m, a light at x = 50) -> ``folder/<name>.json.gz``."""
    osm = os.path.join(folder, name + ".osm")
    write_osm(osm, with_light=with_light)
    m = import_lanelet2(osm, origin=(LAT0, LON0))
    path = os.path.join(folder, name + ".json.gz")
    save_map(m, path)
    return m, path


def write_recording(folder, name, m, map_file="map.json.gz", seconds=10.0, index=0):
    """One recording: three cars (speeds from ``index``) for ``seconds`` s -> ``folder/<name>.mcap``."""
    n = int(round(seconds * 10))
    v = 4.0 + index
    rows = car_rows(1, v, n, 2.0) + car_rows(2, v + 2.0, n, 0.0, 0.2) + car_rows(3, 0.5 * v, n, 20.0, -0.2)
    csv = os.path.join(folder, name + ".csv")
    write_tracks(csv, rows)
    bag = os.path.join(folder, name + ".mcap")
    import_track_file(csv, m, map_file, bag, start_stamp_s=1e9 + 100 * index, info={"name": name})
    os.remove(csv)
    return bag


def write_lights_only(folder, name, map_file="map.json.gz", seconds=10.0):
    """A recording of light states only (no object tracks: no ground truth)."""
    frames = [InputFrame(int(1e18) + k * 100_000_000, [], lights={300: LightState.RED}) for k in range(int(seconds * 10))]
    bag = os.path.join(folder, name + ".mcap")
    write_input_bag(bag, frames, {"format": "tgn_imported_recording", "version": 1, "map_file": map_file,
                                  "frame_id": "map", "name": name})
    return bag


def write_site(folder, count=5):
    """``count`` good recordings rec_0 .. on one map in ``folder``; returns the map path."""
    os.makedirs(folder, exist_ok=True)
    m, path = write_site_map(folder)
    for i in range(count):
        write_recording(folder, f"rec_{i}", m, index=i)
    return path


def tiny_model(path):
    """A seeded, untrained 16-wide tgn_fast model at 4 m/px (rasters 10x15) -> ``path``."""
    assert export_main(["--random-init", "--config", "tgn_fast", "--resolution", "4.0", "--set", "hidden=16",
                        "--set", "edge_hidden=16", "--seed", "0", "--out", str(path)]) == 0
    return str(path)
