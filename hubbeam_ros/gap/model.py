"""Model variants for the diagnosis: the nominal model and the nominal model plus effects.

A :class:`ModelSpec` is the datasheet's nominal model (2 modes per beam, the
sliding friction law, first-order line of sight, the datasheet sensors) with
optional departures. What is shared with the plant stand-in, said plainly:
the beam model (:class:`~hubbeam_ros.rig.model.HubBeamModel`, the same
assumed-modes equations) and the friction laws' classes
(:mod:`hubbeam_ros.rig.friction`) are the rig layer's own, used by both; the
command and output transforms (dead band, delay, gain, gauge factor, PSD
scale) are written again here, but as the same textbook formulas the
stand-in uses. So a stand-in case of a library effect tests the fit and the
verdict rule, not the model's form: a benchmark that is to test that needs
generators that share none of this (``examples/rayleigh_ritz_plant.py``,
other friction shapes, structure outside the vocabulary). The departures:

* rig overrides (``beam.point_mass``, ``beam.damping_ratio``): a new
  :class:`hubbeam_ros.rig.model.HubBeamModel` (cached);
* friction: :class:`~hubbeam_ros.rig.friction.NominalFriction` with other
  levels, or :class:`~hubbeam_ros.rig.friction.SpringStiction` (hybrid
  stick-slip on a presliding spring);
* command transforms (:meth:`ModelSpec.motor_voltage`): dead band, a
  fractional input delay, a torque gain, applied to the recorded command
  array before simulation;
* output transforms: a strain-gauge factor and a PSD scale ``1/cos(alpha)``,
  applied to the simulated outputs.

:class:`LinearParts` holds, per spec, the exact zero-order-hold transition
matrices of the linear phases at the sample period and the output rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..rig.friction import NominalFriction, SpringStiction
from ..rig.model import HubBeamModel, zoh
from ..rig.params import Rig, load_rig, with_overrides

__all__ = ["ModelSpec", "LinearParts", "nominal_spec", "hub_beam_model", "linear_parts", "CHANNELS"]

#: Output channels in the order of every prediction array.
CHANNELS = ("encoder", "strain_a", "strain_b", "psd")


_RIG_KEYS: dict[int, tuple[Rig, str]] = {}
_MODELS: dict[tuple[str, int], HubBeamModel] = {}


def rig_key(rig: Rig) -> str:
    """A hashable text key of a rig's parameters (cached per object)."""
    hit = _RIG_KEYS.get(id(rig))
    if hit is not None and hit[0] is rig:
        return hit[1]
    import json

    key = json.dumps(rig.to_dict(), sort_keys=True, default=str)
    if len(_RIG_KEYS) > 256:
        _RIG_KEYS.clear()
    _RIG_KEYS[id(rig)] = (rig, key)
    return key


def hub_beam_model(rig: Rig, n_modes: int = 2) -> HubBeamModel:
    """A cached :class:`HubBeamModel` for ``rig`` (building one finds the beam's modes: ~0.1 s)."""
    k = (rig_key(rig), int(n_modes))
    m = _MODELS.get(k)
    if m is None:
        if len(_MODELS) > 128:
            _MODELS.clear()
        m = _MODELS[k] = _damping_variant(rig, n_modes) or HubBeamModel(rig, n_modes)
    return m


def _damping_variant(rig: Rig, n_modes: int) -> HubBeamModel | None:
    """A model that differs from a cached one only in the beams' damping ratios:
    same modes, new modal damping matrix (no new mode search)."""
    import copy

    d = rig.to_dict()
    d["beam"] = dict(d["beam"])
    d["beam"]["damping_ratio"] = None
    d["beam"]["damping_ratio_higher"] = None
    import json

    skey = json.dumps(d, sort_keys=True, default=str)
    for (key, n), m in list(_MODELS.items()):
        if n != n_modes:
            continue
        d2 = json.loads(key)
        d2["beam"]["damping_ratio"] = None
        d2["beam"]["damping_ratio_higher"] = None
        if json.dumps(d2, sort_keys=True, default=str) == skey:
            out = copy.copy(m)
            out.rig = rig
            C = m.C.copy()
            w = m.beam.omega
            zeta = np.array([rig.damping_ratio(i) for i in range(n_modes)])
            for blk in (slice(1, 1 + n_modes), slice(1 + n_modes, 1 + 2 * n_modes)):
                C[blk, blk] = np.diag(2 * zeta * w)
            out.C = C
            return out
    return None


