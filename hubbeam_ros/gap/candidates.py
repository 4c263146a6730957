"""The candidate effects: one per name of the frozen vocabulary, each with its own parameters.

Each :class:`Candidate` maps a parameter vector to a
:class:`~hubbeam_ros.gap.model.ModelSpec` (the nominal model plus that effect,
implemented in the gap layer: see :mod:`hubbeam_ros.gap.model`) and declares
the search box. Fitting is a batched grid search (all grid points of a
candidate are predicted in one vectorised call), refined once around the best
point, with a parabolic step per parameter; uncertainty comes from the
curvature of the fit objective, inflated by the residuals' correlation length.
The sliding-friction levels (Coulomb, viscous) are fitted on a segment-robust
objective (:attr:`Candidate.robust`: an unknown residual scale per prediction
segment): one segment that no variant explains (on a pulse bag, one slewing
segment held 60 % of the fit sum of squares) otherwise pulls them.

=====================  =====================================  ==========================
effect                 parameters                             implementation
=====================  =====================================  ==========================
hub_stiction           breakaway_ratio, presliding (rad)      SpringStiction (hybrid)
coulomb_friction       coulomb (N m)                          NominalFriction level
viscous_friction       viscous (N m s/rad)                    NominalFriction slope
tip_mass               point_mass (kg)                        rig override, new modes
modal_damping          zeta_1, zeta_2                         rig override
motor_gain             gain (-)                               command scaling
actuator_deadzone      deadzone (V)                           command dead band
input_delay            delay (s)                              fractional command delay
strain_gain            strain_gain (-)                        output scaling
psd_tilt               tilt (rad)                             PSD output 1/cos(tilt)
=====================  =====================================  ==========================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ..rig.friction import NominalFriction, SpringStiction
from .model import ModelSpec, hub_beam_model

__all__ = ["Param", "Candidate", "candidates", "EFFECTS", "VOCABULARY"]

#: The frozen effect vocabulary (contract), in its documented order.
VOCABULARY = (
    "hub_stiction",
    "coulomb_friction",
    "viscous_friction",
    "tip_mass",
    "modal_damping",
    "motor_gain",
    "actuator_deadzone",
    "input_delay",
    "strain_gain",
    "psd_tilt",
    "none",
    "unexplained",
)
#: The effects that are candidates (all but the two verdict-only names).
EFFECTS = VOCABULARY[:10]


@dataclass(frozen=True)
class Param:
    name: str
    lo: float
    hi: float
    nominal: float
    log: bool = False
    unit: str = ""

    def grid(self, n: int) -> np.ndarray:
        if self.log:
            return np.exp(np.linspace(math.log(self.lo), math.log(self.hi), n))
        return np.linspace(self.lo, self.hi, n)

    def to_u(self, v):
        """Search coordinate (log for log parameters)."""
        return np.log(v) if self.log else np.asarray(v, dtype=float)

    def from_u(self, u):
        return np.exp(u) if self.log else np.asarray(u, dtype=float)


@dataclass(frozen=True)
class Candidate:
    """One effect: its parameters and how to build the model with it."""

    effect: str
    params: tuple[Param, ...]
    build: Callable[[ModelSpec, Sequence[float]], ModelSpec]
    family: str  # 'hub', 'beam', 'drive', 'sensor'
    #: Fit on the segment-robust objective (geometric mean of the per-segment mean squares,
    #: i.e. the likelihood with an unknown residual scale per segment) instead of the pooled
    #: mean square: for effects whose fit a single badly anchored or drifting segment can bias.
    robust: bool = False

    @property
    def costly(self) -> bool:
        """Every point of its fit finds new beam modes (a tip mass): fewer grid points, local refits."""
        return self.family == "beam" and self.effect == "tip_mass"

    def spec(self, nominal: ModelSpec, values: Sequence[float]) -> ModelSpec:
        s = self.build(nominal, [float(v) for v in values])
        return s.with_(label=self.effect)

    def nominal_values(self) -> list[float]:
        return [p.nominal for p in self.params]


def candidates(nominal: ModelSpec) -> list[Candidate]:
    """Every vocabulary effect as a candidate around ``nominal``."""
    r = nominal.base
    J = hub_beam_model(r, nominal.n_modes).J_total
    fc, b, vt = r.coulomb, r.viscous, r.tanh_velocity
    z = tuple(r.zeta[:2])

    def stiction(s: ModelSpec, v):
        ratio, pres = v
        f = s.friction_law
        tau_s = ratio * f.coulomb
        k = tau_s / pres
        c = 2.0 * r.presliding_damping_ratio * math.sqrt(k * J)
        return s.with_(friction=SpringStiction(k, tau_s, f.coulomb, f.viscous, c))

    def sliding(s: ModelSpec, coulomb=None, viscous=None):
        f = s.friction_law
        c = f.coulomb if coulomb is None else coulomb
        v = f.viscous if viscous is None else viscous
        if isinstance(f, SpringStiction):
            ratio = f.breakaway / f.coulomb
            return s.with_(friction=SpringStiction(f.k_p, ratio * c, c, v, f.c_p))
        return s.with_(friction=NominalFriction(c, v, vt))

    def override(s: ModelSpec, key: str, value):
        kept = tuple((k, x) for k, x in s.rig_overrides if k != key)
        return s.with_(rig_overrides=kept + ((key, value),))

    return [
        Candidate(
            "hub_stiction",
            (
                Param("breakaway_ratio", 1.0, 2.0, r.breakaway_ratio, unit="x coulomb"),
                Param("presliding", 2e-6, 60e-6, r.presliding, log=True, unit="rad"),
            ),
            stiction,
            "hub",
        ),
        Candidate(
            "coulomb_friction",
            (Param("coulomb", 0.2 * fc, 3.0 * fc, fc, log=True, unit="N m"),),
            lambda s, v: sliding(s, coulomb=v[0]),
            "hub",
            robust=True,
        ),
        Candidate(
            "viscous_friction",
            (Param("viscous", 0.0, 0.15, b, unit="N m s/rad"),),
            lambda s, v: sliding(s, viscous=v[0]),
            "hub",
            robust=True,
        ),
        Candidate(
            "tip_mass",
            (Param("point_mass", 0.3 * r.m_d, 2.5 * r.m_d, r.m_d, log=True, unit="kg"),),
            lambda s, v: override(s, "beam.point_mass", round(v[0], 9)),
            "beam",
        ),
        Candidate(
            "modal_damping",
            (
                Param("zeta_1", 0.2 * z[0], 6.0 * z[0], z[0], log=True),
                Param("zeta_2", 0.2 * z[1], 6.0 * z[1], z[1], log=True),
            ),
            lambda s, v: override(s, "beam.damping_ratio", (round(v[0], 9), round(v[1], 9))),
            "beam",
        ),
        Candidate("motor_gain", (Param("gain", 0.5, 1.5, 1.0),), lambda s, v: s.with_(gain=v[0]), "drive"),
        Candidate(
            "actuator_deadzone", (Param("deadzone", 0.0, 1.5, 0.0, unit="V"),), lambda s, v: s.with_(deadzone=v[0]), "drive"
        ),
        Candidate("input_delay", (Param("delay", 0.0, 0.03, 0.0, unit="s"),), lambda s, v: s.with_(delay=v[0]), "drive"),
        Candidate(
            "strain_gain", (Param("strain_gain", 0.7, 1.3, 1.0),), lambda s, v: s.with_(strain_gain=v[0]), "sensor"
        ),
        Candidate(
            "psd_tilt",
            (Param("tilt", 0.0, math.radians(35.0), 0.0, unit="rad"),),
            lambda s, v: s.with_(psd_scale=1.0 / math.cos(v[0])),
            "sensor",
        ),
    ]
