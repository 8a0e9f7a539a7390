"""``tgn replay``: run a recorded MCAP bag through the node and record its outputs.

    tgn replay IN.mcap --out OUT.mcap [--model M] [--map MAP] [--params-file FILE]
               [--remap FROM:=TO ...] [--param NAME=VALUE ...] [--realtime] [--metrics]
               [--metrics-out DIR] [--no-progress]

The bag's input topics (``/tgn_node/input/objects``, ``/tgn_node/input/traffic_lights``,
``/tgn_node/input/ego_odometry``; the recorded types of the first two pick ``objects_type`` /
``lights_type``: MarkerArray, Odometry or Autoware's TrackedObjects / TrafficLightGroupArray) go
through the same ``tgn_ros.ros.TgnNode`` class the live node runs, in this process, in a private
rclpy context (discovery off: nothing outside the process is seen or disturbed) on simulated
time (``use_sim_time``, ``/clock``).  Every output topic (``~/output/trajectories``,
``~/output/interactions``, ``~/output/traffic_lights``, ``~/output/markers``, ``~/output/objects``, ``/diagnostics``)
is written to OUT.mcap (rosbag2-compatible MCAP, ``msg_adapters.bag.BagWriter``; log time = the
header stamp), and the predictions as Foxglove ``SceneUpdate`` messages (paths, interaction
arrows, light states; Foxglove / Lichtblick's 3D panel does not draw ``MultiDOFJointTrajectory``)
to ``<OUT stem>.foxglove.mcap`` (``tgn_ros.replay.foxglove_scene``).

Timing (cycle period P = 1 / ``rate_hz`` of the node, 0.5 s; boundaries are the multiples of P
in bag log time, integer nanoseconds):

* default, as fast as possible and deterministic: messages are taken in file order; before a
  message with log time t, every cycle boundary b < t not yet run is run -- ``/clock`` is set to
  b (the session spins until the node clock reads exactly b) and the node's cycle method runs.
  Then ``/clock`` is set to t and the message is handed to the node's subscription callback:
  its CDR bytes where the subscription takes bytes, as DDS hands them to the live node
  (MarkerArray and TrackedObjects inputs: size check, then the decoders of the bytes), else the
  deserialized message.
  So a cycle at b sees exactly the messages with log time <= b.  After the last message, the
  boundaries up to the last log time are run.  The node's timer is not started.  Two runs give
  the same predictions.
* ``--realtime``: the node's timer runs on the simulated clock, which a driver publishes on
  ``/clock`` following the wall clock from the first log time; the messages are published over
  DDS at their log times.  Outputs depend on thread scheduling (not deterministic).

Replay follows the node's ``cycle_trigger`` (``--param cycle_trigger=objects``;
``tgn_ros.ros.cycle_trigger``): with ``objects`` there are no boundaries; a cycle runs at the stamp
of an objects message that is a period after the last cycle's stamp.  Deterministic: after such
a message is handed to the node at log time t, its cycle runs at t; one the rule defers (less
than a period of the clock since the last cycle start) runs at its due time d, before the first
message with log time > d, so it sees the messages with log time <= d.  After the last message
a deferred cycle still due runs.  ``--realtime``: the node schedules its cycles itself on the
simulated clock, as the live node does.

Parameters, the ROS conventions (``tgn_ros.replay.ros_args``): ``--params-file FILE`` is the
node's ROS 2 params YAML (``/**:`` or ``tgn_node:`` ``ros__parameters:``, as
``params/tgn_node.autoware.yaml``); ``--param NAME=VALUE``, ``--model`` and ``--map`` win over
it.  ``--remap FROM:=TO`` (repeatable, as ``ros2 bag play --remap``) plays the recorded topic
FROM on TO, e.g. Autoware's ``/perception/object_recognition/tracking/objects:=/tgn_node/input/objects``
(``~/input/objects`` names the same topic); the input types are detected on the remapped names.
A malformed ``--remap`` (no ``:=``) or a ``--params-file`` that does not exist or is not a
params YAML: a one-line error, exit status 2.

Map: ``--map`` if given, else the parameters' ``map_path`` when not empty, else the map recorded
with the bag (the info's ``map_file``, ``<bag stem>.map.json.gz`` or ``<bag>.map.json.gz`` next
to it, as ``tgn simulate`` writes), else the shipped demo map.  The ego vehicle (``ego_id``) comes from
the scenario info (``/scenario/info`` or ``<bag>.info.json``) when present.

A truncated or corrupt input bag: everything before the damage is replayed, the output bag is
closed properly (readable), the error is printed and the exit status is 1.

``--metrics`` (needs ground truth in the bag): ``tgn_ros.evaluation.replay_metrics`` scores the
predicted actors of every cycle against the bag's own tracks (read through the same decoders as
the node, ``GroundTruth.from_bag``): ADE / FDE at 6 s and collision rate, beside constant
velocity on the same samples; interaction accuracy against the autolabeler on the true paths;
hidden-light accuracy.  It prints a table and writes ``metrics.json`` and ``metrics.md`` to
``--metrics-out`` (default: the output bag's folder).
"""
from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import yaml
from tqdm import tqdm

