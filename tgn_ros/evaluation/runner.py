"""A recorded scenario through the node's inference path (``tgn_ros.predictor.Predictor``).

``predict_record`` feeds a ``ScenarioRecord``'s decoded inputs to a fresh ``Predictor`` and runs a
prediction cycle at every multiple of ``period`` seconds from the first input to the last, each
seeing exactly the inputs stamped at or before it -- the cycle rule of ``tgn replay`` (which runs
the same Predictor inside the ROS node), without ROS in the loop.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Dict, List, Optional, Union

import numpy as np

from ..model.cv_blend import CVBlend
from ..model.export import LoadedModel, ModelLoadError, load_model, model_from_checkpoint
from ..model.kinematic_fallback import FallbackSpec
from ..predictions import Predictions
from ..predictor import Predictor
from ..tracking.recording import ScenarioRecord


def load_any_model(path: str) -> LoadedModel:
    """An exported model, or a training checkpoint wrapped as one (eager module)."""
    try:
        return load_model(path)
    except ModelLoadError as exported_err:
        try:
            module, ckpt = model_from_checkpoint(path)
        except ModelLoadError:
            raise exported_err from None
        module.eval()
        return LoadedModel(module=module, meta={}, model_config=ckpt["model_config"],
                           pipeline_config=ckpt["pipeline_config"], path=Path(path))


def cycle_stamps(record: ScenarioRecord, period: float) -> np.ndarray:
    """Multiples of ``period`` from the first input stamp (rounded up) to the last."""
    t0, t1 = record.span
    k0 = math.ceil(t0 / period - 1e-9)
    k1 = math.floor(t1 / period + 1e-9)
    return np.arange(k0, k1 + 1) * period


def predict_record(record: ScenarioRecord, model: LoadedModel, period: float = 0.5,
                   predictor: Optional[Predictor] = None, fallback: FallbackSpec = FallbackSpec(),
                   history_overrides: Optional[Dict[str, object]] = None, cv_blend: Union[bool, CVBlend] = True
                   ) -> List[Predictions]:
    """``Predictions`` of every cycle of ``record`` (module docstring), through the node's output
    checks (``Predictor.step``: current poses, non-finite outputs dropped); ``fallback``: the
    kinematic fallback of the Predictor (``tgn_ros.model.kinematic_fallback``);
    ``history_overrides``: HistorySpec fields (the node's start-up overrides, e.g. ``input_velocity``);
    ``cv_blend``: the Predictor's (the model's constant-velocity blend, ``tgn_ros.model.cv_blend``)."""
    pred = predictor or Predictor(model, record.map_data, fixed_frame=record.map_data.frame_id or "map",
                                  torch_threads=0, node_bucket=1, edge_bucket=1, fallback=fallback,
                                  history_overrides=history_overrides, cv_blend=cv_blend)
    ego = record.info.get("ego_track_id")
    pred.ego_id = str(ego) if ego is not None else None
    return [pred.step(t).predictions for t in record.replay(pred, cycle_stamps(record, period))]