@dataclass(frozen=True, eq=False)
class ModelSpec:
    """The nominal model with optional departures (see the module docstring).

    ``rig_overrides`` are dotted-path overrides of the rig dict
    (:func:`hubbeam_ros.rig.params.with_overrides`).
    """

    base: Rig
    rig_overrides: tuple = ()
    friction: Any = None  # NominalFriction | SpringStiction; None: the rig's nominal law
    gain: float = 1.0  # torque per volt, relative to the datasheet
    deadzone: float = 0.0  # V
    delay: float = 0.0  # s
    strain_gain: float = 1.0
    psd_scale: float = 1.0  # 1 / cos(tilt)
    n_modes: int = 2
    label: str = "nominal"

    @property
    def rig(self) -> Rig:
        if not self.rig_overrides:
            return self.base
        return _rig_with(self.base, self.rig_overrides)

    @property
    def friction_law(self):
        return self.friction if self.friction is not None else NominalFriction.from_rig(self.rig)

    def key(self) -> tuple:
        """Hashable identity of the spec's physics."""
        f = self.friction
        fk = None if f is None else (type(f).__name__, tuple(sorted((k, v) for k, v in vars(f).items() if isinstance(v, (int, float)))))
        return (rig_key(self.base), self.rig_overrides, fk, self.gain, self.deadzone, self.delay, self.strain_gain, self.psd_scale, self.n_modes)

    def with_(self, **kw) -> "ModelSpec":
        return replace(self, **kw)

    # -- command transform ----------------------------------------------------------
    def motor_voltage(self, u: np.ndarray, dt: float) -> np.ndarray:
        """The voltage-equivalent drive over each step: amplifier limit, dead band,
        fractional delay (the held command seen ``delay`` late, averaged over the
        step), gain. Works on the last axis."""
        r = self.base
        v = np.clip(np.asarray(u, dtype=float), -r.v_max, r.v_max)
        if self.deadzone > 0:
            v = np.sign(v) * np.maximum(np.abs(v) - self.deadzone, 0.0)
        if self.delay > 0:
            d = self.delay / dt
            m = int(math.floor(d))
            f = d - m
            pad = np.concatenate([np.repeat(v[..., :1] * 0.0, m + 1, axis=-1), v], axis=-1)
            n = v.shape[-1]
            a = pad[..., 1 : 1 + n]  # v[k - m]
            b = pad[..., 0:n]  # v[k - m - 1]
            v = (1.0 - f) * a + f * b
        return v * self.gain

    def describe(self) -> dict:
        """Plain-data description (for JSON and ``--save-model``)."""
        f = self.friction_law
        if isinstance(f, SpringStiction):
            fr = {
                "law": "spring",
                "k_p": float(f.k_p),
                "breakaway": float(f.breakaway),
                "coulomb": float(f.coulomb),
                "viscous": float(f.viscous),
                "presliding": float(f.presliding),
                "damping": float(f.c_p),
                "damping_ratio": float(f.c_p / (2.0 * math.sqrt(f.k_p * hub_beam_model(self.rig, self.n_modes).J_total))),
            }
        else:
            fr = {"law": "nominal", "coulomb": float(f.coulomb), "viscous": float(f.viscous), "tanh_velocity": float(f.tanh_velocity)}
        return {
            "rig_overrides": {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.rig_overrides},
            "friction": fr,
            # the keys of hubbeam_ros.rig.plant.EFFECT_KEYS, so that a plant can be built from them
            "effects": {
                "motor_gain": float(self.gain),
                "deadzone": float(self.deadzone),
                "input_delay": float(self.delay),
                "strain_gain": float(self.strain_gain),
                "psd_tilt": float(math.acos(min(1.0, 1.0 / self.psd_scale))) if self.psd_scale >= 1.0 else 0.0,
            },
            "n_modes": self.n_modes,
            "line_of_sight": "first_order",
        }


