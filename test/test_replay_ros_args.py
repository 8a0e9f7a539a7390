"""``tgn replay --params-file FILE --remap FROM:=TO``: the node's ROS 2 params YAML and the topic
remappings of ``ros2 bag play``.  The README's Autoware command replays a bag recorded on Autoware's
topics with params/tgn_node.autoware.yaml; bad arguments are a one-line error with exit status 2."""
import os
import shlex

import numpy as np
import pytest
import yaml

from node_helpers import INPUT_LIGHTS, ROOT, SCENE, T0, make_map, make_model, ros_domain, scene_observations
from tgn_ros.replay.ros_args import (ParamsFileError, RemapError, load_params_file, parse_remaps,
                                     remap_topics)

AUTOWARE_OBJECTS = "/perception/object_recognition/tracking/objects"
AUTOWARE_LIGHTS = "/perception/traffic_light_recognition/traffic_signals"
AUTOWARE_EGO = "/localization/kinematic_state"
AUTOWARE_PARAMS = os.path.join(ROOT, "params", "tgn_node.autoware.yaml")
TRACKED = "autoware_perception_msgs/msg/TrackedObjects"
GROUPS = "autoware_perception_msgs/msg/TrafficLightGroupArray"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay_ros_args")
    return make_model(d), make_map(d)


def _write(path, doc):
    path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc))
    return str(path)


# ------------------------------------------------------------------------------ params file
def test_the_autoware_params_file_gives_the_node_its_parameters():
    params = load_params_file(AUTOWARE_PARAMS, "tgn_node")
    with open(AUTOWARE_PARAMS, encoding="utf-8") as f:
        assert params == yaml.safe_load(f)["/**"]["ros__parameters"]
    assert params["objects_type"] == "autoware" and params["lights_type"] == "autoware"


def test_the_entry_naming_the_node_wins_over_the_wildcard_and_nested_names_are_dotted(tmp_path):
    path = _write(tmp_path / "p.yaml", {
        "tgn_node": {"ros__parameters": {"rate_hz": 4.0, "qos": {"depth": 3}}},
        "/**": {"ros__parameters": {"rate_hz": 1.0, "fixed_frame": "odom"}},
        "other_node": {"ros__parameters": {"fixed_frame": "base_link"}},
        "/**/tgn_node": {"ros__parameters": {"ego_id": "ego"}},
    })
    assert load_params_file(path, "tgn_node") == {"rate_hz": 4.0, "qos.depth": 3, "fixed_frame": "odom",
                                                  "ego_id": "ego"}
    # another node: the /** entry, then its own
    assert load_params_file(path, "other_node") == {"rate_hz": 1.0, "fixed_frame": "base_link"}


@pytest.mark.parametrize("content, words", [
    (None, "does not exist"),
    ("objects_type: [autoware\n", "is not YAML (line"),
    ("objects_type: autoware\nrate_hz: 2.0\n", "not a ROS 2 params file"),
    ("tgn_node:\n  rate_hz: 2.0\n", "not a ROS 2 params file"),
    ("- a\n- b\n", "not a ROS 2 params file"),
    ("", "not a ROS 2 params file"),
    ("tgn_node:\n  ros__parameters: 3\n", "ros__parameters is not a mapping"),
    ("other_node:\n  ros__parameters:\n    rate_hz: 2.0\n", "has no parameters for tgn_node (it names /other_node"),
    ("/**:\n  ros__parameters:\n    rate_hz:\n", "parameter 'rate_hz' has no value"),
])
def test_a_params_file_that_is_missing_or_not_a_params_yaml_is_an_error_naming_it(tmp_path, content, words):
    path = str(tmp_path / "p.yaml") if content is None else _write(tmp_path / "p.yaml", content)
    with pytest.raises(ParamsFileError) as exc:
        load_params_file(path, "tgn_node")
    msg = str(exc.value)
    assert path in msg and words in msg and "\n" not in msg


def test_a_directory_is_not_a_params_file(tmp_path):
    with pytest.raises(ParamsFileError, match="is a directory"):
        load_params_file(str(tmp_path), "tgn_node")