from msg_adapters.bag import BagReader, BagReadError, BagWriter
from msg_adapters.outputs import LEVEL_ERROR, LEVEL_WARN
from msg_adapters.scenario import TOPIC_OBJECTS
from tgn_ros.ros.allocator import keep_freed_memory
from tgn_ros.evaluation.ground_truth import GroundTruth
from tgn_ros.evaluation.replay_metrics import compute_metrics, metrics_table, write_metrics
from tgn_ros.replay.foxglove_scene import SceneWriter, scene_update
from tgn_ros.ros import NODE_NAME, SimTimeSession, StartupError
from tgn_ros.scene.map_format import MapData

from ..replay.inputs import INPUT_TYPE_PARAMS, NS, ReplayInputError, check_input_topics, read_info, resolve_map
from ..replay.ros_args import RemapError, load_params_file, parse_remaps, remap_topics


# ----------------------------------------------------------------------------- replay
@dataclass
class ReplayResult:
    cycles: int = 0
    messages_in: int = 0
    messages_out: int = 0
    predictions: list = field(default_factory=list)  # Predictions per cycle (kept for --metrics)
    error: str = ""
    warn_cycles: int = 0
    error_cycles: int = 0
    counters: Dict[str, int] = field(default_factory=dict)
    last_stamp_ns: int = -1
    map_data: Optional[MapData] = None  # the map the node ran on (a tgn_map, or a Lanelet2 .osm it converted)


