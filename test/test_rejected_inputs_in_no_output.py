"""What the planner receives is what the node accepted: an input bag with 3 valid cars on the
built-in map and, in every objects message, a car at x = 1e12, a car with a 1e6 m box and a new
car stamped 1000 s in the future (listed first, before the first cycle, where the history buffer
once took its stamp as its clock); light 3 sent once as RED stamped 1e6 s ahead, then GREEN with
valid stamps.  Replayed with ``tgn replay`` (MarkerArray inputs, and Autoware TrackedObjects /
TrafficLightGroupArray inputs), every output topic read back: PredictedObjects and trajectories
carry only the 3 valid cars, no rejected id is in any output, light 3 reads GREEN."""
import math

import pytest

from msg_adapters.autoware import encode_tracked_objects, encode_traffic_light_groups, track_uuid, uuid_hex
from msg_adapters.bag import BagReader, BagWriter
from msg_adapters.bag_schemas import type_string
from msg_adapters.lights import encode_marker_lights
from msg_adapters.node_types import Marker
from msg_adapters.objects import encode_marker_objects
from msg_adapters.stamps import seconds_to_ns
from node_helpers import (INPUT_LIGHTS, SCENE, T0, diag_values, make_map, make_model, ros_domain,
                          scene_observations)
from tgn_ros.jobs.replay import main as replay_main
from tgn_ros.scene.builtin_scene import builtin_map
from tgn_ros.types import LightState, ObjectObservation

VALID = SCENE[:3]                       # track ids 1, 2, 3
VALID_IDS = {str(s[0]) for s in VALID}
FAR, HUGE = "901", "902"                 # x = 1e12; a 1e6 m box
FUTURE_BASE = 700                        # a new id per message, stamped 1000 s ahead
DURATION = 3.0                           # s of input at 10 Hz
STEPS = int(round(DURATION / 0.1)) + 1
REJECTED_IDS = {FAR, HUGE} | {str(FUTURE_BASE + k) for k in range(STEPS)}
LIGHT = 3


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("rejected_inputs")
    return make_model(d), make_map(d)


def _bad_cars(t: float, k: int):
    """(observations stamped ``t``, the future car stamped ``t + 1000``) of message ``k``."""
    (x, y), = [(o.x, o.y) for o in scene_observations(t, VALID[:1])]
    now = [ObjectObservation(FAR, "car", t, 1e12, y, 0.0, 4.5, 1.8),
           ObjectObservation(HUGE, "car", t, x + 5.0, y, 0.0, 1e6, 1.8)]
    future = ObjectObservation(str(FUTURE_BASE + k), "car", t + 1000.0, x, y + 3.0, 0.0, 4.5, 1.8)
    return now, future


def _marker_objects(t: float, k: int):
    now, future = _bad_cars(t, k)
    msg = encode_marker_objects([future], future.stamp, "map")  # the future car first
    msg.markers.extend(encode_marker_objects(scene_observations(t, VALID) + now, t, "map").markers)
    return [msg]


def _autoware_objects(t: float, k: int):
    """Two TrackedObjects (one header stamp per message): the future car's first."""
    now, future = _bad_cars(t, k)
    return [encode_tracked_objects([future], future.stamp, "map"),
            encode_tracked_objects(scene_observations(t, VALID) + now, t, "map")]


def _marker_lights(states, stamp):
    return encode_marker_lights(states, stamp, "map")


def _autoware_lights(states, stamp):
    return encode_traffic_light_groups(states, stamp)


INPUTS = {"markers": (_marker_objects, _marker_lights), "autoware": (_autoware_objects, _autoware_lights)}


def _write_bag(path, kind: str) -> None:
    objects_fn, lights_fn = INPUTS[kind]
    valid_lights = {k: LightState.parse(v) for k, v in INPUT_LIGHTS.items()}
    poison = lights_fn({LIGHT: LightState.RED}, T0 + 1e6)
    with BagWriter(path) as w:
        w.add_topic("/tgn_node/input/objects", type_string(objects_fn(T0, 0)[0]))
        w.add_topic("/tgn_node/input/traffic_lights", type_string(poison))
        w.write("/tgn_node/input/traffic_lights", poison, log_time_ns=seconds_to_ns(T0))
        for k in range(STEPS):
            t = round(T0 + 0.1 * k, 9)
            for msg in objects_fn(t, k):
                w.write("/tgn_node/input/objects", msg, log_time_ns=seconds_to_ns(t))
            w.write("/tgn_node/input/traffic_lights", lights_fn(valid_lights, t), log_time_ns=seconds_to_ns(t))