_RIGS: dict[tuple, Rig] = {}


def _rig_with(base: Rig, overrides: tuple) -> Rig:
    k = (rig_key(base), overrides)
    r = _RIGS.get(k)
    if r is None:
        if len(_RIGS) > 256:
            _RIGS.clear()
        r = _RIGS[k] = load_rig(with_overrides(base.to_dict(), {a: (list(v) if isinstance(v, tuple) else v) for a, v in overrides}))
    return r


def nominal_spec(rig: Rig | None = None) -> ModelSpec:
    """The datasheet's nominal model."""
    return ModelSpec(base=rig if rig is not None else load_rig())


@dataclass
class LinearParts:
    """Discrete linear phases of one spec at period ``dt``.

    ``Phi``, ``Gu``, ``Gt``: sliding (free hub, the friction law's viscous part
    included in ``Phi``); ``Gu`` per volt of drive, ``Gt`` per N m of torque on
    the hub. ``PhiS``, ``GuS``, ``GtS``: stuck on the presliding spring (only
    for :class:`SpringStiction`). ``Cq``: output rows on the displacements,
    in :data:`CHANNELS` order (first-order line of sight, strain gain and PSD
    scale included).
    """

    model: HubBeamModel
    nd: int
    Phi: np.ndarray
    Gu: np.ndarray
    Gt: np.ndarray
    Cq: np.ndarray
    PhiS: np.ndarray | None = None
    GuS: np.ndarray | None = None
    GtS: np.ndarray | None = None
    extra: dict = field(default_factory=dict)


_PARTS: dict[tuple, LinearParts] = {}


def linear_parts(spec: ModelSpec, dt: float) -> LinearParts:
    """The :class:`LinearParts` of ``spec`` (cached per spec physics and period)."""
    k = (spec.key(), round(dt, 12))
    p = _PARTS.get(k)
    if p is None:
        if len(_PARTS) > 512:
            _PARTS.clear()
        p = _PARTS[k] = _linear_parts(spec, dt)
    return p


_DISCRETE: dict[tuple, tuple] = {}


def _discrete(spec: ModelSpec, dt: float) -> tuple:
    """(model, free-hub Ad, Bd, spring Ad, Bd or None): cached on what they depend on (the rig, its
    overrides, the modes, the viscous slope and the spring), so that the variants of a drive or sensor
    effect (gain, dead band, delay, strain gain, PSD scale) share one matrix exponential."""
    f = spec.friction_law
    spring = (f.k_p, f.c_p) if isinstance(f, SpringStiction) else None
    k = (rig_key(spec.base), spec.rig_overrides, spec.n_modes, float(f.viscous), spring, round(dt, 12))
    d = _DISCRETE.get(k)
    if d is None:
        if len(_DISCRETE) > 512:
            _DISCRETE.clear()
        m = hub_beam_model(spec.rig, spec.n_modes)
        lin = m.linear("free", viscous=float(f.viscous))
        Ad, Bd = zoh(lin.A, lin.B, dt)
        As = Bs = None
        if spring is not None:
            ls = m.linear("spring", k_spring=f.k_p, c_spring=f.c_p, viscous=0.0)
            As, Bs = zoh(ls.A, ls.B, dt)
        for a in (Ad, Bd, As, Bs):
            if a is not None:
                a.setflags(write=False)  # shared by every variant: never changed in place
        d = _DISCRETE[k] = (m, Ad, Bd, As, Bs)
    return d


def _linear_parts(spec: ModelSpec, dt: float) -> LinearParts:
    m, Ad, Bd, As, Bs = _discrete(spec, dt)
    Cq = m.Cq.copy()
    Cq[1:3] *= spec.strain_gain
    Cq[3] *= spec.psd_scale
    parts = LinearParts(model=m, nd=m.ndof, Phi=Ad, Gu=Bd[:, 0].copy(), Gt=Bd[:, 1].copy(), Cq=Cq)
    if As is not None:
        parts.PhiS, parts.GuS, parts.GtS = As, Bs[:, 0].copy(), Bs[:, 1].copy()
    return parts
