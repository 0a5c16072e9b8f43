"""Segmentation accuracy: normalised Hamming distance after Hungarian label matching."""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from services.segmenter.errors import InputDataError

logger = logging.getLogger(__name__)


def _flatten(labels: Sequence[np.ndarray] | np.ndarray) -> np.ndarray:
    if isinstance(labels, np.ndarray) and labels.ndim == 1:
        return labels.astype(np.int64)
    parts = [np.asarray(x).ravel() for x in labels]
    if not parts:
        return np.empty(0, np.int64)
    flat = np.concatenate(parts)
    if flat.size and not np.all(np.isfinite(flat.astype(float))):
        raise InputDataError("labels must be finite integers")
    return flat.astype(np.int64)


def hungarian_mapping(true_labels, estimated_labels) -> dict[int, int]:
    """Estimated label -> true label maximising the number of agreeing steps (one-to-one).

    Both arguments: a 1-D integer array or a list of per-sequence 1-D arrays of equal lengths.
    Estimated labels left without a partner are absent from the mapping.
    """
    t = _flatten(true_labels)
    e = _flatten(estimated_labels)
    if t.shape != e.shape:
        raise InputDataError(f"label lengths differ: {t.shape[0]} true vs {e.shape[0]} estimated")
    t_ids, t_idx = np.unique(t, return_inverse=True)
    e_ids, e_idx = np.unique(e, return_inverse=True)
    confusion = np.zeros((e_ids.shape[0], t_ids.shape[0]), np.int64)
    np.add.at(confusion, (e_idx, t_idx), 1)
    rows, cols = linear_sum_assignment(-confusion)
    return {int(e_ids[r]): int(t_ids[c]) for r, c in zip(rows, cols)}


def hamming_distance(true_labels, estimated_labels) -> float:
    """Fraction of steps whose estimated label, mapped by the Hungarian matching, differs
    from the true label (unmatched estimated labels count as errors). In [0, 1]."""
    t = _flatten(true_labels)
    e = _flatten(estimated_labels)
    if t.shape != e.shape:
        raise InputDataError(f"label lengths differ: {t.shape[0]} true vs {e.shape[0]} estimated")
    if t.shape[0] == 0:
        raise InputDataError("no labels to compare")
    mapping = hungarian_mapping(t, e)
    mapped = np.array([mapping.get(int(v), np.iinfo(np.int64).min) for v in e])
    return float(np.mean(mapped != t))
