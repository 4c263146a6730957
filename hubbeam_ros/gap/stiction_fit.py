"""Fit the presliding-spring stick-slip model to a recorded stick-slip response.

The design model's stiction (:class:`hubbeam_ros.rig.SpringStiction`) has two
numbers the datasheet does not give: the presliding stiffness ``k_p`` and the
break-away torque. This fits both, on a log scale, to the strain readings of a
recorded open-loop experiment, by simulating the nominal two-mode model with
the spring law on the recorded command. It sees only the recording (command
and readings), never the simulator that produced it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from ..rig import HubBeamModel, HubBeamPlant, Rig, SpringStiction, simulate

__all__ = ["SpringFit", "fit_spring_stiction", "relative_rms"]


def relative_rms(model: np.ndarray, data: np.ndarray) -> float:
    """RMS of (model - data) divided by the RMS of data about its mean (dimensionless)."""
    d = data - np.mean(data)
    return float(np.sqrt(np.mean((model - data) ** 2)) / max(np.sqrt(np.mean(d**2)), 1e-300))


@dataclass(frozen=True)
class SpringFit:
    k_p: float
    breakaway: float
    error: float  # relative RMS strain error over the scored window
    evaluations: int


def fit_spring_stiction(
    rig: Rig,
    voltage: np.ndarray,
    strain: np.ndarray,
    window: slice,
    *,
    hub_angle0: float = 0.0,
    dt: float | None = None,
    model: HubBeamModel | None = None,
    max_evaluations: int = 60,
) -> SpringFit:
    """Fit ``k_p`` and the break-away torque of the spring stick-slip model.

    Parameters
    ----------
    voltage : (n,) array
        Recorded command, V, one per sample, applied over the following period.
    strain : (n,) array
        Recorded mean strain ``(strain_a + strain_b) / 2`` (the hub-turning part).
    window : slice
        Samples scored (e.g. after the hub has stuck).
    """
    dt = rig.dt if dt is None else dt
    m = model if model is not None else HubBeamModel(rig, 2)
    nevals = 0

    def err(p: np.ndarray) -> float:
        nonlocal nevals
        nevals += 1
        k, ratio = float(np.exp(p[0])), float(p[1])
        ratio = max(ratio, 1.0 + 1e-6)
        f = SpringStiction(k, ratio * rig.coulomb, rig.coulomb, rig.viscous, m.presliding_damping(k))
        out = simulate(HubBeamPlant(rig, model=m, friction=f), voltage, dt, hub_angle=hub_angle0)
        s = 0.5 * (out["strain_a"] + out["strain_b"])
        return relative_rms(s[window], strain[window])

    lo, hi = rig.breakaway_ratio_range
    plo, phi = rig.presliding_range
    # coarse start: the middle of the datasheet ranges
    ratio0 = 0.5 * (lo + hi)
    k0 = ratio0 * rig.coulomb / np.sqrt(plo * phi)
    res = minimize(err, np.array([np.log(k0), ratio0]), method="Nelder-Mead",
                   options={"maxfev": max_evaluations, "xatol": 1e-3, "fatol": 1e-4,
                            "initial_simplex": np.array([[np.log(k0), ratio0], [np.log(k0) + 1.0, ratio0], [np.log(k0), ratio0 + 0.2]])})
    k = float(np.exp(res.x[0]))
    return SpringFit(k, float(max(res.x[1], 1.0)) * rig.coulomb, float(res.fun), nevals)
