"""Node outputs straight to serialized CDR bytes (for ``Publisher.publish(bytes)``), built with numpy.

Contract: for every ``Predictions`` the object encoders of ``msg_adapters.outputs`` accept,

    deserialize_message(serialize_X(pred, ...), T) == roundtrip(encode_X(pred, ...))

where ``roundtrip(m) = deserialize_message(serialize_message(m), type(m))`` is what a subscriber
receives (the two differ only in float32 fields such as ``ColorRGBA``, which the object holds as
a Python float and CDR rounds to float32).  The object encoders stay the reference; these are the
fast path of the node.  ``test/test_cdr.py`` checks the contract and the byte layout.

* ``serialize_trajectories(pred, min_heading_speed=0.5, initial_yaw=None)`` ->
  ``trajectory_msgs/MultiDOFJointTrajectory``
* ``serialize_interactions(pred)`` / ``serialize_light_states(pred)`` -> ``diagnostic_msgs/DiagnosticArray``
* ``serialize_markers(pred, ns_prefix="tgn", element_positions=None, actor_positions=None)`` ->
  ``visualization_msgs/MarkerArray`` (Jazzy's Marker, incl. texture / uv_coordinates / mesh_file)

The XCDR1 wire format and the writer, string / header blobs and Marker layout these are built
with: ``msg_adapters.cdr_writer``.
"""
from __future__ import annotations

import functools
import math
import struct
from typing import Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from tgn_ros.geometry import motion_headings
from tgn_ros.interactions.label_display import CONFIDENCE_KEY, arrow_alpha, published_confidences
from tgn_ros.predictions import Predictions
from tgn_ros.types import INTERACTION_NAMES, LIGHT_CLASS_NAMES, Interaction, LightState

from .cdr_writer import PAD, TIME, U32, CdrWriter, append_marker, header_blob, string_blob
from .lights import LIGHT_COLOURS
from .outputs import (ELEMENT_PREFIX, HARDWARE_ID, LEVEL_OK, MARKER_EDGE_COLOURS, MARKER_OTHER_PATHS,
                      MARKER_PATH_COLOURS, MARKER_PATH_NAMESPACES, other_paths, trajectory_arrays)
from .stamps import split_seconds

__all__ = ["format_probs", "serialize_interactions", "serialize_light_states", "serialize_markers",
           "serialize_trajectories"]

# Marker constants (visualization_msgs/Marker)
_ARROW, _LINE_STRIP, _TEXT_VIEW_FACING = 0, 4, 9
_ADD, _DELETEALL = 0, 3


def _write_header(w: CdrWriter, pred: Predictions) -> None:
    w.time(pred.stamp)
    w.string(str(pred.frame_id))


# ------------------------------------------------------------------------------ trajectories

def serialize_trajectories(pred: Predictions, min_heading_speed: float = 0.5,
                           initial_yaw: Optional[Sequence[float]] = None) -> bytes:
    """Predictions -> serialized ``MultiDOFJointTrajectory`` (content of ``encode_trajectories``).

    One ``(A, 7)`` float64 block per point for the transforms (x, y, 0, qx=0, qy=0, qz, qw) and one
    ``(A, 6)`` block for the twists (vx, vy, 0, 0, 0, 0); quaternions from ``math.sin``/``math.cos``
    of half the heading, exactly as ``stamps.yaw_to_quaternion``.
    """
    pos, vel, A, T = trajectory_arrays(pred)
    w = CdrWriter()
    _write_header(w, pred)
    w.strings([str(i) for i in pred.actor_ids])
    if A == 0:
        w.u32(0)
        return w.getvalue()
    yaw = motion_headings(vel, min_heading_speed, initial_yaw)  # (A, T)
    half = (0.5 * yaw).T.ravel().tolist()  # (T * A) step-major
    tf = np.zeros((T, A, 7))
    tf[:, :, 0:2] = pos.transpose(1, 0, 2)
    tf[:, :, 5] = np.fromiter(map(math.sin, half), np.float64, T * A).reshape(T, A)
    tf[:, :, 6] = np.fromiter(map(math.cos, half), np.float64, T * A).reshape(T, A)
    tw = np.zeros((T, A, 6))
    tw[:, :, 0:2] = vel.transpose(1, 0, 2)
    tf_b, tw_b = tf.tobytes(), tw.tobytes()
    n_tf, n_tw = A * 56, A * 48
    count = U32.pack(A)
    w.u32(T)
    for k in range(T):
        w.u32(A)  # transforms
        w.align(8)
        w.raw(tf_b[k * n_tf:(k + 1) * n_tf])
        w.raw(count)  # velocities (offset is 8-aligned after the doubles)
        w.align(8)
        w.raw(tw_b[k * n_tw:(k + 1) * n_tw])
        w.raw(b"\x00\x00\x00\x00")  # accelerations: empty
        w.raw(TIME.pack(*split_seconds((k + 1) * pred.dt)))  # time_from_start
    return w.getvalue()


