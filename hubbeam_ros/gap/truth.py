"""Checks against a simulated run's truth, for tests and benchmarks only.

Everything here reads ``/hubbeam/plant/truth``, which a bag from the rig does
not have and which the diagnosis and ``hubbeam identify`` never read: it is
how the stand-in's bags let a result be compared with what really happened.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..rig.params import Rig
from .identify import probe_windows
from .recording import recording_from_bag

__all__ = ["probe_compliance"]


def probe_compliance(bag: str | Path, rig: Rig) -> float | None:
    """The stuck hub's true compliance under the identification experiment's probe, N m/rad: the bag's
    true hub angle against the recorded motor torque over each probe window (a constant, the slope and a
    trend, as the estimator fits the PSD), averaged; None without a probe."""
    from ..runtime.bag import read_bag

    rec = recording_from_bag(bag)
    st = read_bag(bag, topics=("pointing/status",))["pointing/status"]
    tr = read_bag(bag, topics=("plant/truth",))["plant/truth"]
    k = np.round((tr.stamp_ns - rec.meta["t0_ns"]) * 1e-9 / rec.dt).astype(int)
    hub = np.full(rec.n, np.nan)
    ok = (k >= 0) & (k < rec.n)
    hub[k[ok]] = tr["hub_angle"][ok]
    ks = []
    for k0, k1 in probe_windows(st, rec.meta["t0_ns"], rec.dt, rec.n):
        idx = np.arange(k0, k1)
        idx = idx[np.isfinite(hub[idx])]  # a real-ROS run records the truth at a tenth of the rate
        X = np.column_stack([np.ones(len(idx)), rig.motor_gain * rec.voltage[idx - 1], np.linspace(-0.5, 0.5, len(idx))])
        ks.append(1.0 / np.linalg.lstsq(X, hub[idx], rcond=None)[0][1])
    return float(np.mean(ks)) if ks else None
