"""tgn replay refuses a bag it cannot feed to the node: an input topic of another message type,
or none of the input topics: exit 1, a clear message, no output written."""
import os

import pytest

from node_helpers import make_map, make_model, objects_msg, ros_domain


@pytest.fixture(scope="module", autouse=True)
def _domain():
    with ros_domain(24):
        yield


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay_inputs")
    return make_model(d), make_map(d)


def _bag(path, topics):
    """An MCAP with ``topics``: topic -> (type, [messages])."""
    from msg_adapters.bag import BagWriter

    w = BagWriter(str(path))
    try:
        for topic, (typ, msgs) in topics.items():
            w.add_topic(topic, typ)
            for k, m in enumerate(msgs):
                w.write(topic, m, log_time_ns=(100 + k) * 1_000_000_000)
    finally:
        w.close()
    return str(path)


def _run(bag, out, files):
    from tgn_ros.jobs.replay import main

    model, map_path = files
    return main([bag, "--out", str(out), "--model", model, "--map", map_path, "--no-progress"])


def test_an_input_topic_of_another_type_is_an_error(files, tmp_path, capsys):
    from std_msgs.msg import String

    bag = _bag(tmp_path / "string.mcap", {"/tgn_node/input/objects": ("std_msgs/msg/String",
                                                                      [String(data="x")] * 3)})
    out = tmp_path / "out.mcap"
    assert _run(bag, out, files) == 1
    err = capsys.readouterr().err
    assert "/tgn_node/input/objects has type std_msgs/msg/String" in err
    assert "visualization_msgs/msg/MarkerArray" in err and "Traceback" not in err
    assert not os.path.exists(out)


def test_a_bag_without_input_topics_is_an_error(files, tmp_path, capsys):
    bag = _bag(tmp_path / "other.mcap", {"/somewhere/else": ("visualization_msgs/msg/MarkerArray",
                                                            [objects_msg(100.0)])})
    out = tmp_path / "out.mcap"
    assert _run(bag, out, files) == 1
    err = capsys.readouterr().err
    assert "none of the node's input topics" in err and "/somewhere/else" in err
    assert not os.path.exists(out)


def test_a_bag_with_objects_only_replays_with_a_warning(files, tmp_path, capsys):
    bag = _bag(tmp_path / "objects.mcap", {"/tgn_node/input/objects": ("visualization_msgs/msg/MarkerArray",
                                                                       [objects_msg(100.0 + 0.1 * k) for k in range(5)])})
    out = tmp_path / "out.mcap"
    assert _run(bag, out, files) == 0
    err = capsys.readouterr().err
    assert "warning: the bag has no /tgn_node/input/traffic_lights" in err
    assert os.path.exists(out)


def test_a_remapped_input_topic_of_another_type_is_an_error_naming_the_played_topic(files, tmp_path, capsys):
    from std_msgs.msg import String
    from tgn_ros.jobs.replay import main

    bag = _bag(tmp_path / "string.mcap", {"/strings": ("std_msgs/msg/String", [String(data="x")] * 3)})
    out = tmp_path / "out.mcap"
    model, map_path = files
    assert main([bag, "--out", str(out), "--model", model, "--map", map_path, "--no-progress",
                 "--remap", "/strings:=~/input/objects"]) == 1
    err = capsys.readouterr().err
    assert "/tgn_node/input/objects has type std_msgs/msg/String" in err and "Traceback" not in err
    assert not os.path.exists(out)
