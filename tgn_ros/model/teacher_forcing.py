"""Teacher forcing for training: the typed decoder fed the autolabels instead of its own edge probabilities.

``teacher_forcing_share`` gives the share of an epoch's batches that are forced (``linear``: from
P in the first epoch down to 0 in the last; ``constant``: P); ``teacher_forced_outputs`` runs the
model on one batch with ``decode(..., edge_probs)`` set to ``teacher_edge_probs``: the one-hot
autolabel on labelled edges, the model's own probabilities (an eval-mode, gradient-free forward
of the same batch, so BatchNorm statistics are not updated twice) on edges labelled -1
(unlabelled pairs, edges to traffic elements).  ``tgn_ros.jobs.train`` draws which batches.
"""
from __future__ import annotations

from typing import Dict

import numpy as np
import torch
from torch import Tensor

TEACHER_FORCING_SCHEDULES = ("linear", "constant")


def teacher_forcing_share(p: float, schedule: str, epoch: int, epochs: int) -> float:
    """Share of epoch ``epoch``'s (0-based, of ``epochs``) batches that are teacher-forced.

    ``linear``: p * (1 - epoch / (epochs - 1)), p in the first epoch and 0 in the last (p for a
    single-epoch run); ``constant``: p."""
    if schedule == "constant" or epochs <= 1:
        return float(p)
    return float(p) * max(0.0, 1.0 - epoch / (epochs - 1))


def teacher_edge_probs(own: Tensor, edge_labels: Tensor) -> Tensor:
    """(E, 3) decoder edge probabilities: the one-hot autolabel where ``edge_labels`` (E,) int64
    is >= 0, the model's own probabilities ``own`` (E, 3) where it is -1."""
    lab = edge_labels >= 0
    onehot = torch.nn.functional.one_hot(edge_labels.clamp(min=0), 3).to(own.dtype)
    return torch.where(lab.unsqueeze(1), onehot, own)


def teacher_forced_outputs(model, tensors: Dict[str, Tensor], edge_labels: np.ndarray
                           ) -> Dict[str, Tensor]:
    """The model's training outputs with the decoder fed ``teacher_edge_probs`` (module docstring).

    tensors: ``GraphBatch.to_tensors()``; edge_labels (E,) int (-1 = keep the model's own)."""
    model.eval()
    with torch.no_grad():
        own = model(**tensors)["edge_probs"]
    model.train()
    probs = teacher_edge_probs(own, torch.from_numpy(np.ascontiguousarray(edge_labels, np.int64)))
    return model.decode(tensors["node_types"], tensors["node_poses"], tensors["past_states"], tensors["rasters"],
                        tensors["edge_index"], probs, None)
