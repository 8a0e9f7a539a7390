"""Recordings -> train / val / test, by recording: the samples of one recording all land on
one side, so the validation and test figures are on roads and times the model never trained on.

Rules (``SPLIT_RULES``):

* ``spread`` (default): the recordings sorted by name; ``--test`` / ``--val`` names, where
  given, go there; of the rest, ``max(1, n // 5)`` recordings evenly spread over the sorted
  order test (unless ``--test`` named some), then ``max(1, n // 8)`` of the remaining ones,
  evenly spread, validate (unless ``--val`` named some); every other recording trains.  With
  TAF-BW's 25 k729 recordings: 5 test, 3 val, 17 train.  The rule depends on the names only
  (not on the seed), so a run and its rerun hold out the same recordings.
* ``info``: the split each recording's info names (``tgn import ngsim`` writes the data's own
  train / val / test split); ``--val`` / ``--test`` still move the recordings they name.

``AdaptInputError`` when a name is unknown or given twice, or when train or val would be
empty (too few recordings to hold one out), or test would be empty.
"""
from __future__ import annotations

from typing import Dict, List, Optional, Sequence

from .recordings import AdaptInputError

SPLITS = ("train", "val", "test")
SPLIT_RULES = ("spread", "info")
MIN_RECORDINGS = 3  # one each for train, val and test


def spread_pick(items: Sequence[str], count: int) -> List[str]:
    """``count`` of ``items`` evenly spread over their order: item ``floor((k + 0.5) n / count)``."""
    n = len(items)
    count = min(count, n)
    return [items[int((k + 0.5) * n / count)] for k in range(count)] if count else []


def split_recordings(names: Sequence[str], val: Sequence[str] = (), test: Sequence[str] = (), rule: str = "spread",
                     info_splits: Optional[Dict[str, str]] = None) -> Dict[str, str]:
    """{recording name: "train" | "val" | "test"} by ``rule`` (module docstring); ``info_splits``:
    the split each recording's info names (rule ``info``)."""
    if rule not in SPLIT_RULES:
        raise ValueError(f"split rule must be one of {SPLIT_RULES}, got {rule!r}")
    ordered = sorted(names)
    known = set(ordered)
    for flag, given in (("--val", val), ("--test", test)):
        unknown = [g for g in given if g not in known]
        if unknown:
            shown = ", ".join(ordered[:12]) + (", ..." if len(ordered) > 12 else "")
            raise AdaptInputError(f"{flag}: no recording named {', '.join(unknown)} (the recordings: {shown})")
    both = sorted(set(val) & set(test))
    if both:
        raise AdaptInputError(f"recording {', '.join(both)} named by both --val and --test: one recording, one side")
    if rule == "info":
        out = {}
        for n in ordered:
            s = (info_splits or {}).get(n, "")
            if s not in SPLITS:
                raise AdaptInputError(f"recording {n}: its info names split {s!r}, not one of {SPLITS} (split rule info)")
            out[n] = s
    else:
        if len(ordered) < MIN_RECORDINGS:
            raise AdaptInputError(f"too few recordings to hold out validation and test ones: {len(ordered)} "
                                  f"({', '.join(ordered)}); at least {MIN_RECORDINGS} are needed")
        out = {n: "train" for n in ordered}
        rest = [n for n in ordered if n not in set(val) | set(test)]
        if not test:
            test = spread_pick(rest, max(1, len(ordered) // 5))
            rest = [n for n in rest if n not in set(test)]
        if not val:
            val = spread_pick(rest, max(1, len(ordered) // 8))
    for n in val:
        out[n] = "val"
    for n in test:
        out[n] = "test"
    for side, what in (("train", "train on"), ("val", "hold out for validation"), ("test", "test on")):
        if not any(s == side for s in out.values()):
            raise AdaptInputError(f"too few recordings: none left to {what} ({len(ordered)} recordings: "
                                  f"{', '.join(f'{n} -> {out[n]}' for n in ordered)})")
    return out
