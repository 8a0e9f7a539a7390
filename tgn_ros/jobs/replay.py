"""``tgn replay``: run a recorded MCAP bag through the node and record its outputs.

    tgn replay IN.mcap --out OUT.mcap [--model M] [--map MAP] [--realtime] [--metrics]
               [--metrics-out DIR] [--no-progress]

The bag's input topics (``/tgn_node/input/objects``, ``/tgn_node/input/traffic_lights``; their
recorded types pick ``objects_type`` / ``lights_type``: MarkerArray, Odometry or Autoware's
TrackedObjects / TrafficLightGroupArray) go through the same ``tgn_ros.node.TgnNode`` class the live node runs, in this process, in a private
rclpy context (discovery off: nothing outside the process is seen or disturbed) on simulated
time (``use_sim_time``, ``/clock``).  Every output topic (``~/output/trajectories``,
``~/output/interactions``, ``~/output/traffic_lights``, ``~/output/markers``, ``~/output/objects``, ``/diagnostics``)
is written to OUT.mcap (rosbag2-compatible MCAP, ``msg_adapters.bag.BagWriter``; log time = the
header stamp).

Timing (cycle period P = 1 / ``rate_hz`` of the node, 0.5 s; boundaries are the multiples of P
in bag log time, integer nanoseconds):

* default, as fast as possible and deterministic: messages are taken in file order; before a
  message with log time t, every cycle boundary b < t not yet run is run -- ``/clock`` is set to
  b (the session spins until the node clock reads exactly b) and the node's cycle method runs.
  Then ``/clock`` is set to t and the message is handed to the node's subscription callback.
  So a cycle at b sees exactly the messages with log time <= b.  After the last message, the
  boundaries up to the last log time are run.  The node's timer is not started.  Two runs give
  the same predictions.
* ``--realtime``: the node's timer runs on the simulated clock, which a driver publishes on
  ``/clock`` following the wall clock from the first log time; the messages are published over
  DDS at their log times.  Outputs depend on thread scheduling (not deterministic).

Map: ``--map`` if given, else the map recorded with the bag (the info's ``map_file``,
``<bag stem>.map.json.gz`` or ``<bag>.map.json.gz`` next to it, as ``tgn simulate`` writes),
else the shipped demo map.  The ego vehicle (``ego_id``) comes from
the scenario info (``/scenario/info`` or ``<bag>.info.json``) when present.

A truncated or corrupt input bag: everything before the damage is replayed, the output bag is
closed properly (readable), the error is printed and the exit status is 1.

``--metrics`` (needs ground truth in the bag): first pass over the bag collects every object track
(the same decoders as the node) and the true light states (``/ground_truth/traffic_lights``);
then per cycle, for the predicted actors:

* ADE / FDE over the horizon (6 s) for actors whose true future exists at every step
  (``tgn_ros.metrics.ade_fde``; true positions by ``tgn_ros.dataset.interpolate_track``, the
  rule of the training labels);
* collision rate of the predicted trajectories, same actors (``tgn_ros.metrics.collision_rate``,
  sizes from the observation, scenes = cycles);
* interaction accuracy of actor -> actor edges against ``tgn_ros.autolabel.label_interactions``
  on the true current + future positions (unlabelled edges skipped);
* hidden-light state accuracy: lights that were UNKNOWN in the input, predicted state vs the true
  state at the cycle stamp.

It prints a table and writes ``metrics.json`` and ``metrics.md`` to ``--metrics-out`` (default:
the output bag's folder).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

TOPIC_OBJECTS = "/tgn_node/input/objects"
TOPIC_LIGHTS = "/tgn_node/input/traffic_lights"
TOPIC_TRUE_LIGHTS = "/ground_truth/traffic_lights"
TOPIC_INFO = "/scenario/info"
# recorded input type -> the node parameter that makes the node subscribe with it
INPUT_TYPE_PARAMS = {
    (TOPIC_OBJECTS, "nav_msgs/msg/Odometry"): ("objects_type", "odometry"),
    (TOPIC_OBJECTS, "autoware_perception_msgs/msg/TrackedObjects"): ("objects_type", "autoware"),
    (TOPIC_LIGHTS, "autoware_perception_msgs/msg/TrafficLightGroupArray"): ("lights_type", "autoware"),
}
NS = 1_000_000_000


class ReplayError(RuntimeError):
    """Replay cannot run (bad arguments / files); the message names the cause."""


# ----------------------------------------------------------------------------- inputs
def map_candidates(bag: str, info: Optional[Dict[str, object]] = None) -> List[str]:
    """Side map files of a bag: the info's ``map_file``, ``<stem>.map.json.gz``, ``<bag>.map.json.gz``."""
    from msg_adapters.scenario import map_path_for

    stem = bag[:-5] if bag.endswith(".mcap") else bag
    out = [map_path_for(bag, info), stem + ".map.json.gz", bag + ".map.json.gz"]
    return list(dict.fromkeys(out))


