"""The perturbations of ``tgn_ros.whatif.counterfactual`` as text: spec strings in, readable lines out.

Spec strings (``parse_force`` / ``parse_light``):

* ``"A:yield:B"``  actor A yields to actor B: edge A -> B one-hot YIELDING, B -> A one-hot GOING
  (``tgn_ros.model.tgn.force_interaction`` semantics, the autolabeler's convention: ``l_ij`` is
  YIELDING when j reaches the conflict point first);
* ``"A:go:B"``     A goes ahead of B (A -> B GOING, B -> A YIELDING);
* ``"A:ignore:B"`` both edges IGNORING.
  A and B are track ids as in ``GraphBatch.node_ids`` (they may themselves contain ``:``; the
  kind is the last ``:yield:`` / ``:go:`` / ``:ignore:`` token).  Kinds are case-insensitive;
  ``yields`` / ``goes`` / ``ignores`` are accepted too.
* ``"ID:green"``   map traffic-light id (int, optionally written ``element:ID``) and a state
  RED / YELLOW / GREEN / UNKNOWN (case-insensitive); the light's node becomes the matching
  light node type (UNKNOWN hides it: the light head then infers it).

``describe_assignment`` writes an assignment of interactions back as one line per pair.
"""
from __future__ import annotations

import re
from typing import Dict, Iterable, List, Tuple, Union

from ..types import Interaction, LightState

ForceSpec = Tuple[str, Interaction, str]
LightSpec = Tuple[int, LightState]

_KINDS = {"yield": Interaction.YIELDING, "yields": Interaction.YIELDING,
          "go": Interaction.GOING, "goes": Interaction.GOING,
          "ignore": Interaction.IGNORING, "ignores": Interaction.IGNORING}
_FORCE_RE = re.compile(r"^(.+):(yields?|go(?:es)?|ignores?):(.+)$", re.IGNORECASE)
KIND_WORDS = {Interaction.YIELDING: "yield", Interaction.GOING: "go", Interaction.IGNORING: "ignore"}


def parse_force(spec: str) -> ForceSpec:
    """``'A:yield:B'`` -> ``('A', Interaction.YIELDING, 'B')`` (label of edge A -> B).

    ``go`` -> GOING, ``ignore`` -> IGNORING.  Raises ValueError naming the spec for bad syntax.
    """
    text = str(spec).strip()
    m = _FORCE_RE.match(text)
    if not m or not m.group(1).strip() or not m.group(3).strip():
        raise ValueError(f"bad --force spec {spec!r}: expected 'A:yield:B', 'A:go:B' or 'A:ignore:B' "
                         "(A, B = actor track ids)")
    src, kind, dst = m.group(1).strip(), m.group(2).lower(), m.group(3).strip()
    if src == dst:
        raise ValueError(f"bad --force spec {spec!r}: an actor cannot interact with itself")
    return src, _KINDS[kind], dst


def parse_light(spec: str) -> LightSpec:
    """``'3:green'`` (or ``'element:3:GREEN'``) -> ``(3, LightState.GREEN)``; ValueError if bad."""
    text = str(spec).strip()
    head, sep, state = text.rpartition(":")
    if not sep or not head:
        raise ValueError(f"bad --light spec {spec!r}: expected 'ID:STATE' with STATE red/yellow/green/unknown")
    if head.lower().startswith("element:"):
        head = head[len("element:"):]
    try:
        light_id = int(head)
    except ValueError:
        raise ValueError(f"bad --light spec {spec!r}: light id {head!r} is not an integer map id") from None
    try:
        return light_id, LightState.parse(state)
    except ValueError as exc:
        raise ValueError(f"bad --light spec {spec!r}: {exc}") from None


def as_forces(forces: Iterable[Union[str, ForceSpec]]) -> List[ForceSpec]:
    """Force specs as strings or tuples -> ``ForceSpec`` tuples (strings through ``parse_force``)."""
    out = []
    for f in forces or ():
        if isinstance(f, str):
            out.append(parse_force(f))
        else:
            src, kind, dst = f
            out.append((str(src), Interaction(int(kind)), str(dst)))
    return out


def as_lights(lights: Iterable[Union[str, LightSpec]]) -> List[LightSpec]:
    """Light specs as strings or tuples -> ``LightSpec`` tuples (strings through ``parse_light``)."""
    out = []
    for item in lights or ():
        if isinstance(item, str):
            out.append(parse_light(item))
        else:
            lid, state = item
            out.append((int(lid), LightState(int(state))))
    return out


def describe_assignment(assignment: Dict[Tuple[str, str], Interaction]) -> List[str]:
    """Readable lines, one per pair: ``'2 yields to 4'`` / ``'1 and 3 ignore each other'``."""
    lines, done = [], set()
    for (a, b), label in assignment.items():
        key = frozenset((a, b))
        if key in done:
            continue
        done.add(key)
        if label == Interaction.YIELDING:
            lines.append(f"{a} yields to {b}")
        elif label == Interaction.GOING:
            lines.append(f"{b} yields to {a}")
        else:
            lines.append(f"{a} and {b} ignore each other")
    return lines