# ------------------------------------------------------------------------------ remaps
def test_remaps_resolve_node_relative_names_and_rename_the_bag_topics():
    remaps = parse_remaps([f"{AUTOWARE_OBJECTS}:=~/input/objects", "signals:=/tgn_node/input/traffic_lights"],
                          "tgn_node")
    assert remaps == {AUTOWARE_OBJECTS: "/tgn_node/input/objects", "/signals": "/tgn_node/input/traffic_lights"}
    played = remap_topics({AUTOWARE_OBJECTS: TRACKED, "/signals": GROUPS, "/tf": "tf2_msgs/msg/TFMessage"}, remaps)
    assert played == {"/tgn_node/input/objects": (AUTOWARE_OBJECTS, TRACKED),
                      "/tgn_node/input/traffic_lights": ("/signals", GROUPS), "/tf": ("/tf", "tf2_msgs/msg/TFMessage")}


@pytest.mark.parametrize("item", ["/a=/b", "/a", ":=/b", "/a:=", "/a :=/b", "/a:=/b:=/c"])
def test_a_malformed_remap_is_an_error(item):
    with pytest.raises(RemapError, match="expects FROM:=TO") as exc:
        parse_remaps([item], "tgn_node")
    assert repr(item) in str(exc.value)


def test_two_recorded_topics_on_one_name_are_an_error():
    with pytest.raises(RemapError, match="given twice"):
        parse_remaps(["/a:=/x", "/a:=/y"], "tgn_node")
    with pytest.raises(RemapError, match="/a and /tgn_node/input/objects would both be played on /tgn_node/input/objects"):
        remap_topics({"/a": TRACKED, "/tgn_node/input/objects": TRACKED}, {"/a": "/tgn_node/input/objects"})


# ------------------------------------------------------------------------------ tgn replay
def _autoware_bag(path, seconds=4.0, objects_topic=AUTOWARE_OBJECTS, lights_topic=AUTOWARE_LIGHTS, ego=False):
    """The node_helpers scene as Autoware's tracker and light recognizer publish it, every 0.1 s;
    ``ego``: with the ego's odometry on ``/localization/kinematic_state`` (child frame base_link,
    behind vehicle 1 on its lane at 5 m/s)."""
    from msg_adapters.autoware import encode_tracked_objects, encode_traffic_light_groups
    from msg_adapters.bag import BagWriter
    from msg_adapters.objects import encode_odometry
    from msg_adapters.stamps import seconds_to_ns
    from tgn_ros.types import LightState

    states = {k: LightState.parse(v) for k, v in INPUT_LIGHTS.items()}
    with BagWriter(str(path)) as w:
        w.add_topic(objects_topic, TRACKED)
        w.add_topic(lights_topic, GROUPS)
        if ego:
            w.add_topic(AUTOWARE_EGO, "nav_msgs/msg/Odometry")
        for k in range(int(round(seconds / 0.1)) + 1):
            t = round(T0 + 0.1 * k, 9)
            if ego:  # before the objects, whose message starts the cycle of that time
                (obs,) = scene_observations(t, scene=(("base_link", "builtin_r2_0", 80.0, 5.0),))
                w.write(AUTOWARE_EGO, encode_odometry(obs, "map"), log_time_ns=seconds_to_ns(t))
            w.write(objects_topic, encode_tracked_objects(scene_observations(t), t, "map"), log_time_ns=seconds_to_ns(t))
            w.write(lights_topic, encode_traffic_light_groups(states, t), log_time_ns=seconds_to_ns(t))
    return str(path)


def _counters(err):
    """The ``replay: counters: k=v, ...`` line of ``tgn replay``'s stderr as a dict."""
    (line,) = [l for l in err.splitlines() if l.startswith("replay: counters: ")]
    return {k: int(v) for k, v in (kv.split("=") for kv in line[len("replay: counters: "):].split(", "))}


