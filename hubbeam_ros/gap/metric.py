"""The gap metric: one dimensionless number for how far a model is from a recording.

Definition
----------
Every ``N`` samples (default 2 s) the model is re-anchored to the Kalman
estimate of the state and predicts the next ``N`` samples open loop on the
recorded command (:mod:`hubbeam_ros.gap.predict`). Let ``r_c(t)`` be the
reading minus the prediction on channel ``c`` (encoder, strain A, strain B,
PSD while in range) and ``f_c`` the *floor* of that channel on that bag: the
RMS of the same prediction error that a perfect datasheet rig would leave
under the same command (a many-mode twin through the sensor chain, scored
the same way, averaged over three readings of the twin: :mod:`hubbeam_ros.gap.floor`). Then::

    gap = sqrt( sum_{c, t valid} (r_c(t) / f_c)^2  /  #(c, t valid) )

the RMS multi-step-ahead prediction error in units of the floor, pooled over
all valid (channel, sample) pairs. A model as good as the datasheet allows
scores about 1, whatever the bag; each channel weighs by its samples, none
by its units (the PSD's floor, a 10 m lever on the hub's drift and on the
truncated modes' tip slope, is a hundred times its noise; the gauges' is
a few times theirs). Per-channel and per-window values use the same formula
restricted to that channel or window. ``f_c`` itself, in units of the
sensor's datasheet noise-plus-quantisation RMS, is reported as the floor.

The share of the gap that an effect closes is
``(gap_nominal - gap_effect) / (gap_nominal - floor)``, where ``floor`` is
the twin's own gap on the same windows (about 1).
"""

from __future__ import annotations

import numpy as np

from .estimator import channel_sigmas, measurement_matrix
from .model import CHANNELS
from .predict import Segments
from .recording import Recording

__all__ = ["normalized_residuals", "gap_value", "gap_by_channel", "sum_squares", "CHANNELS"]


def normalized_residuals(rec: Recording, pred: np.ndarray, seg: Segments, rig, scale=None) -> np.ndarray:
    """(G, S, N, 4) residuals (reading - prediction) / sigma (/ ``scale``, the
    per-channel floor in sigma units, if given); NaN where the PSD is out of range."""
    Y = measurement_matrix(rec)[seg.sample_index()]  # (S, N, 4)
    s = channel_sigmas(rig) if scale is None else channel_sigmas(rig) * np.asarray(scale)
    return (Y[None] - pred) / s


def sum_squares(r: np.ndarray, axis=None) -> tuple[np.ndarray, np.ndarray]:
    """(sum of squares, count) of the valid entries."""
    ok = np.isfinite(r)
    return np.where(ok, r * r, 0.0).sum(axis=axis), ok.sum(axis=axis)


def gap_value(r: np.ndarray) -> np.ndarray:
    """The gap of residuals ``r`` (..., S, N, 4): pooled over the last three axes."""
    ss, n = sum_squares(r, axis=(-3, -2, -1))
    return np.sqrt(ss / np.maximum(n, 1))


def gap_by_channel(r: np.ndarray) -> np.ndarray:
    """(..., 4) per-channel gap (NaN for a channel with no valid sample)."""
    ss, n = sum_squares(r, axis=(-3, -2))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.sqrt(ss / np.maximum(n, 1)), np.nan)
