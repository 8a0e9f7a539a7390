"""``python -m tgn_ros.bench.ros.bad_input_probe``: feeds a running ``tgn_node`` valid traffic with
blocks of bad objects messages over DDS and records its outputs (the probe process of ``tgn
bench-input-limit``).

    python -m tgn_ros.bench.ros.bad_input_probe --map MAP --out RESULT.json [--vehicles 64]
        [--phases crowd,non_finite,...] [--crowd 10000] [--every 2] [--block 8] [--rounds 1]
        [--warmup 6] [--input-hz 10] [--seed 0] [--node-name tgn_node] [--node-timeout 120]

Its own process and rclpy context, in the ROS domain of the environment (``ROS_DOMAIN_ID``);
the node runs on the system clock, which this probe's stamps follow.

Inputs: the frames of ``tgn_ros.bench.bad_input_schedule`` (module docstring there), computed before
the node is waited for, on ``/<node>/input/objects`` and ``/<node>/input/traffic_lights`` with
the publishers of ``LatencyProbe`` (RELIABLE, KEEP_LAST 10).  Once the node is up, the run's
start T0 is chosen and the oversized messages are serialized (the same content each time, each
at its own frame's stamp); frame k goes out at T0 + k / input_hz with every header at that
stamp, and frame k + 1 is serialized right after frame k is published.

Outputs: ``LatencyProbe``'s records (trajectories with their DDS reception times,
``/diagnostics`` with the node's counters), and the CDR bytes of ``~/output/trajectories``,
``~/output/interactions`` and ``~/output/traffic_lights``; after the run, per cycle, the actor
ids of its trajectories and whether those three outputs hold only finite numbers.

``--out`` gets JSON: ``t0_ns``, ``end_ns`` (the last frame's stamp), ``period_ns``, ``frames``
(per frame: ``[stamp_ns, publish_ns, kind, bad messages sent, valid track ids]``; kind null in
the warm-up), ``outputs`` (per trajectories message: ``stamp_ns``, ``received_ns``, ``ids``,
``finite``), ``diagnostics`` (``LatencyProbe``'s).  Exit code 0, 1 when the node did not
appear in time, 2 for bad arguments.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Dict, List, Optional, Sequence

from msg_adapters.cdr_reader import header_stamp_ns
from msg_adapters.node_types import DiagnosticArray
from msg_adapters.output_readers import diagnostic_numbers_finite, trajectory_ids_finite
from msg_adapters.stamps import seconds_to_ns

from ...ros.prediction_node import NODE_NAME
from ...scene.map_format import load_map
from ..bad_input_schedule import NS, PHASES, crowd_message, frame_messages, plan_frames
from .latency_probe import LatencyProbe, add_node_arguments, sleep_until, write_result

START_DELAY_S = 0.5   # from "node found and oversized messages serialized" to the first frame
RAW_OUTPUTS = ("trajectories", "interactions", "traffic_lights")


class BadInputProbe(LatencyProbe):
    """``LatencyProbe`` that also keeps the CDR bytes of the outputs it checks afterwards."""

    def __init__(self, node_name: str):
        super().__init__(node_name)
        self.raw: Dict[str, Dict[int, bytes]] = {name: {} for name in RAW_OUTPUTS}
        base = f"/{node_name}/output"
        for name in RAW_OUTPUTS[1:]:
            self.node.create_subscription(DiagnosticArray, f"{base}/{name}",
                                          lambda data, info, name=name: self._keep(name, data), self.out_qos, raw=True)

    def _keep(self, name: str, data: bytes) -> None:
        with self._lock:
            self.raw[name][header_stamp_ns(data)] = bytes(data)

    def _on_trajectories(self, data: bytes, info) -> None:
        super()._on_trajectories(data, info)
        self._keep("trajectories", data)

    def checked_outputs(self) -> List[Dict[str, object]]:
        """Per trajectories message: stamp, reception time, actor ids, every output of its cycle finite."""
        out = []
        for stamp in sorted(self.outputs):
            rec = self.outputs[stamp]
            ids, finite = trajectory_ids_finite(self.raw["trajectories"][stamp])
            for name in RAW_OUTPUTS[1:]:
                data = self.raw[name].get(stamp)
                finite = finite and (data is None or diagnostic_numbers_finite(data))
            out.append({"stamp_ns": stamp, "received_ns": rec["received_ns"], "ids": ids, "finite": bool(finite)})
        return out


def run(map_path: str, vehicles: int, phases: Sequence[str], crowd: int, every: float, block: float, rounds: int,
        warmup: float, input_hz: float, seed: int, node_name: str = NODE_NAME,
        node_timeout: float = 120.0) -> Optional[Dict[str, object]]:
    """Feed the node and record its outputs (module docstring); None when the node did not appear."""
    m = load_map(map_path)
    xmin, ymin, _, _ = m.bounds()
    positions = {int(e.id): (float(e.position[0]), float(e.position[1])) for e in m.elements}
    plan = plan_frames(m, vehicles, phases, rounds, block, warmup, input_hz, every, seed)
    probe = BadInputProbe(node_name)
    try:
        if not probe.wait_for_node(node_timeout):
            return None
        # T0 after the oversized messages are serialized: a lead of what one took, per message
        crowded = [k for k, f in enumerate(plan) if f.crowd]
        t_first = time.monotonic()
        crowd_message(crowd, 0.0, xmin, ymin)
        lead_ns = int((START_DELAY_S + 1.5 * (time.monotonic() - t_first) * len(crowded)) * NS)
        t0 = time.time_ns() + lead_ns
        stamps = [t0 + f.rel_ns for f in plan]
        crowd_bytes = {k: crowd_message(crowd, stamps[k] / NS, xmin, ymin) for k in crowded}
        frames: List[list] = []
        next_msgs = frame_messages(plan[0], stamps[0], (xmin, ymin), positions, crowd_bytes.get(0))
        for k, f in enumerate(plan):
            sleep_until(stamps[k])
            published = time.time_ns()
            for key, data in next_msgs:
                (probe.objects_pub if key == "objects" else probe.lights_pub).publish(data)
            frames.append([seconds_to_ns(stamps[k] / NS), published, f.kind, len(next_msgs) - 2, f.track_ids])
            if k + 1 < len(plan):
                next_msgs = frame_messages(plan[k + 1], stamps[k + 1], (xmin, ymin), positions,
                                           crowd_bytes.get(k + 1))
        end = stamps[-1]
        probe.wait_for_outputs(end)
    finally:
        probe.close()
    return {"t0_ns": t0, "end_ns": end, "period_ns": int(round(NS / input_hz)), "vehicles": vehicles,
            "frames": frames, "outputs": probe.checked_outputs(),
            "diagnostics": sorted(probe.diagnostics, key=lambda d: d["stamp_ns"])}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m tgn_ros.bench.ros.bad_input_probe", description=__doc__.split("\n\n")[0])
    p.add_argument("--map", required=True, help="map file the node runs on (GridTraffic drives on it)")
    p.add_argument("--vehicles", type=int, default=64)
    p.add_argument("--phases", default=",".join(PHASES), help=f"bad-input phases (default {','.join(PHASES)})")
    p.add_argument("--crowd", type=int, default=10000, help="markers in each oversized message")
    p.add_argument("--every", type=float, default=2.0, help="seconds between oversized messages in crowd blocks")
    p.add_argument("--block", type=float, default=8.0, help="seconds per block")
    p.add_argument("--rounds", type=int, default=1, help="times through the phases")
    p.add_argument("--warmup", type=float, default=6.0, help="seconds before the first block")
    p.add_argument("--input-hz", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=0)
    add_node_arguments(p)
    return p


def main(argv: Optional[List[str]] = None) -> int:
    args = _parser().parse_args(argv)
    phases = [p for p in args.phases.split(",") if p]
    if args.vehicles < 1 or args.crowd < 1 or args.every <= 0 or args.block <= 0 or args.rounds < 1 \
            or args.warmup < 0 or args.input_hz <= 0 or not math.isfinite(args.block):
        print("bad_input_probe: error: sizes, periods and --rounds must be positive", file=sys.stderr)
        return 2
    try:
        res = run(args.map, args.vehicles, phases, args.crowd, args.every, args.block, args.rounds, args.warmup,
                  args.input_hz, args.seed, args.node_name, args.node_timeout)
    except ValueError as exc:  # unknown phases
        print(f"bad_input_probe: error: {exc}", file=sys.stderr)
        return 2
    return write_result("bad_input_probe", res, args)


if __name__ == "__main__":
    sys.exit(main())