def _output_types() -> Dict[str, str]:
    return {"~/output/trajectories": "trajectory_msgs/msg/MultiDOFJointTrajectory",
            "~/output/interactions": "diagnostic_msgs/msg/DiagnosticArray",
            "~/output/traffic_lights": "diagnostic_msgs/msg/DiagnosticArray",
            "~/output/markers": "visualization_msgs/msg/MarkerArray",
            "~/output/objects": "autoware_perception_msgs/msg/PredictedObjects",
            "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}


def replay(bag: str, out: str, params: Dict[str, object], realtime: bool = False,
           keep_predictions: bool = False, progress: bool = True, speed: float = 1.0,
           foxglove: bool = True, remaps: Optional[Dict[str, str]] = None) -> ReplayResult:
    """Replay ``bag`` through a ``TgnNode`` into ``out`` (see module doc); never leaves ``out`` open.
    ``foxglove``: also write the predictions as Foxglove ``SceneUpdate`` messages to
    ``foxglove_path(out)`` (``tgn_ros.replay.foxglove_scene``; Foxglove / Lichtblick's 3D panel).
    ``remaps``: {recorded topic: topic it is played on} (``ros_args.parse_remaps``).

    Raises ``StartupError`` (from the node) for a bad model / map, ``ReplayInputError`` for a bag
    that cannot feed the node (``RemapError`` when two recorded topics are remapped onto one); a
    damaged input bag ends the replay early with ``ReplayResult.error`` set.
    """
    result = ReplayResult()
    reader = BagReader(bag)
    recorded = reader.topics()
    for src in sorted(set(remaps or {}) - set(recorded)):
        print(f"replay: warning: --remap {src}:={remaps[src]}: the bag has no topic {src}", file=sys.stderr)
    played = remap_topics(recorded, remaps)  # played topic -> (recorded topic, type)
    topics = {dst: type_str for dst, (_, type_str) in played.items()}
    for (topic, type_str), (name, value) in INPUT_TYPE_PARAMS.items():
        if name not in params and topics.get(topic) == type_str:
            params = dict(params, **{name: value})
    session = SimTimeSession(params, timer=realtime)
    lock = threading.Lock()
    node = session.node
    result.map_data = node.map
    period_ns = int(round(NS / float(node.params["rate_hz"])))
    objects_trigger = session.cycle_trigger == "objects"
    objects_topic = node.objects_sub.topic_name
    objects_in = 0
    writer = None
    scene = None
    try:
        check_input_topics(topics, session.input_topics)
        # the ego odometry is optional (the node warns in the log when ego_id's track is missing)
        missing = sorted(set(session.input_topics) - set(topics) - {node.ego_sub.topic_name})
        if missing:
            print(f"replay: warning: the bag has no {', '.join(missing)}", file=sys.stderr)
        writer = BagWriter(out)
        names = {"~/output/trajectories": node.pub_trajectories.topic_name,
                 "~/output/interactions": node.pub_interactions.topic_name,
                 "~/output/traffic_lights": node.pub_lights.topic_name,
                 "~/output/markers": node.pub_markers.topic_name,
                 "~/output/objects": node.pub_objects.topic_name,
                 "/diagnostics": node.pub_diagnostics.topic_name}
        for key, type_str in _output_types().items():
            writer.add_topic(names[key], type_str)
        if foxglove:
            scene = SceneWriter(foxglove_path(out))
        wanted = set(session.input_topics) & set(played)
        source = {dst: played[dst][0] for dst in wanted}  # played input topic -> recorded topic
        played_as = {src: dst for dst, src in source.items()}

        def record(res) -> None:
            with lock:
                for topic, msg in res.messages.items():
                    writer.write(topic, msg, log_time_ns=res.stamp_ns)
                    result.messages_out += 1
                result.cycles += 1
                result.last_stamp_ns = max(result.last_stamp_ns, res.stamp_ns)
                result.warn_cycles += int(res.level == LEVEL_WARN)
                result.error_cycles += int(res.level == LEVEL_ERROR)
                if keep_predictions and res.predictions is not None:
                    result.predictions.append(res.predictions)
                if scene is not None and res.predictions is not None:
                    scene.write(scene_update(res.predictions, element_positions=node.element_positions), res.stamp_ns)

        node.cycle_listeners.append(record)
        bar = tqdm(desc="replay", unit="msg", disable=not progress, total=None)
        last_ns = None
        next_cycle = None
        try:
            if realtime:
                session.spin_in_background()
                wall0 = sim0 = None
            # CDR bytes where the node's subscription takes bytes: the live node's decoders
            for recorded_topic, msg, log_ns in reader.messages(
                    topics=sorted(source.values()),
                    raw_topics=[source[t] for t in session.raw_topics if t in source]):
                topic = played_as[recorded_topic]
                if next_cycle is None:
                    next_cycle = -(-log_ns // period_ns) * period_ns  # first boundary >= first message
                if realtime:
                    if wall0 is None:
                        wall0, sim0 = time.monotonic(), log_ns
                    _pace(session, wall0, sim0, log_ns, speed)
                    session.publish_input(topic, msg)
                elif objects_trigger:
                    _run_due_cycles(session, log_ns)
                    if log_ns >= session.now_ns():
                        session.set_clock(log_ns)
                    session.feed(topic, msg)
                    _run_due_cycles(session, session.now_ns() + 1)
                else:
                    while next_cycle < log_ns:
                        session.set_clock(next_cycle)
                        session.cycle()
                        next_cycle += period_ns
                    if log_ns >= session.now_ns():
                        session.set_clock(log_ns)
                    session.feed(topic, msg)
                objects_in += int(topic == objects_topic)
                last_ns = log_ns if last_ns is None else max(last_ns, log_ns)
                result.messages_in += 1
                bar.update(1)
        except BagReadError as exc:
            result.error = str(exc)
        finally:
            bar.close()
        if last_ns is not None and objects_trigger:
            if realtime:
                _drain_triggered(session, objects_in, last_ns)
            else:
                _run_due_cycles(session, None)
        elif last_ns is not None and next_cycle is not None:
            if realtime:
                # let the timer fire for the boundaries up to the last message, then stop
                want = (last_ns // period_ns) * period_ns
                _pace(session, wall0, sim0, want, speed)
                deadline = time.monotonic() + 5.0 + 2 * period_ns / NS
                while time.monotonic() < deadline:
                    with lock:
                        if result.last_stamp_ns >= want:
                            break
                    session.publish_clock(want)
                    time.sleep(0.02)
            else:
                while next_cycle <= last_ns:
                    session.set_clock(next_cycle)
                    session.cycle()
                    next_cycle += period_ns
        result.counters = node.counters()
    finally:
        try:
            session.close()
        finally:
            with lock:
                if writer is not None:
                    writer.close()  # also after Ctrl-C: the output is a complete, readable bag
                if scene is not None:
                    scene.close()
    return result


def _run_due_cycles(session, before_ns: Optional[int]) -> None:
    """``cycle_trigger: objects``, deterministic: run the input-triggered cycles due before
    ``before_ns`` (None: every one still due), the clock set to each one's due time."""
    while True:
        due = session.cycle_due_ns()
        if due is None or (before_ns is not None and due >= before_ns):
            return
        if due > session.now_ns():
            session.set_clock(due)
        session.cycle()


def _drain_triggered(session, objects_in: int, last_ns: int, timeout: float = 5.0) -> None:
    """``cycle_trigger: objects``, ``--realtime``: hold the clock at the last log time (or at a
    deferred cycle's due time) until the node has every objects message and no cycle runs or is due."""
    node = session.node
    deadline = time.monotonic() + timeout + 2 * node.period
    held = last_ns  # never published lower again: a clock going back would restart the trigger rule
    while time.monotonic() < deadline:
        if node.counters().get("objects.messages", 0) >= objects_in and node.trigger_idle:
            return
        held = max(held, session.cycle_due_ns() or 0)
        session.publish_clock(held)
        time.sleep(0.02)


def foxglove_path(out: str) -> str:
    """``<out stem>.foxglove.mcap``: the Foxglove scene file written beside a replay's output bag."""
    stem = out[:-5] if out.endswith(".mcap") else out
    return stem + ".foxglove.mcap"


def replay_command(prog: str, bag: str, out: str, params: Dict[str, object],
                   **kwargs) -> Tuple[Optional[ReplayResult], int]:
    """``replay`` for a command line (``tgn replay``, ``tgn demo``): a bad model / map, an
    unreadable bag or a bag without usable input topics (``ReplayInputError``: none present, or
    one of another type) is printed as ``<prog>: error: ...`` and gives ``(None, exit code)`` (2,
    1, 1; 2 for remaps that put two recorded topics on one name; 130 on Ctrl-C, with what was
    replayed so far kept in ``out``); otherwise the one-line summary is printed and
    ``(result, 0)`` returned."""
    keep_freed_memory()  # as tgn_node's main() does
    t0 = time.perf_counter()
    try:
        res = replay(bag, out, params, **kwargs)
    except (StartupError, RemapError) as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return None, 2
    except BagReadError as exc:
        print(f"{prog}: error: input bag unreadable: {exc}", file=sys.stderr)
        return None, 1
    except ReplayInputError as exc:
        print(f"{prog}: error: {exc}; nothing replayed", file=sys.stderr)
        return None, 1
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; {out} holds the cycles replayed so far", file=sys.stderr)
        return None, 130
    wall = time.perf_counter() - t0
    print(f"{prog.split()[-1]}: {res.messages_in} input messages, {res.cycles} cycles ({res.warn_cycles} overrun, "
          f"{res.error_cycles} failed), {res.messages_out} output messages in {wall:.1f} s -> {out}",
          file=sys.stderr)
    return res, 0


def _pace(session, wall0: float, sim0: int, target_ns: int, speed: float) -> None:
    """Publish the sim clock following the wall clock until it reaches ``target_ns``."""
    while True:
        sim = sim0 + int((time.monotonic() - wall0) * speed * NS)
        if sim >= target_ns:
            session.publish_clock(target_ns)
            return
        session.publish_clock(sim)
        time.sleep(min(0.01, (target_ns - sim) / NS / speed))


# ----------------------------------------------------------------------------- CLI
def main(argv: Optional[List[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="tgn replay", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", help="input MCAP bag (tgn simulate or ros2 bag record -s mcap)")
    ap.add_argument("--out", required=True, help="output MCAP bag with the node's outputs")
    ap.add_argument("--model", default="", help="TorchScript model (default: the node's shipped model)")
    ap.add_argument("--map", default="", help="map file (default: the bag's side map, else the shipped one)")
    ap.add_argument("--realtime", action="store_true", help="pace by the wall clock (node timer on sim time)")
    ap.add_argument("--speed", type=float, default=1.0, help="--realtime speed factor (default 1)")
    ap.add_argument("--metrics", action="store_true", help="compute ADE/FDE, collisions, interaction and light accuracy")
    ap.add_argument("--metrics-out", default=None, help="folder for metrics.json / metrics.md (default: next to --out)")
    ap.add_argument("--params-file", default=None, metavar="FILE",
                    help="the node's ROS 2 params YAML (/** or tgn_node: ros__parameters:), e.g. "
                         "params/tgn_node.autoware.yaml; --param, --model and --map win over it")
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="extra node parameter (YAML value), e.g. --param rate_hz=2.0 (repeatable)")
    ap.add_argument("--remap", action="append", default=[], metavar="FROM:=TO",
                    help="play the recorded topic FROM on TO, as ros2 bag play --remap, e.g. "
                         "/perception/object_recognition/tracking/objects:=/tgn_node/input/objects (repeatable)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--no-foxglove", action="store_true", help="do not write <out stem>.foxglove.mcap")
    args = ap.parse_args(argv)

    bag = args.bag
    if not os.path.isfile(bag):
        print(f"tgn replay: error: input bag {bag!r} does not exist", file=sys.stderr)
        return 2
    if os.path.abspath(args.out) == os.path.abspath(bag):
        print("tgn replay: error: --out must differ from the input bag", file=sys.stderr)
        return 2
    if args.speed <= 0:
        print("tgn replay: error: --speed must be > 0", file=sys.stderr)
        return 2
    params: Dict[str, object] = {}
    try:
        remaps = parse_remaps(args.remap, NODE_NAME)
        if args.params_file is not None:
            params.update(load_params_file(args.params_file, NODE_NAME))
        for item in args.param:
            if "=" not in item:
                raise ValueError(f"--param expects NAME=VALUE, got {item!r}")
            k, v = item.split("=", 1)
            params[k] = yaml.safe_load(v)
    except (ValueError, yaml.YAMLError) as exc:  # ParamsFileError, RemapError are ValueErrors
        print(f"tgn replay: error: {exc}", file=sys.stderr)
        return 2
    info = read_info(bag)
    # --model / --map, else the parameters' (--param, params file) when not empty, else the bag's / shipped
    map_path = resolve_map(bag, args.map or str(params.get("map_path") or ""), info)
    params["model_path"] = args.model or str(params.get("model_path") or "")
    params["map_path"] = map_path
    if info.get("ego_track_id") is not None and "ego_id" not in params:
        params["ego_id"] = str(info["ego_track_id"])
    print(f"replay {bag} -> {args.out}: map {map_path or '(shipped)'}, model {params['model_path'] or '(shipped)'}"
          f"{', params ' + args.params_file if args.params_file else ''}"
          f"{', realtime' if args.realtime else ''}", file=sys.stderr)
    res, rc = replay_command("tgn replay", bag, args.out, params, realtime=args.realtime,
                             keep_predictions=args.metrics, progress=not args.no_progress, speed=args.speed,
                             foxglove=not args.no_foxglove, remaps=remaps)
    if res is None:
        return rc
    drops = {k: v for k, v in res.counters.items() if v and not k.endswith(".messages") and k not in ("cycles",)}
    if drops:
        print("replay: counters: " + ", ".join(f"{k}={v}" for k, v in drops.items()), file=sys.stderr)
    if args.metrics:
        fixed_frame = str(params.get("fixed_frame", "map"))
        # the ground truth from the recorded topic played on the node's objects input
        objects_topic = next((src for src, dst in remaps.items() if dst == TOPIC_OBJECTS), TOPIC_OBJECTS)
        gt = GroundTruth.from_bag(bag, fixed_frame, res.map_data.light_ids(), objects_topic=objects_topic)
        dt = res.predictions[0].dt if res.predictions else 0.5
        m = compute_metrics(res.predictions, gt, dt, map_data=res.map_data)  # with the map-based baseline
        m.update(bag=bag, model=params["model_path"] or "(shipped)", map=params["map_path"] or "(shipped)",
                 input_error=res.error or gt.error or None, realtime=bool(args.realtime))
        out_dir = args.metrics_out or os.path.dirname(os.path.abspath(args.out))
        jpath, mpath = write_metrics(m, out_dir)
        width = max(len(k) for k, _ in metrics_table(m))
        for k, v in metrics_table(m):
            print(f"{k:<{width}}  {v}")
        print(f"metrics -> {jpath}, {mpath}", file=sys.stderr)
    if res.error:
        print(f"tgn replay: error: input bag damaged, replayed up to the damage: {res.error}\n"
              f"tgn replay: the output {args.out} holds everything processed before it", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