def _readme_replay_command():
    """The ``tgn replay`` command of the README's Autoware section, as an argv."""
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        text = f.read()
    section = text.split("\n### Autoware\n", 1)[1].split("\n### ", 1)[0]
    blocks = [b.split("```", 1)[0] for b in section.split("```bash\n")[1:]]
    (block,) = [b for b in blocks if b.startswith("tgn replay ")]
    return shlex.split(block.replace("\\\n", " "))


def _outputs(path, topic):
    from msg_adapters.bag import BagReader

    return [(log_ns, msg) for t, msg, log_ns in BagReader(path).messages(topics=[topic])]


def test_the_readme_autoware_command_replays_a_bag_recorded_on_autowares_topics(files, tmp_path, capsys):
    from msg_adapters.autoware import track_uuid, uuid_hex
    from tgn_ros.cli import main as tgn_main

    model, map_path = files
    argv = _readme_replay_command()
    assert argv[:2] == ["tgn", "replay"]
    assert f"{AUTOWARE_OBJECTS}:=/tgn_node/input/objects" in argv and f"{AUTOWARE_LIGHTS}:=/tgn_node/input/traffic_lights" in argv
    bag, out = str(tmp_path / "drive.mcap"), str(tmp_path / "drive.predictions.mcap")
    _autoware_bag(bag)
    # the README's file names -> this test's files (each must be in the command)
    files_of = {"drive.mcap": bag, "drive.predictions.mcap": out, "area.tgn_map.json.gz": map_path,
                "params/tgn_node.autoware.yaml": AUTOWARE_PARAMS}
    assert set(files_of) <= set(argv)
    argv = [files_of.get(a, a) for a in argv[1:]] + ["--model", model, "--no-progress", "--no-foxglove"]
    with ros_domain(41):
        assert tgn_main(argv) == 0
    err = capsys.readouterr().err
    # the bag has no ego odometry although the params set ego_id: the remap is a warning, no error
    assert "warning: --remap /localization/kinematic_state:=/tgn_node/input/ego_odometry: the bag has no topic" in err
    assert "none of the node's input topics" not in err and "Traceback" not in err
    predicted = _outputs(out, "/tgn_node/output/objects")
    # cycle_trigger: objects (the params file), at most rate_hz = 2 per second: 4 s of objects -> 9 cycles
    assert len(predicted) == 9
    hex_of = {track_uuid(str(s[0])).hex(): str(s[0]) for s in SCENE}
    for log_ns, msg in predicted:
        recorded = {track_uuid(o.track_id).hex(): (o.x, o.y) for o in scene_observations(log_ns * 1e-9)}
        got = {uuid_hex(o.object_id): o for o in msg.objects}
        assert set(got) == set(hex_of), log_ns
        for uid, obj in got.items():
            assert obj.kinematics.predicted_paths, (log_ns, hex_of[uid])
            for path in obj.kinematics.predicted_paths:
                xy = np.array([[p.position.x, p.position.y] for p in path.path])
                assert xy.shape == (13, 2) and np.isfinite(xy).all()
                # the path starts at the pose the bag recorded for the object at the cycle's stamp
                assert xy[0] == pytest.approx(recorded[uid], abs=1e-3)


def test_the_remapped_ego_odometry_reaches_the_node_and_metrics_read_the_remapped_objects(files, tmp_path, capsys):
    """With /localization/kinematic_state in the bag, the README command's remap feeds the ego
    (ego_id: ego of the params file); --metrics scores against the objects of the remapped topic."""
    from tgn_ros.jobs.replay import main

    model, map_path = files
    argv = _readme_replay_command()
    remaps = [a for a in argv if ":=" in a]
    assert f"{AUTOWARE_EGO}:=/tgn_node/input/ego_odometry" in remaps
    bag = _autoware_bag(tmp_path / "drive.mcap", seconds=8.0, ego=True)  # 8 s: a whole 6 s future in the bag
    out = str(tmp_path / "out.mcap")
    with ros_domain(44):
        assert main([bag, "--out", out, "--model", model, "--map", map_path, "--no-progress", "--no-foxglove",
                     "--params-file", AUTOWARE_PARAMS, "--metrics", "--metrics-out", str(tmp_path),
                     *[x for r in remaps for x in ("--remap", r)]]) == 0
    err = capsys.readouterr().err
    assert "the bag has no topic" not in err
    counters = _counters(err)
    assert counters["ego.observations"] == 81 and "ego.not_in_graph" not in counters, counters
    metrics = yaml.safe_load((tmp_path / "metrics.json").read_text())
    assert metrics["actor_samples"] > 0 and metrics["actors_with_full_future"] > 0, metrics


