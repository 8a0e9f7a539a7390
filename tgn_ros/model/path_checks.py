"""The model's trajectory outputs -> the paths every consumer uses: modes sorted, kinematic
fallback, constant-velocity blend.

``checked_paths`` is the one post-processing of ``traj`` / ``mode_traj`` for the ``Predictor``
(node, replay, real-traffic evaluation) and ``tgn evaluate``:

1. a K-mode model: its modes most likely first (``postprocess.sorted_modes``), ``mode_probs``;
2. the kinematic fallback (``kinematic_fallback``: every mode checked, constant velocity for the
   actors it does not trust);
3. the constant-velocity blend of the model's metadata (``cv_blend``; None: none) on the actors
   the fallback left to the model, of a K-mode model on its most likely mode only;
4. ``traj`` = the first (most likely) mode.

Node-frame arrays throughout: ``traj`` (N, T, 4), ``mode_traj`` (N, K, T, 4), ``mode_probs`` (N, K).
"""
from __future__ import annotations

from typing import Dict, Mapping, Optional, Tuple

import numpy as np

from .cv_blend import CVBlend, apply_cv_blend
from .kinematic_fallback import FallbackSpec, apply_fallback, apply_mode_fallback
from .postprocess import sorted_modes


def _own(is_actor: np.ndarray, reason: np.ndarray) -> np.ndarray:
    """(N,) bool: actors whose paths are the model's (no fallback)."""
    return np.asarray(is_actor, bool) & (np.asarray(reason) == 0)


def checked_paths(outputs: Mapping[str, object], past_states: np.ndarray, rasters: np.ndarray,
                  is_actor: np.ndarray, edge_index: Optional[np.ndarray], dt: float, fallback: FallbackSpec,
                  blend: Optional[CVBlend] = None) -> Tuple[Dict[str, object], np.ndarray]:
    """(outputs with ``traj`` (and ``mode_traj`` / ``mode_probs`` for a K-mode model) replaced by
    the checked paths as numpy arrays, fallback reason index per node (N,)); past_states (N, H, 6),
    rasters (N, C, H', W'), is_actor (N,), edge_index (2, E) of the model's graph."""
    out = dict(outputs)
    if "mode_traj" in out:
        modes, probs = sorted_modes(out)
        modes, out["mode_probs"], reason = apply_mode_fallback(modes, probs, past_states, rasters, is_actor, dt,
                                                               fallback, edge_index)
        modes = np.array(modes, copy=True)  # the most likely mode blended, the others the model's
        modes[:, 0] = apply_cv_blend(modes[:, 0], past_states, _own(is_actor, reason), dt, blend)
        out["mode_traj"] = modes
        out["traj"] = out["mode_traj"][:, 0]
    else:
        traj = out["traj"]
        traj = np.asarray(traj.detach().cpu().numpy() if hasattr(traj, "detach") else traj)
        traj, reason = apply_fallback(traj, past_states, rasters, is_actor, dt, fallback, edge_index)
        out["traj"] = apply_cv_blend(traj, past_states, _own(is_actor, reason), dt, blend)
    return out, reason