def resolve_map(bag: str, explicit: Optional[str], info: Optional[Dict[str, object]] = None) -> str:
    """``--map`` if given, else the bag's side map, else "" (= the node's shipped map)."""
    if explicit:
        return explicit
    for c in map_candidates(bag, info):
        if os.path.isfile(c):
            return c
    return ""


def read_info(bag: str) -> Dict[str, object]:
    """Scenario info: ``<bag>.info.json`` next to the bag, else ``/scenario/info`` in it, else {}."""
    from msg_adapters.bag import BagReader, BagReadError
    from msg_adapters.scenario import decode_scenario_info

    side = bag + ".info.json"
    if os.path.isfile(side):
        try:
            with open(side, encoding="utf-8") as f:
                doc = json.load(f)
            return doc if isinstance(doc, dict) else {}
        except (OSError, ValueError):
            return {}
    try:
        for _, msg, _ in BagReader(bag).messages(topics=[TOPIC_INFO]):
            return decode_scenario_info(msg)
    except (BagReadError, ValueError, AttributeError):
        pass
    return {}


@dataclass
class Track:
    stamps: List[float] = field(default_factory=list)
    xy: List[Tuple[float, float]] = field(default_factory=list)
    yaw: List[float] = field(default_factory=list)
    size: List[Tuple[float, float]] = field(default_factory=list)