def test_without_the_remaps_the_autoware_bag_has_none_of_the_inputs(files, tmp_path, capsys):
    from tgn_ros.jobs.replay import main

    model, map_path = files
    bag = _autoware_bag(tmp_path / "drive.mcap", seconds=1.0)
    out = str(tmp_path / "out.mcap")
    with ros_domain(42):
        assert main([bag, "--out", out, "--model", model, "--map", map_path, "--no-progress",
                     "--params-file", AUTOWARE_PARAMS]) == 1
    assert "the bag has none of the node's input topics" in capsys.readouterr().err
    assert not os.path.exists(out)


def test_input_types_are_detected_on_the_remapped_names_and_param_wins_over_the_file(files, tmp_path, capsys):
    """No objects_type / lights_type given: the remapped Autoware topics pick them; the params
    file's rate_hz 1 (timer cycles) is overridden by --param rate_hz=2."""
    from tgn_ros.jobs.replay import main

    model, map_path = files
    bag = _autoware_bag(tmp_path / "drive.mcap", seconds=4.0, objects_topic="/tracks", lights_topic="/signals")
    params = _write(tmp_path / "timer.yaml", {"tgn_node": {"ros__parameters": {"rate_hz": 1.0, "cycle_trigger": "timer"}}})
    cycles = {}
    with ros_domain(43):
        for rate in (None, 2.0):
            out = str(tmp_path / f"out_{rate}.mcap")
            extra = [] if rate is None else ["--param", f"rate_hz={rate}"]
            assert main([bag, "--out", out, "--model", model, "--map", map_path, "--no-progress", "--no-foxglove",
                         "--params-file", params, "--remap", "/tracks:=~/input/objects",
                         "--remap", "/signals:=~/input/traffic_lights", *extra]) == 0, capsys.readouterr().err
            predicted = _outputs(out, "/tgn_node/output/objects")
            assert predicted and all(len(m.objects) == len(SCENE) for _, m in predicted)
            cycles[rate] = sorted(log_ns for log_ns, _ in predicted)
    # timer boundaries in 100.0 .. 104.0 s: every 1 s from the file, every 0.5 s from --param
    assert cycles[None] == [int(round((T0 + k) * 1e9)) for k in range(5)]
    assert cycles[2.0] == [int(round((T0 + 0.5 * k) * 1e9)) for k in range(9)]


@pytest.mark.parametrize("args, words", [
    (["--remap", "/perception/object_recognition/tracking/objects=/tgn_node/input/objects"],
     "--remap expects FROM:=TO"),
    (["--params-file", "{tmp}/missing.yaml"], "--params-file {tmp}/missing.yaml does not exist"),
    (["--params-file", "{tmp}/plain.yaml"], "--params-file {tmp}/plain.yaml is not a ROS 2 params file"),
    (["--params-file", "{tmp}/broken.yaml"], "--params-file {tmp}/broken.yaml is not YAML"),
])
def test_bad_remap_or_params_file_is_a_one_line_error_with_exit_status_2(tmp_path, capsys, args, words):
    from tgn_ros.jobs.replay import main

    bag = tmp_path / "in.mcap"
    bag.write_bytes(b"")  # never opened: the arguments are checked first
    _write(tmp_path / "plain.yaml", "rate_hz: 2.0\n")
    _write(tmp_path / "broken.yaml", "/**: {ros__parameters: [\n")
    out = tmp_path / "out.mcap"
    args = [a.format(tmp=tmp_path) for a in args]
    assert main([str(bag), "--out", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("tgn replay: error: ") and err.count("\n") == 1, err
    assert words.format(tmp=tmp_path) in err
    assert not out.exists()