# ------------------------------------------------------------------------------ diagnostics

def _prob_digits(p: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Flat float64 ``(N,)`` -> ``(N, 6)`` ASCII of ``f"{v:.4f}"`` and an ``(N,)`` mask of the rows
    that are valid (the others hold "0.0000"): the usual 0 <= v < 9.99995 away from rounding ties (within 1e-6 of a tie,
    negatives incl. -0.0 and non-finite values are left to Python's formatting)."""
    p = np.asarray(p, dtype=np.float64).reshape(-1)
    with np.errstate(all="ignore"):
        q = p * 10000.0  # within 1e-11 of the exact product: rint is exact unless q is near a tie
        ok = np.isfinite(p) & ~np.signbit(p) & (q < 99999.0)
        q = np.where(ok, q, 0.0)
        ok &= np.abs(q - np.floor(q) - 0.5) > 1e-6
        n = np.rint(q).astype(np.int64)
    digits = np.empty((p.size, 6), np.uint8)
    digits[:, 0] = 48 + n // 10000
    digits[:, 1] = 46  # "."
    for col, div in ((2, 1000), (3, 100), (4, 10), (5, 1)):
        digits[:, col] = 48 + (n // div) % 10
    return digits, ok


def format_probs(p: np.ndarray) -> List[str]:
    """Flat float64 -> ``[f"{v:.4f}", ...]`` (vectorised; the same strings as Python's format)."""
    p = np.asarray(p, dtype=np.float64).reshape(-1)
    digits, ok = _prob_digits(p)
    flat = digits.tobytes().decode("ascii")
    out = [flat[6 * i:6 * i + 6] for i in range(p.size)]
    for i in np.nonzero(~ok)[0].tolist():
        out[i] = f"{float(p[i]):.4f}"
    return out


def _keyvalues_blob(keys: Sequence[bytes], values: Sequence[str]) -> bytes:
    """``hardware_id`` + ``values`` of a DiagnosticStatus from a 4-aligned offset (unpadded end)."""
    w = CdrWriter()
    w.string(HARDWARE_ID)
    w.u32(len(keys))
    for k, v in zip(keys, values):
        w.string(k)
        w.string(v)
    return bytes(w.buf[4:])


_INTERACTION_KEYS = tuple(n.encode() for n in INTERACTION_NAMES)
_PUBLISHED_KEYS = _INTERACTION_KEYS + (CONFIDENCE_KEY.encode(),)  # an edge published GOING / YIELDING
_INTERACTION_MSG = tuple(string_blob(n.encode()) for n in INTERACTION_NAMES)


def _tail_template(keys: Sequence[bytes]) -> Tuple[np.ndarray, List[int]]:
    """Tail bytes for values of 6 characters, and the offsets where each value's text starts."""
    tpl = np.frombuffer(_keyvalues_blob(keys, ["@@@@@@"] * len(keys)), np.uint8).copy()
    at = np.nonzero(tpl == ord("@"))[0]
    return tpl, [int(i) for i in at[::6]]


_INTERACTION_TAIL = _tail_template(_INTERACTION_KEYS)


@functools.lru_cache(maxsize=None)
def _published_tail(length: int) -> Tuple[np.ndarray, List[int], int]:
    """Tail bytes of an edge published GOING / YIELDING: the three probabilities of 6 characters
    and a confidence of ``length``; the offsets where each probability's text starts, and the
    offset of the confidence's."""
    tpl = np.frombuffer(_keyvalues_blob(_PUBLISHED_KEYS, ["@@@@@@"] * 3 + ["#" * length]), np.uint8).copy()
    at = np.nonzero(tpl == ord("@"))[0]
    return tpl, [int(i) for i in at[::6]], int(np.nonzero(tpl == ord("#"))[0][0])


def _fill_published_tails(tail_list: List[bytes], digits: np.ndarray, confidences: Mapping[int, str]) -> None:
    """Put the tails of the published edges ``confidences`` (edge -> confidence text) into
    ``tail_list``, their probabilities from ``digits`` (E, 3, 6) ASCII: one template per length
    of the confidence text, filled for all its edges at once."""
    by_length: Dict[int, List[int]] = {}
    for e, text in confidences.items():
        by_length.setdefault(len(text), []).append(e)
    for length, edges in by_length.items():
        tpl, at, conf_at = _published_tail(length)
        rows = np.broadcast_to(tpl, (len(edges), tpl.size)).copy()
        for j, start in enumerate(at):
            rows[:, start:start + 6] = digits[edges, j]
        text = "".join(confidences[e] for e in edges).encode("ascii")
        rows[:, conf_at:conf_at + length] = np.frombuffer(text, np.uint8).reshape(len(edges), length)
        b, n = rows.tobytes(), tpl.size
        for k, e in enumerate(edges):
            tail_list[e] = b[k * n:(k + 1) * n]


def serialize_interactions(pred: Predictions) -> bytes:
    """Predictions -> serialized ``DiagnosticArray`` (content of ``encode_interactions``): per edge
    level OK, name ``"src->dst"``, message = label, values = the three probabilities (``%.4f``)
    and, on an edge published GOING / YIELDING, its confidence (``label_display.published_confidences``).

    Raises ``ValueError`` when ``edge_src`` / ``edge_dst`` / ``edge_probs`` differ in length.
    """
    probs = np.asarray(pred.edge_probs, dtype=np.float64).reshape(-1, 3)
    E = len(pred.edge_src)
    if len(pred.edge_dst) != E or probs.shape[0] != E:
        raise ValueError(f"Predictions edge_src ({E}), edge_dst ({len(pred.edge_dst)}) and edge_probs "
                         f"({probs.shape[0]} rows) must have one entry per edge")
    labels = pred.edge_labels.tolist()
    w = CdrWriter()
    _write_header(w, pred)
    w.u32(E)
    if E == 0:
        return w.getvalue()
    flat = probs.reshape(-1)
    digits, ok = _prob_digits(flat)
    odd: Dict[int, str] = {}  # flat index -> text that is not 6 characters long
    for i in np.nonzero(~ok)[0].tolist():
        text = f"{float(flat[i]):.4f}"
        if len(text) == 6:
            digits[i] = np.frombuffer(text.encode("ascii"), np.uint8)
        else:
            odd[i] = text
    tpl, at = _INTERACTION_TAIL  # values of 6 characters: one (E, n) template with the digits filled in
    tails = np.broadcast_to(tpl, (E, tpl.size)).copy()
    d = digits.reshape(E, 3, 6)
    for j, start in enumerate(at):
        tails[:, start:start + 6] = d[:, j]
    tail_b, n = tails.tobytes(), tpl.size
    tail_list = [tail_b[e * n:(e + 1) * n] for e in range(E)]
    confidences = published_confidences(pred.edge_scores)
    odd_edges = {i // 3 for i in odd}
    _fill_published_tails(tail_list, d, {e: t for e, t in confidences.items() if e not in odd_edges})
    for e in sorted(odd_edges):  # a probability of another length: the general writer
        texts = [odd.get(3 * e + j) or digits[3 * e + j].tobytes().decode("ascii") for j in range(3)]
        if e in confidences:
            tail_list[e] = _keyvalues_blob(_PUBLISHED_KEYS, texts + [confidences[e]])
        else:
            tail_list[e] = _keyvalues_blob(_INTERACTION_KEYS, texts)
    buf = w.buf
    level = bytes([LEVEL_OK])
    u32, pads = U32.pack, PAD
    for src, dst, label, tail in zip(pred.edge_src, pred.edge_dst, labels, tail_list):
        buf += level
        pad = -(len(buf) - 4) % 4
        if pad:
            buf += pads[pad]
        name = f"{src}->{dst}".encode("utf-8")
        buf += u32(len(name) + 1)
        buf += name
        buf += pads[1 + (-(len(name) + 1)) % 4]
        buf += _INTERACTION_MSG[label]
        buf += tail
    return w.getvalue()


def serialize_light_states(pred: Predictions) -> bytes:
    """Predictions -> serialized ``DiagnosticArray`` (content of ``encode_light_states``)."""
    probs = np.asarray(pred.light_probs, dtype=np.float64).reshape(-1, 3)
    w = CdrWriter()
    _write_header(w, pred)
    rows = list(zip(pred.light_ids, probs, pred.light_input, pred.light_states, pred.light_inferred))
    w.u32(len(rows))
    keys = list(LIGHT_CLASS_NAMES) + ["input", "inferred"]
    for lid, p, inp, state, inferred in rows:
        w.octet(LEVEL_OK)
        w.string(f"light:{lid}")
        w.string(LightState(state).name)
        w.string(HARDWARE_ID)
        values = [f"{float(v):.4f}" for v in p] + [LightState(inp).name, "true" if inferred else "false"]
        w.u32(len(keys))
        for k, v in zip(keys, values):
            w.string(k)
            w.string(v)
    return w.getvalue()


# ------------------------------------------------------------------------------ RViz markers

_IDENTITY = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
_POINT = struct.Struct("<3d")


def serialize_markers(pred: Predictions, ns_prefix: str = "tgn",
                      element_positions: Optional[Mapping[int, Tuple[float, float]]] = None,
                      actor_positions: Optional[Mapping[str, Tuple[float, float]]] = None) -> bytes:
    """Predictions -> serialized ``MarkerArray`` (content of ``encode_markers``, see there):
    DELETEALL, a LINE_STRIP per actor path (namespace per source), an ARROW per GOING/YIELDING edge with known ends
    (alpha ``arrow_alpha`` of its label's confidence), a TEXT_VIEW_FACING per light with a map
    position.  Path points come from one ``(A, T, 3)`` array.
    """
    pos = np.asarray(pred.positions, dtype=np.float64)
    A = len(pred.actor_ids)
    if pos.ndim != 3 or pos.shape[0] != A or pos.shape[2] != 2:
        raise ValueError(f"Predictions positions {pos.shape} do not match {A} actor ids and (A, T, 2)")
    T = pos.shape[1]
    header = header_blob(pred.stamp, pred.frame_id)
    elements = {int(k): v for k, v in (element_positions or {}).items()}
    scored = pred.edge_scores
    labels = scored.labels
    E = len(pred.edge_src)
    if len(pred.edge_dst) != E or len(labels) != E:
        raise ValueError(f"Predictions edge_src ({E}), edge_dst ({len(pred.edge_dst)}) and edge_probs "
                         f"({len(labels)} rows) must have one entry per edge")
    arrows = np.nonzero(labels != Interaction.IGNORING)[0]
    alphas = arrow_alpha(scored.confidence)

    w = CdrWriter()
    buf = w.buf
    buf += b"\x00\x00\x00\x00"  # marker count, filled in at the end
    n_markers = 1
    append_marker(buf, header, string_blob(b""), 0, _ARROW, _DELETEALL, _IDENTITY, (0.0, 0.0, 0.0),
                   (0.0, 0.0, 0.0, 0.0), 0, b"", string_blob(b""))

    pts = np.empty((A, T, 3))
    pts[:, :, 0:2] = pos
    pts[:, :, 2] = 0.2
    pts_b = pts.tobytes()
    n_pt = T * 24
    ns_paths = {k: string_blob(f"{ns_prefix}/{v}".encode("utf-8")) for k, v in MARKER_PATH_NAMESPACES.items()}
    path_rgba = {k: (*v, 0.9) for k, v in MARKER_PATH_COLOURS.items()}
    node_xy: Dict[str, Tuple[float, float]] = {}
    for a, aid in enumerate(pred.actor_ids):
        current = bool(actor_positions) and aid in actor_positions
        if current:
            x, y = map(float, actor_positions[aid])
            node_xy[str(aid)] = (x, y)
            points = _POINT.pack(x, y, 0.2) + pts_b[a * n_pt:(a + 1) * n_pt]
        else:
            if T:
                node_xy[str(aid)] = (float(pos[a, 0, 0]), float(pos[a, 0, 1]))
            points = pts_b[a * n_pt:(a + 1) * n_pt]
        source = pred.source_of(a)
        append_marker(buf, header, ns_paths[source], a, _LINE_STRIP, _ADD, _IDENTITY, (0.3, 0.0, 0.0),
                       path_rgba[source], T + current, points, string_blob(str(aid).encode("utf-8")))
        n_markers += 1
    ns_other = string_blob(f"{ns_prefix}/{MARKER_OTHER_PATHS}".encode("utf-8"))
    others = other_paths(pred)  # an actor's paths after its most likely one
    if others:
        xyz = np.empty((len(others), T, 3))
        xyz[:, :, 0:2] = np.stack([path for _, path, _ in others])
        xyz[:, :, 2] = 0.2
        xyz_b = xyz.tobytes()
    per_actor: Dict[int, Tuple[bytes, int, Tuple[float, float, float], bytes]] = {}  # start point, its count, RGB, text
    for m, (a, _, alpha) in enumerate(others):
        if a not in per_actor:
            aid = pred.actor_ids[a]
            current = bool(actor_positions) and aid in actor_positions
            per_actor[a] = (_POINT.pack(*map(float, actor_positions[aid]), 0.2) if current else b"", int(current),
                            MARKER_PATH_COLOURS[pred.source_of(a)], string_blob(str(aid).encode("utf-8")))
        start, n_start, rgb, text = per_actor[a]
        append_marker(buf, header, ns_other, m, _LINE_STRIP, _ADD, _IDENTITY, (0.15, 0.0, 0.0),
                       (*rgb, alpha), T + n_start, start + xyz_b[m * n_pt:(m + 1) * n_pt], text)
        n_markers += 1
    for lid, (x, y) in elements.items():
        node_xy[f"{ELEMENT_PREFIX}{lid}"] = (float(x), float(y))

    ns_arrows = string_blob(f"{ns_prefix}/interactions".encode("utf-8"))
    src_l, dst_l = pred.edge_src, pred.edge_dst
    for e in arrows.tolist():
        src, dst = src_l[e], dst_l[e]
        if src not in node_xy or dst not in node_xy:
            continue
        label = Interaction(int(labels[e]))
        (x0, y0), (x1, y1) = node_xy[src], node_xy[dst]
        append_marker(buf, header, ns_arrows, e, _ARROW, _ADD, _IDENTITY, (0.2, 0.6, 0.6),
                       (*MARKER_EDGE_COLOURS[label], float(alphas[e])), 2,
                       struct.pack("<6d", x0, y0, 0.5, x1, y1, 0.5),
                       string_blob(f"{src}->{dst} {label.name}".encode("utf-8")))
        n_markers += 1

    ns_lights = string_blob(f"{ns_prefix}/lights".encode("utf-8"))
    for lid, state, inferred in zip(pred.light_ids, pred.light_states, pred.light_inferred):
        if int(lid) not in elements:
            continue
        x, y = elements[int(lid)]
        state = LightState(state)
        text = state.name + ("?" if inferred else "")
        append_marker(buf, header, ns_lights, int(lid), _TEXT_VIEW_FACING, _ADD,
                       (float(x), float(y), 3.0, 0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 1.5),
                       (*LIGHT_COLOURS[state], 1.0), 0, b"", string_blob(text.encode("utf-8")))
        n_markers += 1
    buf[4:8] = U32.pack(n_markers)
    return bytes(buf)
