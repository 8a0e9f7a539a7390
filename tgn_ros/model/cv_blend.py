"""Speed-dependent blend of the model's paths with constant velocity, fitted on validation data.

A model whose paths beat constant velocity (CV) in one speed band can lose to it in another (on
real traffic: SUMO's junction behaviour sends free-flowing vehicles at 10-15 m/s into turns real
drivers do not take).  ``CVBlend`` keeps, per actor, the share w(v) of the model's path and
1 - w(v) of the CV path from the same current velocity:

    p_k = c_k + w(v) (m_k - c_k),   v_k likewise,   c_k = v0 t_k (node frame)

with v = |v0| the actor's current speed estimate (``past_states[:, -1, 2:4]``, the kinematic
fallback's) and w piecewise linear in v through the knots (``speeds``, ``weights``), constant
beyond the first and the last.  w = 1 everywhere is the model; w = 0 is CV.  Of a K-mode future
the most likely mode is blended (``model.path_checks``); the other modes stay the model's: they
are there to cover what the most likely one misses, and blending them too took a 6-mode model's
minADE_6 on NGSIM val from 2.30 to 2.81 m (``results/real/README.md``).  Element nodes and the
actors the kinematic fallback replaced (their paths are not the model's) are never changed.

The weights are fitted per model on validation recordings (``tgn fit-cv-blend``) and stored in
the model's metadata under ``"cv_blend"``; the node (``cv_blend`` parameter), ``tgn replay``,
``tgn real-eval`` and ``tgn evaluate`` apply them unless told not to.  A model without the key
is not blended.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Sequence, Tuple

import numpy as np

from .kinematic_fallback import constant_velocity_traj

META_KEY = "cv_blend"


@dataclass(frozen=True)
class CVBlend:
    """Knots of w(v): ``speeds`` (m/s, strictly increasing, >= 0) and ``weights`` (the model's
    share at each, in [0, 1]); ``fitted``: how they were chosen (JSON object, for the record)."""

    speeds: Tuple[float, ...]
    weights: Tuple[float, ...]
    fitted: Dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self):
        s = tuple(float(x) for x in self.speeds)
        w = tuple(float(x) for x in self.weights)
        if not s or len(s) != len(w):
            raise ValueError(f"cv_blend: speeds and weights need the same non-zero length, got {len(s)} and {len(w)}")
        if not all(math.isfinite(x) and x >= 0 for x in s) or any(b <= a for a, b in zip(s, s[1:])):
            raise ValueError(f"cv_blend: speeds must be finite, >= 0 and strictly increasing, got {list(s)}")
        if not all(math.isfinite(x) and 0.0 <= x <= 1.0 for x in w):
            raise ValueError(f"cv_blend: weights must lie in [0, 1], got {list(w)}")
        if not isinstance(self.fitted, dict):
            raise ValueError("cv_blend: 'fitted' must be a JSON object")
        object.__setattr__(self, "speeds", s)
        object.__setattr__(self, "weights", w)

    def weight(self, speed: np.ndarray) -> np.ndarray:
        """(N,) the model's share at speeds (N,) m/s (a non-finite speed: the first knot's)."""
        v = np.asarray(speed, np.float64)
        v = np.where(np.isfinite(v), v, self.speeds[0])
        return np.interp(v, self.speeds, self.weights)

    def to_meta(self) -> Dict[str, Any]:
        return {"speeds": list(self.speeds), "weights": list(self.weights), "fitted": dict(self.fitted)}

    @classmethod
    def from_meta(cls, meta: Optional[Dict[str, Any]]) -> Optional["CVBlend"]:
        """The blend of a model's metadata; None when it has none.  ValueError on a malformed one."""
        d = (meta or {}).get(META_KEY)
        if d is None:
            return None
        if not isinstance(d, dict) or "speeds" not in d or "weights" not in d:
            raise ValueError(f"{META_KEY}: expected an object with 'speeds' and 'weights', got {d!r}")
        return cls(tuple(d["speeds"]), tuple(d["weights"]), dict(d.get("fitted") or {}))

    def describe(self) -> str:
        return ", ".join(f"{w:.2f} at {s:g} m/s" for s, w in zip(self.speeds, self.weights))


def apply_cv_blend(traj: np.ndarray, past_states: np.ndarray, rows: np.ndarray, dt: float,
                   blend: Optional[CVBlend]) -> np.ndarray:
    """``traj`` (N, T, 4) or (N, K, T, 4) node frame with the nodes ``rows`` (N,) bool (the actors
    whose paths are the model's) blended with constant velocity (module docstring); past_states
    (N, H, 6).  ``blend`` None: ``traj`` unchanged."""
    traj = np.asarray(traj)
    if blend is None or traj.shape[0] == 0:
        return traj
    v0 = np.asarray(past_states[:, -1, 2:4], np.float64)
    w = np.where(np.asarray(rows, bool), blend.weight(np.hypot(v0[:, 0], v0[:, 1])), 1.0)
    if np.all(w == 1.0):
        return traj
    cv = constant_velocity_traj(past_states, traj.shape[-2], dt)
    shape = (-1,) + (1,) * (traj.ndim - 1)
    if traj.ndim == 4:
        cv = cv[:, None]
    out = cv + w.reshape(shape) * (np.asarray(traj, np.float64) - cv)
    return out.astype(traj.dtype)


def knots_for_bands(edges: Sequence[float]) -> Tuple[float, ...]:
    """Knot speeds for speed bands with these edges (m/s, increasing, last open): the middle of
    each closed band and the lower edge + 2.5 m/s of the open one (0-1, 1-3, ... >= 15 ->
    0.5, 2, 4.5, 8, 12.5, 17.5)."""
    e = [float(x) for x in edges]
    return tuple([(a + b) / 2 for a, b in zip(e, e[1:])] + [e[-1] + 2.5])