@dataclass
class GroundTruth:
    """Object tracks and true light states of one bag (``--metrics``).

    ``tracks``: id -> stamps (K,), xy (K, 2), yaw (K,), sizes (K, 2) (time-sorted);
    ``lights``: time-sorted (stamp, {light id: LightState}); ``error``: read error or "".
    """

    tracks: Dict[str, Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
    lights: List[Tuple[float, Dict[int, int]]]
    error: str = ""

    def positions_at(self, track_id: str, query: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(T, 2) positions and (T,) valid at ``query`` seconds: ``tgn_ros.dataset.interpolate_track``,
        the rule the training labels use (valid inside the track's span with an observation within
        ``LABEL_TOLERANCE``)."""
        from tgn_ros.dataset import interpolate_track

        q = np.asarray(query, float)
        tr = self.tracks.get(track_id)
        if tr is None or len(tr[0]) == 0:
            return np.zeros((len(q), 2)), np.zeros(len(q), bool)
        pos, _, valid = interpolate_track(tr[0], tr[1], q)
        return pos, valid

    def state_at(self, track_id: str, t: float) -> Optional[Tuple[float, float, float]]:
        """(yaw, length, width) of the latest observation at or before ``t`` (None if none)."""
        tr = self.tracks.get(track_id)
        if tr is None:
            return None
        i = int(np.searchsorted(tr[0], t + 1e-9, side="right")) - 1
        if i < 0:
            return None
        return float(tr[2][i]), float(tr[3][i, 0]), float(tr[3][i, 1])

    def light_states_at(self, t: float) -> Dict[int, int]:
        stamps = [s for s, _ in self.lights]
        i = int(np.searchsorted(stamps, t + 1e-9, side="right")) - 1
        return dict(self.lights[i][1]) if i >= 0 else {}


def collect_ground_truth(bag: str, fixed_frame: str, light_ids, objects_topic: str = TOPIC_OBJECTS,
                         true_lights_topic: str = TOPIC_TRUE_LIGHTS) -> GroundTruth:
    """First pass over the bag (same decoders as the node); stops at damage (``error`` set)."""
    from msg_adapters.autoware import decode_tracked_objects
    from msg_adapters.bag import BagReader, BagReadError
    from msg_adapters.lights import decode_marker_lights
    from msg_adapters.objects import decode_marker_objects, decode_odometry
    from msg_adapters.node_types import Odometry, TrackedObjects
    from tgn_ros.types import LightState, ObjectObservation

    tracks: Dict[str, Track] = {}
    lights: List[Tuple[float, Dict[int, int]]] = []
    error = ""
    try:
        for topic, msg, log_ns in BagReader(bag).messages(topics=[objects_topic, true_lights_topic]):
            t = log_ns / NS
            if topic == objects_topic:
                if isinstance(msg, TrackedObjects):
                    res = decode_tracked_objects(msg, fixed_frame, default_stamp=t)
                elif isinstance(msg, Odometry):
                    res = decode_odometry(msg, fixed_frame, default_stamp=t)
                else:
                    res = decode_marker_objects(msg, fixed_frame, default_stamp=t)
                for o in res.items:
                    if not isinstance(o, ObjectObservation):
                        continue
                    if not all(math.isfinite(v) for v in (o.stamp, o.x, o.y, o.yaw)):
                        continue
                    tr = tracks.setdefault(o.track_id, Track())
                    tr.stamps.append(o.stamp)
                    tr.xy.append((o.x, o.y))
                    tr.yaw.append(o.yaw)
                    tr.size.append((o.length, o.width))
            else:
                res = decode_marker_lights(msg, set(light_ids), default_stamp=t)
                lights.append((t, {l.light_id: int(l.state) for l in res.lights if l.state != LightState.UNKNOWN}))
    except BagReadError as exc:
        error = str(exc)
    out = {}
    for tid, tr in tracks.items():
        st = np.asarray(tr.stamps, float)
        order = np.argsort(st, kind="stable")
        st = st[order]
        keep = np.concatenate([[True], np.diff(st) > 0]) if len(st) else np.zeros(0, bool)
        idx = order[keep]
        out[tid] = (st[keep], np.asarray(tr.xy, float)[idx], np.asarray(tr.yaw, float)[idx],
                    np.asarray(tr.size, float)[idx])
    lights.sort(key=lambda x: x[0])
    return GroundTruth(out, lights, error)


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


def _output_types() -> Dict[str, str]:
    return {"~/output/trajectories": "trajectory_msgs/msg/MultiDOFJointTrajectory",
            "~/output/interactions": "diagnostic_msgs/msg/DiagnosticArray",
            "~/output/traffic_lights": "diagnostic_msgs/msg/DiagnosticArray",
            "~/output/markers": "visualization_msgs/msg/MarkerArray",
            "~/output/objects": "autoware_perception_msgs/msg/PredictedObjects",
            "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}


def replay(bag: str, out: str, params: Dict[str, object], realtime: bool = False,
           keep_predictions: bool = False, progress: bool = True, speed: float = 1.0) -> ReplayResult:
    """Replay ``bag`` through a ``TgnNode`` into ``out`` (see module doc); never leaves ``out`` open.

    Raises ``StartupError`` (from the node) for a bad model / map; a damaged input bag ends the
    replay early with ``ReplayResult.error`` set.
    """
    import threading

    from tqdm import tqdm

    from msg_adapters.bag import BagReader, BagReadError, BagWriter
    from msg_adapters.outputs import LEVEL_ERROR, LEVEL_WARN
    from tgn_ros.node import SimTimeSession

    result = ReplayResult()
    reader = BagReader(bag)
    topics = reader.topics()
    for (topic, type_str), (name, value) in INPUT_TYPE_PARAMS.items():
        if name not in params and topics.get(topic) == type_str:
            params = dict(params, **{name: value})
    session = SimTimeSession(params, timer=realtime)
    lock = threading.Lock()
    node = session.node
    period_ns = int(round(NS / float(node.params["rate_hz"])))
    writer = None
    try:
        writer = BagWriter(out)
        names = {"~/output/trajectories": node.pub_trajectories.topic_name,
                 "~/output/interactions": node.pub_interactions.topic_name,
                 "~/output/traffic_lights": node.pub_lights.topic_name,
                 "~/output/markers": node.pub_markers.topic_name,
                 "~/output/objects": node.pub_objects.topic_name,
                 "/diagnostics": node.pub_diagnostics.topic_name}
        for key, type_str in _output_types().items():
            writer.add_topic(names[key], type_str)
        wanted = set(session.input_topics)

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

        node.cycle_listeners.append(record)
        bar = tqdm(desc="replay", unit="msg", disable=not progress, total=None)
        last_ns = None
        next_cycle = None
        try:
            if realtime:
                session.spin_in_background()
                wall0 = sim0 = None
            for topic, msg, log_ns in reader.messages(topics=sorted(wanted)):
                if next_cycle is None:
                    next_cycle = -(-log_ns // period_ns) * period_ns  # first boundary >= first message
                if realtime:
                    if wall0 is None:
                        wall0, sim0 = time.monotonic(), log_ns
                    _pace(session, wall0, sim0, log_ns, speed)
                    session.publish_input(topic, msg)
                else:
                    while next_cycle < log_ns:
                        session.set_clock(next_cycle)
                        session.cycle()
                        next_cycle += period_ns
                    if log_ns >= session.now_ns():
                        session.set_clock(log_ns)
                    session.feed(topic, msg)
                last_ns = log_ns if last_ns is None else max(last_ns, log_ns)
                result.messages_in += 1
                bar.update(1)
        except BagReadError as exc:
            result.error = str(exc)
        finally:
            bar.close()
        if last_ns is not None and next_cycle is not None:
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
            if writer is not None:
                with lock:
                    writer.close()  # also after Ctrl-C: the output is a complete, readable bag
    return result


def replay_command(prog: str, bag: str, out: str, params: Dict[str, object],
                   **kwargs) -> Tuple[Optional[ReplayResult], int]:
    """``replay`` for a command line (``tgn replay``, ``tgn demo``): a bad model / map or an
    unreadable bag is printed as ``<prog>: error: ...`` and gives ``(None, exit code)`` (2, 1;
    130 on Ctrl-C, with what was replayed so far kept in ``out``); otherwise the one-line summary
    is printed and ``(result, 0)`` returned."""
    from msg_adapters.bag import BagReadError
    from tgn_ros.allocator import keep_freed_memory
    from tgn_ros.node import StartupError

    keep_freed_memory()  # as tgn_node's main() does
    t0 = time.perf_counter()
    try:
        res = replay(bag, out, params, **kwargs)
    except StartupError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return None, 2
    except BagReadError as exc:
        print(f"{prog}: error: input bag unreadable: {exc}", file=sys.stderr)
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


# ----------------------------------------------------------------------------- metrics
def compute_metrics(predictions: list, gt: GroundTruth, dt: float) -> Dict[str, object]:
    """Metrics over the replayed cycles (see module doc); JSON-ready except for NaN."""
    from tgn_ros.autolabel import label_interactions
    from tgn_ros.metrics import ade_fde, classification_report, collision_rate
    from tgn_ros.types import INTERACTION_NAMES, LIGHT_CLASS_NAMES, LightState

    pred_all, gt_all, mask_all, sizes_all, yaw_all, scene_all = [], [], [], [], [], []
    y_edge_true, y_edge_pred = [], []
    y_light_true, y_light_pred = [], []
    for c, p in enumerate(predictions):
        a = len(p.actor_ids)
        if a:
            horizon = p.positions.shape[1]
            times = p.stamp + dt * np.arange(1, horizon + 1)
            fut = np.zeros((a, horizon, 2))
            fmask = np.zeros((a, horizon), bool)
            cur = np.zeros((a, 2))
            cur_ok = np.zeros(a, bool)
            sizes = np.tile([4.5, 1.8], (a, 1))
            yaw0 = np.zeros(a)
            for i, tid in enumerate(p.actor_ids):
                fut[i], fmask[i] = gt.positions_at(tid, times)
                cpos, cvalid = gt.positions_at(tid, np.array([p.stamp]))
                cur[i], cur_ok[i] = cpos[0], cvalid[0]
                st = gt.state_at(tid, p.stamp)
                if st is not None:
                    yaw0[i], sizes[i, 0], sizes[i, 1] = st
            pred_all.append(p.positions)
            gt_all.append(fut)
            mask_all.append(fmask)
            sizes_all.append(sizes)
            yaw_all.append(yaw0)
            scene_all.append(np.full(a, c))
            # interactions: actor -> actor edges against the autolabeler on the true paths
            index = {tid: i for i, tid in enumerate(p.actor_ids)}
            pairs = [(index[s], index[d], e) for e, (s, d) in enumerate(zip(p.edge_src, p.edge_dst))
                     if s in index and d in index]
            if pairs:
                paths = np.concatenate([cur[:, None], fut], axis=1)
                pmask = np.concatenate([cur_ok[:, None], fmask], axis=1)
                edges = np.array([[i for i, _, _ in pairs], [j for _, j, _ in pairs]], np.int64)
                labels = label_interactions(paths, pmask, sizes, edges, dt=dt)
                pl = p.edge_labels
                for (_, _, e), lab in zip(pairs, labels):
                    if lab >= 0:
                        y_edge_true.append(int(lab))
                        y_edge_pred.append(int(pl[e]))
        truth = gt.light_states_at(p.stamp)
        for lid, probs, inferred in zip(p.light_ids, p.light_probs, p.light_inferred):
            true_state = truth.get(int(lid))
            if inferred and true_state is not None and true_state != int(LightState.UNKNOWN):
                y_light_true.append(int(true_state))
                y_light_pred.append(int(np.argmax(probs)))
    if pred_all:
        pred_cat, gt_cat, mask_cat = (np.concatenate(x) for x in (pred_all, gt_all, mask_all))
        ade, fde, count = ade_fde(pred_cat, gt_cat, mask_cat)
        full = mask_cat.all(axis=1)
        cr = collision_rate(pred_cat, np.concatenate(sizes_all), np.concatenate(scene_all),
                            yaw0=np.concatenate(yaw_all), valid=full) if full.any() else float("nan")
        actor_samples = int(len(pred_cat))
    else:
        ade = fde = cr = float("nan")
        count = actor_samples = 0
    return {
        "cycles": len(predictions),
        "actor_samples": actor_samples,
        "actors_with_full_future": int(count),
        "horizon_s": float(dt * (predictions[0].positions.shape[1] if predictions and len(predictions[0].positions.shape) == 3 else 12)),
        "ade": ade,
        "fde": fde,
        "collision_rate": cr,
        "interactions": classification_report(y_edge_true, y_edge_pred, INTERACTION_NAMES),
        "hidden_lights": classification_report(y_light_true, y_light_pred, LIGHT_CLASS_NAMES),
    }


def _f(x, digits: int = 3) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def metrics_table(m: Dict[str, object]) -> List[Tuple[str, str]]:
    inter, lights = m["interactions"], m["hidden_lights"]
    rows = [
        ("cycles", str(m["cycles"])),
        ("actor samples (with full 6 s future)", f"{m['actor_samples']} ({m['actors_with_full_future']})"),
        (f"ADE @ {m['horizon_s']:g} s (m)", _f(m["ade"])),
        (f"FDE @ {m['horizon_s']:g} s (m)", _f(m["fde"])),
        ("collision rate (%)", _f(100 * m["collision_rate"] if math.isfinite(m["collision_rate"]) else float("nan"), 2)),
        (f"interaction accuracy ({inter['count']} edges)", _f(inter["accuracy"])),
        ("interaction macro F1", _f(inter["macro_f1"])),
        (f"hidden-light accuracy ({lights['count']} lights)", _f(lights["accuracy"])),
    ]
    for name, r in inter["per_class"].items():
        rows.append((f"  {name} P / R / F1 (n={r['support']})",
                     f"{_f(r['precision'])} / {_f(r['recall'])} / {_f(r['f1'])}"))
    return rows


def write_metrics(m: Dict[str, object], out_dir: str) -> Tuple[str, str]:
    from tgn_ros.metrics import finite_or_none

    os.makedirs(out_dir, exist_ok=True)
    jpath, mpath = os.path.join(out_dir, "metrics.json"), os.path.join(out_dir, "metrics.md")
    with open(jpath + ".tmp", "w", encoding="utf-8") as f:
        json.dump(finite_or_none(m), f, indent=1, sort_keys=True)
    os.replace(jpath + ".tmp", jpath)
    lines = ["# Replay metrics", "", f"bag: `{m.get('bag', '')}`, model: `{m.get('model', '')}`, map: `{m.get('map', '')}`", "",
             "| metric | value |", "|---|---|"]
    lines += [f"| {k.strip()} | {v} |" for k, v in metrics_table(m)]
    inter = m["interactions"]
    lines += ["", "Interaction confusion (rows = autolabel, columns = predicted): " + ", ".join(inter["names"]), ""]
    lines += ["| | " + " | ".join(inter["names"]) + " |", "|---" * (len(inter["names"]) + 1) + "|"]
    for name, row in zip(inter["names"], inter["confusion"]):
        lines.append(f"| {name} | " + " | ".join(str(v) for v in row) + " |")
    if m.get("input_error"):
        lines += ["", f"**Input bag damaged**: {m['input_error']} (metrics cover the part before the damage)"]
    with open(mpath + ".tmp", "w", encoding="utf-8") as f:
        f.write("\n".join(lines) + "\n")
    os.replace(mpath + ".tmp", mpath)
    return jpath, mpath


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
    ap.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                    help="extra node parameter (YAML value), e.g. --param rate_hz=2.0 (repeatable)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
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
        import yaml

        for item in args.param:
            if "=" not in item:
                raise ValueError(f"--param expects NAME=VALUE, got {item!r}")
            k, v = item.split("=", 1)
            params[k] = yaml.safe_load(v)
    except (ValueError, yaml.YAMLError) as exc:
        print(f"tgn replay: error: {exc}", file=sys.stderr)
        return 2
    info = read_info(bag)
    map_path = resolve_map(bag, args.map, info)
    params.setdefault("model_path", args.model)
    params.setdefault("map_path", map_path)
    if info.get("ego_track_id") is not None and "ego_id" not in params:
        params["ego_id"] = str(info["ego_track_id"])
    print(f"replay {bag} -> {args.out}: map {map_path or '(shipped)'}, model {args.model or '(shipped)'}"
          f"{', realtime' if args.realtime else ''}", file=sys.stderr)
    res, rc = replay_command("tgn replay", bag, args.out, params, realtime=args.realtime,
                             keep_predictions=args.metrics, progress=not args.no_progress, speed=args.speed)
    if res is None:
        return rc
    drops = {k: v for k, v in res.counters.items() if v and not k.endswith(".messages") and k not in ("cycles",)}
    if drops:
        print("replay: counters: " + ", ".join(f"{k}={v}" for k, v in drops.items()), file=sys.stderr)
    if args.metrics:
        from tgn_ros.map_format import load_map
        from tgn_ros.paths import DEFAULT_MAP, package_data_path

        used_map = load_map(params["map_path"] or package_data_path(DEFAULT_MAP))
        fixed_frame = str(params.get("fixed_frame", "map"))
        gt = collect_ground_truth(bag, fixed_frame, used_map.light_ids())
        dt = res.predictions[0].dt if res.predictions else 0.5
        m = compute_metrics(res.predictions, gt, dt)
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