def _ids_in(topic: str, msg):
    """Every track id an output message names (PredictedObjects: UUID hex; map elements left out)."""
    return {i for i in _names_in(topic, msg) if not i.startswith("element")}


def _names_in(topic: str, msg):
    if topic.endswith("/trajectories"):
        return set(msg.joint_names)
    if topic.endswith("/objects"):
        return {uuid_hex(o.object_id) for o in msg.objects}
    if topic.endswith("/markers"):
        out = set()
        for m in msg.markers:
            if m.ns.endswith("/paths"):
                out.add(m.text)
            elif m.ns.endswith("/interactions"):
                out.update(m.text.split(" ")[0].split("->"))
        return out
    if topic.endswith("/interactions"):
        return {end for st in msg.status for end in st.name.split("->")}
    return set()


def _finite_numbers(msg) -> bool:
    """Every float of a PredictedObjects message is finite (poses, twists, shapes, paths)."""
    nums = []
    for o in msg.objects:
        k = o.kinematics
        p = k.initial_pose_with_covariance.pose
        tw = k.initial_twist_with_covariance.twist
        nums += [p.position.x, p.position.y, p.orientation.z, p.orientation.w, tw.linear.x, tw.linear.y,
                 o.shape.dimensions.x, o.shape.dimensions.y, o.existence_probability]
        for path in k.predicted_paths:
            nums += [c for q in path.path for c in (q.position.x, q.position.y, q.orientation.z, q.orientation.w)]
    return all(math.isfinite(x) for x in nums)


@pytest.mark.parametrize("kind", sorted(INPUTS))
def test_rejected_objects_and_future_stamps_reach_no_output(files, tmp_path, kind):
    model, map_path = files
    bag, out = str(tmp_path / f"{kind}.mcap"), str(tmp_path / f"{kind}.out.mcap")
    _write_bag(bag, kind)
    with ros_domain(27):
        assert replay_main([bag, "--out", out, "--model", model, "--map", map_path, "--no-progress"]) == 0
    uuid_of = {track_uuid(i).hex(): i for i in VALID_IDS | REJECTED_IDS}
    msgs = {}
    for topic, msg, log_ns in BagReader(out).messages():
        msgs.setdefault(topic.rsplit("/", 1)[-1], []).append((log_ns / 1e9, topic, msg))
    assert {"trajectories", "objects", "interactions", "traffic_lights", "markers", "diagnostics"} <= set(msgs)
    n_cycles = len(msgs["objects"])
    assert n_cycles >= int(DURATION / 0.5)
    for key in ("trajectories", "objects", "interactions", "markers"):
        for stamp, topic, msg in msgs[key]:
            named = {uuid_of.get(i, i) for i in _ids_in(topic, msg)}
            assert not named & REJECTED_IDS, (key, stamp, sorted(named & REJECTED_IDS))
            assert named <= VALID_IDS, (key, stamp, sorted(named - VALID_IDS))
    for stamp, _, msg in msgs["objects"]:
        assert _finite_numbers(msg), stamp
    # once a car has its history (after the first second), every cycle carries exactly the 3 cars
    late = [(s, m) for s, _, m in msgs["objects"] if s >= T0 + 1.0]
    assert len(late) >= 4
    for stamp, msg in late:
        assert {uuid_of[uuid_hex(o.object_id)] for o in msg.objects} == VALID_IDS, stamp
        assert all(len(o.kinematics.predicted_paths) == 1 for o in msg.objects), stamp
    for stamp, _, msg in msgs["trajectories"]:
        if stamp >= T0 + 1.0:
            assert {uuid_of.get(i, i) for i in msg.joint_names} == VALID_IDS, stamp
    # light 3: the RED stamped 1e6 s ahead was dropped; it reads GREEN from the first valid input on
    for stamp, _, msg in msgs["traffic_lights"]:
        (st,) = [s for s in msg.status if s.name == f"light:{LIGHT}"]
        assert {kv.key: kv.value for kv in st.values}["input"] == "GREEN", stamp
    # the drops are counted by reason (cumulative counters of the last cycle)
    values = diag_values(msgs["diagnostics"][-1][2])
    assert int(values["objects.future_stamp"]) == STEPS
    assert int(values["objects.implausible_position"]) == STEPS
    assert int(values["objects.implausible_size"]) == STEPS
    # the decoders report every map light of a message (UNKNOWN where it names none)
    assert int(values["lights.future_stamp"]) == len(builtin_map().light_ids())
    assert int(values.get("lights.out_of_order", 0)) == 0
