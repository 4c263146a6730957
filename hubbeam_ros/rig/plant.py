"""Simulation of the hub-beam plant with nonlinear hub friction.

:class:`HubBeamPlant` follows the plant plug-in contract
(``reset(hub_angle)``, ``advance(voltage, dt)``, ``outputs()``) and serves
three roles from one body of physics:

* the nominal model (2 modes per beam, the datasheet's sliding friction,
  first-order line of sight) for design and diagnosis;
* the nominal model plus a candidate effect (the diagnosis);
* the plant stand-in, the simulated "real rig" (more modes, a hysteretic
  presliding law, exact line-of-sight geometry and hidden effects):
  :func:`hubbeam_ros.rig.standin.make_standin`.

Integration. The linear part (beams, hub, back EMF) is advanced exactly by
its zero-order-hold transition matrices. Friction is handled by law:

* ``nominal``: its torque, evaluated at the start of each step and held
  (its steepest slope, ``Fc / v_t``, has a time constant of about 0.5 s on
  the hub inertia, 500 times the step);
* ``spring`` (stick-slip): exactly, phase by phase: each phase is linear
  (stuck: hub on the presliding spring about its anchor; sliding: Coulomb
  plus viscous), and the stick (velocity zero crossing) and break-away
  (spring torque reaching the break-away level) events are located inside
  the step by a binary search on the exact phase flow (dyadic sub-steps of
  the step, to h / 2^26), then the step continues in the new phase;
* ``lugre`` and ``maxwell``: sub-steps (default 0.2 ms) with the friction
  state advanced exactly for the held velocity.

Hidden actuator and sensor effects (all default off): ``motor_gain``
(amplifier gain factor), ``deadzone`` (V), ``input_delay`` (s, any length,
applied on the continuous time line), ``strain_gain`` (gauge factor error)
and ``psd_tilt`` (rad).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, Mapping

import numpy as np

from .friction import LuGre, MaxwellSlip, NominalFriction, SpringStiction
from .model import HubBeamModel, StepMatrices, zoh
from .params import Rig
from .sensors import spot_exact, spot_first_order

__all__ = ["HubBeamPlant", "EFFECT_KEYS", "simulate"]

#: Event times are located to h / 2^_EVENT_BITS inside a step (1.5e-11 s at 1 kHz).
_EVENT_BITS = 26

#: Actuator/sensor effects a plant can carry (hidden in the stand-in).
EFFECT_KEYS = ("motor_gain", "deadzone", "input_delay", "strain_gain", "psd_tilt")


class HubBeamPlant:
    """The hub-beam plant: linear flexible dynamics plus a hub friction law.

    Parameters
    ----------
    rig : Rig
    n_modes : int
        Cantilever modes per beam.
    friction : NominalFriction | SpringStiction | LuGre | MaxwellSlip, optional
        Default: the datasheet's nominal law.
    geometry : {'first_order', 'exact'}
        Line-of-sight formula for ``spot_x``.
    substep : float
        Sub-step for the hysteretic laws, s.
    effects : mapping, optional
        Values for :data:`EFFECT_KEYS`.
    model : HubBeamModel, optional
        Reuse an already built model (must match ``rig`` and ``n_modes``).
    """

    def __init__(
        self,
        rig: Rig,
        *,
        n_modes: int = 2,
        friction: Any = None,
        geometry: str = "first_order",
        substep: float = 2e-4,
        effects: Mapping[str, float] | None = None,
        model: HubBeamModel | None = None,
    ) -> None:
        self.rig = rig
        self.model = model if model is not None else HubBeamModel(rig, n_modes)
        self.friction = friction if friction is not None else NominalFriction.from_rig(rig)
        if geometry not in ("first_order", "exact"):
            raise ValueError("geometry must be 'first_order' or 'exact'")
        self.geometry = geometry
        self.substep = float(substep)
        eff = {k: 0.0 for k in EFFECT_KEYS}
        eff["motor_gain"] = 1.0
        eff["strain_gain"] = 1.0
        for k, v in (effects or {}).items():
            if k not in eff:
                raise ValueError(f"unknown plant effect {k!r}; known: {', '.join(EFFECT_KEYS)}")
            eff[k] = float(v)
        self.effects = eff
        m = self.model
        self.nd = m.ndof
        # rows on the displacements: theta, strain_a, strain_b, w_A(x_d), w_A'(x_d)
        n = m.n_modes
        rows = np.zeros((5, self.nd))
        rows[0, 0] = 1.0
        rows[1:3] = m.strain_rows * self.effects["strain_gain"]
        rows[3, 1 : 1 + n] = m.phi_d
        rows[4, 1 : 1 + n] = m.dphi_d
        self._out_rows = rows
        self._tilt_scale = 1.0 / math.cos(self.effects["psd_tilt"])
        self._lin_slide = m.linear("free", viscous=0.0)  # friction law adds its own viscous part
        self._cache: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self._lengths: dict[tuple, int] = {}  # step lengths met by _flow outside the cache, and how often
        self._steppers: dict[str, StepMatrices] = {}
        if isinstance(self.friction, SpringStiction):
            f = self.friction
            self._lin_stuck = m.linear("spring", k_spring=f.k_p, c_spring=f.c_p, viscous=0.0)
            self._lin_sliding = m.linear("free", viscous=f.viscous)
        self.reset(0.0)

    # -- contract ----------------------------------------------------------------
    def reset(self, hub_angle: float) -> None:
        """At rest at ``hub_angle`` (rad), beams straight, friction relaxed."""
        self.x = np.zeros(2 * self.nd)
        self.x[0] = float(hub_angle)
        self.t = 0.0
        self._queue: deque[tuple[float, float]] = deque()
        self._v_applied = 0.0
        self.stuck = True
        self.anchor = float(hub_angle)
        self.slide_dir = 0.0
        self.events = 0
        #: set to a list to record stick-slip events: (time, 'break'|'stick', spring torque or velocity)
        self.event_log: list[tuple[float, str, float]] | None = getattr(self, "event_log", None)
        if self.event_log is not None:
            self.event_log.clear()
        self._t_phase = 0.0
        if hasattr(self.friction, "reset"):
            self.friction.reset()

    def advance(self, voltage: float, dt: float) -> None:
        """Apply ``voltage`` (V, saturated at the amplifier) for ``dt`` seconds."""
        v = float(voltage)
        if not math.isfinite(v):
            raise ValueError(f"non-finite command voltage {voltage!r}")
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        v = max(-self.rig.v_max, min(self.rig.v_max, v))
        delay = self.effects["input_delay"]
        if delay <= 0.0:
            self._v_applied = v
            self._advance_const(dt)
            self.t += dt
            return
        self._queue.append((self.t + delay, v))
        t_end = self.t + dt
        while self._queue and self._queue[0][0] < t_end - 1e-12:
            t_sw, v_sw = self._queue.popleft()
            if t_sw > self.t + 1e-12:
                self._advance_const(t_sw - self.t)
                self.t = t_sw
            self._v_applied = v_sw
        if t_end > self.t + 1e-12:
            self._advance_const(t_end - self.t)
        self.t = t_end

    def kick(self, impulse: float) -> None:
        """A knock on the hub: an angular impulse of ``impulse`` N m s, as an instantaneous momentum change.

        The generalised velocities jump by ``M^-1 [impulse, 0, ...]`` (the hub's
        coordinate is the first); positions, friction state and time are kept.
        """
        imp = float(impulse)
        if not math.isfinite(imp):
            raise ValueError(f"non-finite impulse {impulse!r}")
        e = np.zeros(self.nd)
        e[0] = imp
        self.x[self.nd:] += np.linalg.solve(self.model.M, e)

    def outputs(self) -> dict[str, float]:
        """Noise-free physical values now (contract keys)."""
        theta, sa, sb, wd, dwd = (self._out_rows @ self.x[: self.nd]).tolist()
        if self.geometry == "exact":
            spot = float(spot_exact(self.rig, theta, wd, dwd, self.effects["psd_tilt"]))
        else:
            spot = (self.rig.D * theta + wd + (self.rig.D - self.rig.r_h - self.rig.x_d) * dwd) * self._tilt_scale
        return {"hub_angle": theta, "strain_a": sa, "strain_b": sb, "spot_x": spot, "spot_y": 0.0}

    def outputs_of_states(self, X: np.ndarray) -> dict[str, np.ndarray]:
        """Vectorised :meth:`outputs` over an array of states, shape (n, 2 ndof)."""
        Y = X[:, : self.nd] @ self._out_rows.T
        theta, sa, sb, wd, dwd = Y.T
        if self.geometry == "exact":
            spot = spot_exact(self.rig, theta, wd, dwd, self.effects["psd_tilt"])
        else:
            spot = spot_first_order(self.rig, theta, wd, dwd) * self._tilt_scale
        return {"hub_angle": theta, "strain_a": sa, "strain_b": sb, "spot_x": spot, "spot_y": np.zeros_like(theta)}

    # -- extras -------------------------------------------------------------------
    @property
    def hub_rate(self) -> float:
        return float(self.x[self.nd])

    def true_spot(self) -> float:
        """The true spot position (m) without sensor effects: what the specification scores."""
        q = self.x[: self.nd]
        wd, dwd, _, _ = self.model.tip_deflection(q)
        if self.geometry == "exact":
            return float(spot_exact(self.rig, q[0], wd, dwd))
        return float(spot_first_order(self.rig, q[0], wd, dwd))

    def is_stuck(self) -> bool:
        f = self.friction
        if isinstance(f, SpringStiction):
            return self.stuck
        if isinstance(f, (LuGre, MaxwellSlip)):
            return f.stuck(self.hub_rate)
        return False

    # -- integration -----------------------------------------------------------------
    def _motor_voltage(self) -> float:
        v = self._v_applied
        dz = self.effects["deadzone"]
        if dz > 0.0:
            v = math.copysign(max(abs(v) - dz, 0.0), v)
        return v * self.effects["motor_gain"]

    def _stepper(self, key: str, lin) -> StepMatrices:
        st = self._steppers.get(key)
        if st is None:
            st = self._steppers[key] = StepMatrices(lin.A, lin.B)
        return st

    def _mats(self, key: str, lin, h: float) -> tuple[np.ndarray, np.ndarray]:
        k = (key, round(h, 12))
        m = self._cache.get(k)
        if m is None:
            # the period: its exact exponential, once; any other length (a switch inside a period, a
            # timer's jitter): composed from cached flows at a constant cost (StepMatrices)
            m = zoh(lin.A, lin.B, h) if abs(h - self.rig.dt) < 1e-12 else self._stepper(key, lin)(h)
            if len(self._cache) > 64:
                self._cache.clear()
            self._cache[k] = m
        return m

    def _flow(self, key: str, lin, h: float, x: np.ndarray, u) -> np.ndarray:
        """The linear phase's exact flow over ``h`` from ``x`` under the held input ``u``: the period's
        (or any cached length's) matrices, else :meth:`StepMatrices.flow`, whose cost does not depend on
        ``h`` (a timer's jitter forms no matrix)."""
        k = (key, round(h, 12))
        m = self._cache.get(k)
        if m is None:
            # the period, or a length that keeps coming back (a plant stepped at another fixed rate):
            # its matrices, once; a timer's jittered lengths seldom repeat and take the flow
            seen = self._lengths[k] = self._lengths.get(k, 0) + 1
            if len(self._lengths) > 4096:
                self._lengths.clear()
            if seen >= 3 or abs(h - self.rig.dt) < 1e-12:
                m = self._mats(key, lin, h)
        if m is not None:
            return m[0] @ x + m[1] @ u
        return self._stepper(key, lin).flow(h, x, u)

    def _advance_const(self, h: float) -> None:
        f = self.friction
        v = self._motor_voltage()
        if isinstance(f, NominalFriction):
            w = self.x[self.nd]
            tau = f.coulomb * math.tanh(w / f.tanh_velocity) + f.viscous * w
            self.x = self._flow("slide", self._lin_slide, h, self.x, (v, -tau))
        elif isinstance(f, SpringStiction):
            self._advance_hybrid(v, h)
        else:
            # whole substeps of one length (the period divided evenly: cached matrices), then the rest
            # of a step that is not whole substeps (a timer's jitter) by one flow of its own length
            s0 = self.rig.dt / max(1, math.ceil(self.rig.dt / self.substep - 1e-9))
            n = int(h / s0 + 1e-9)
            r = h - n * s0
            if r <= 1e-9 * s0:
                r = 0.0
            nd = self.nd
            x = self.x
            if n:
                Phi, Gam = self._mats("slide", self._lin_slide, s0)
                g0, g1 = Gam[:, 0] * v, Gam[:, 1]
                for _ in range(n):
                    tau = f.step(float(x[nd]), s0)
                    x = Phi @ x + g0 - g1 * tau
            if r > 0.0:
                tau = f.step(float(x[nd]), r)
                x = self._stepper("slide", self._lin_slide).flow(r, x, (v, -tau))
            self.x = x

    # stick-slip with a presliding spring: exact phases with located events
    def _phase(self):
        f: SpringStiction = self.friction
        if self.stuck:
            return "stuck", self._lin_stuck, f.k_p * self.anchor
        return "sliding", self._lin_sliding, -self.slide_dir * f.coulomb

    def _event_value(self, x: np.ndarray) -> float:
        """Positive inside the current phase, crossing zero at its event."""
        f: SpringStiction = self.friction
        if self.stuck:
            return f.breakaway - f.k_p * abs(x[0] - self.anchor)
        return self.slide_dir * x[self.nd]

    def _advance_hybrid(self, v: float, h: float) -> None:
        # fast path: no event in this step
        f: SpringStiction = self.friction
        nd = self.nd
        if self.stuck:
            x1 = self._flow("stuck", self._lin_stuck, h, self.x, (v, f.k_p * self.anchor))
            if f.k_p * abs(x1[0] - self.anchor) < f.breakaway:
                self.x = x1
                return
        else:
            x1 = self._flow("sliding", self._lin_sliding, h, self.x, (v, -self.slide_dir * f.coulomb))
            if self.slide_dir * x1[nd] > 0.0:
                self.x = x1
                return
        # an event inside the step: locate it on a dyadic grid of the step (h / 2^K), by
        # stepping greedily with the largest dyadic sub-steps that do not cross the event
        # surface (a binary search, K transition products per event, no matrix exponential)
        K = _EVENT_BITS
        total = 1 << K
        pos = 0
        for _ in range(8):  # at most a few events per step
            key, lin, tau = self._phase()
            tab = self._dyadic(key, lin, h)
            u = (v, tau)
            x = self.x
            for k in range(K + 1):
                size = 1 << (K - k)
                if pos + size > total:
                    continue
                Phi, Gam = tab[k]
                xt = Phi @ x + Gam @ u
                if self._event_value(xt) > 0.0:
                    x, pos = xt, pos + size
            if pos >= total:
                self.x = x
                return
            # the event lies within the next tick: take it, then switch phase
            Phi, Gam = tab[K]
            x = Phi @ x + Gam @ u
            pos += 1
            self.x = x
            if self.event_log is not None:
                t_ev = self.t + h * pos / total
                if self.stuck:
                    self.event_log.append((t_ev, "break", f.k_p * (x[0] - self.anchor)))
                else:
                    self.event_log.append((t_ev, "stick", float(x[nd])))
            self._switch()
            if pos >= total:
                return
        # pathological chattering within one step: finish in the current phase
        key, lin, tau = self._phase()
        tab = self._dyadic(key, lin, h)
        rest = total - pos
        for k in range(K + 1):
            if rest & (1 << (K - k)):
                Phi, Gam = tab[k]
                self.x = Phi @ self.x + Gam @ (v, tau)

    def _dyadic(self, key: str, lin, h: float) -> list[tuple[np.ndarray, np.ndarray]]:
        """Transition matrices of a phase for sub-steps h / 2^k, k = 0..K (squared up from the finest)."""
        ck = (key + ":dyadic", round(h, 12))
        tab = self._cache.get(ck)
        if tab is None:
            n, m = lin.B.shape
            blk = np.zeros((n + m, n + m))
            blk[:n, :n] = lin.A
            blk[:n, n:] = lin.B
            import scipy.linalg as sla

            fine = h / (1 << _EVENT_BITS)
            E = sla.expm(blk * fine) if abs(h - self.rig.dt) < 1e-12 else self._stepper(key, lin).augmented(fine)
            mats = [E]
            for _ in range(_EVENT_BITS):
                E = E @ E
                mats.append(E)
            mats.reverse()  # mats[k] is the flow over h / 2^k
            tab = [(M[:n, :n].copy(), M[:n, n:].copy()) for M in mats]
            self._cache[ck] = tab
        return tab

    def _switch(self) -> None:
        f: SpringStiction = self.friction
        self.events += 1
        if self.stuck:
            # break away in the direction the spring is loaded
            d = self.x[0] - self.anchor
            self.slide_dir = math.copysign(1.0, d if d != 0 else self.x[self.nd])
            self.stuck = False
        else:
            self.stuck = True
            self.anchor = float(self.x[0])
            self.x[self.nd] = 0.0 if abs(self.x[self.nd]) < 1e-9 else self.x[self.nd]


def simulate(plant, voltages, dt: float, hub_angle: float | None = None, record_states: bool = False):
    """Run a plant open loop on a command sequence (one value per step of ``dt``).

    Returns a dict of arrays sampled at the *start* of each step, i.e. the
    sample the controller would see before applying that step's command,
    like the sensors at 1 kHz: ``t``, ``hub_angle``, ``strain_a``,
    ``strain_b``, ``spot_x``, ``spot_y``, ``hub_rate``, ``stuck`` (and
    ``states`` if asked). Works for any plug-in plant; a
    :class:`HubBeamPlant` is run without per-step output dictionaries.
    """
    v = np.asarray(voltages, dtype=float)
    n = len(v)
    if hub_angle is not None:
        plant.reset(hub_angle)
    if isinstance(plant, HubBeamPlant):
        X = np.empty((n, len(plant.x)))
        stuck = np.empty(n, dtype=bool)
        adv = plant.advance
        for k in range(n):
            X[k] = plant.x
            stuck[k] = plant.is_stuck()
            adv(v[k], dt)
        out = plant.outputs_of_states(X)
        out["hub_rate"] = X[:, plant.nd].copy()
        out["stuck"] = stuck
        if record_states:
            out["states"] = X
    else:
        keys = ("hub_angle", "strain_a", "strain_b", "spot_x", "spot_y")
        cols = {k: np.empty(n) for k in keys}
        for k in range(n):
            o = plant.outputs()
            for key in keys:
                cols[key][k] = o[key]
            plant.advance(v[k], dt)
        out = cols
    out["t"] = np.arange(n) * dt
    return out
