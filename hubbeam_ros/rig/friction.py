"""Friction laws on the hub bearing, each a separate, tested piece.

* :class:`NominalFriction` - the datasheet's law, sliding at every speed:
  ``tau = Fc tanh(omega / v_t) + b omega``.
* :class:`SpringStiction` - stick-slip with a presliding spring: while stuck
  the hub sits on a linear torsional spring ``k_p`` (with damping ``c_p``)
  anchored where it stuck; it breaks away when the spring torque exceeds the
  break-away torque ``tau_s``, then slides with Coulomb plus viscous friction
  until its velocity returns to zero, where it sticks again. Piecewise linear:
  simulated exactly, phase by phase, with located events
  (:class:`hubbeam_ros.rig.plant.HubBeamPlant`).
* :class:`LuGre` - the LuGre bristle model (Canudas de Wit et al., 1995):
  hysteretic presliding with Stribeck break-away, richer than the spring.
* :class:`MaxwellSlip` - a generalised Maxwell-slip model (Lampaert,
  Al-Bender, Swevers 2003): parallel elasto-slide elements give hysteresis
  with non-local memory in presliding, with Stribeck-scheduled slip limits.

The hysteretic laws are the plant stand-in's; the spring model is the design
model and the diagnosis candidate, so that the stand-in's stiction is never
the candidate's own code.

Sign convention: the returned torque *opposes* the hub: it is subtracted from
the drive torque.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .params import Rig

__all__ = ["NominalFriction", "SpringStiction", "LuGre", "MaxwellSlip", "friction_from_spec"]


@dataclass(frozen=True)
class NominalFriction:
    """``tau = coulomb * tanh(omega / tanh_velocity) + viscous * omega`` (N m)."""

    coulomb: float
    viscous: float
    tanh_velocity: float = 0.05
    kind: str = field(default="nominal", init=False)

    @classmethod
    def from_rig(cls, rig: Rig) -> "NominalFriction":
        return cls(rig.coulomb, rig.viscous, rig.tanh_velocity)

    def torque(self, omega: float) -> float:
        return self.coulomb * math.tanh(omega / self.tanh_velocity) + self.viscous * omega

    @property
    def low_speed_slope(self) -> float:
        """d tau / d omega at omega = 0, N m s/rad."""
        return self.coulomb / self.tanh_velocity + self.viscous


@dataclass(frozen=True)
class SpringStiction:
    """Stick-slip friction with a linear presliding spring.

    Parameters
    ----------
    k_p : float
        Presliding stiffness, N m/rad.
    breakaway : float
        Break-away torque: the spring torque at which a stuck hub slips, N m.
    coulomb, viscous : float
        Sliding friction ``coulomb * sign(omega) + viscous * omega``.
    c_p : float
        Presliding damping, N m s/rad.
    """

    k_p: float
    breakaway: float
    coulomb: float
    viscous: float
    c_p: float = 0.0
    kind: str = field(default="spring", init=False)

    def __post_init__(self) -> None:
        if not (self.k_p > 0 and self.breakaway > 0):
            raise ValueError("SpringStiction needs k_p > 0 and breakaway > 0")
        if self.coulomb > self.breakaway:
            raise ValueError(
                f"Coulomb level {self.coulomb} above break-away {self.breakaway}: a hub that sticks"
                " must need more torque to break away than to keep sliding"
            )

    @classmethod
    def from_rig(cls, rig: Rig, J_total: float, *, k_p: float | None = None, breakaway: float | None = None) -> "SpringStiction":
        k = rig.presliding_stiffness if k_p is None else k_p
        tau_s = rig.breakaway_torque if breakaway is None else breakaway
        c = 2.0 * rig.presliding_damping_ratio * math.sqrt(k * J_total)
        return cls(k, tau_s, rig.coulomb, rig.viscous, c)

    @property
    def presliding(self) -> float:
        """Presliding angle at break-away, rad."""
        return self.breakaway / self.k_p


class LuGre:
    """LuGre friction: ``tau = s0 z + s1 dz/dt + s2 omega``,
    ``dz/dt = omega - s0 |omega| z / g(omega)``,
    ``g(omega) = Fc + (Fs - Fc) exp(-(omega/vs)^2)``.

    ``z`` (rad) is the mean bristle deflection; the presliding stiffness is
    ``s0`` and break-away happens near ``Fs``. Integrated with the velocity
    held over a sub-step, ``z`` exactly (an exponential approach), so that the
    stiff sliding regime is stable.
    """

    kind = "lugre"

    def __init__(self, sigma0: float, sigma1: float, sigma2: float, coulomb: float, static: float, v_stribeck: float) -> None:
        if not (sigma0 > 0 and static >= coulomb > 0 and v_stribeck > 0):
            raise ValueError("LuGre needs sigma0 > 0, static >= coulomb > 0, v_stribeck > 0")
        self.s0, self.s1, self.s2 = float(sigma0), float(sigma1), float(sigma2)
        self.fc, self.fs, self.vs = float(coulomb), float(static), float(v_stribeck)
        self.z = 0.0
        self._zdot = 0.0

    def reset(self) -> None:
        self.z = 0.0
        self._zdot = 0.0

    def g(self, v: float) -> float:
        return self.fc + (self.fs - self.fc) * math.exp(-((v / self.vs) ** 2))

    def step(self, v: float, h: float) -> float:
        """Advance the bristle state over ``h`` at hub velocity ``v``; return the mean torque."""
        z0 = self.z
        a = self.s0 * abs(v) / self.g(v)
        if a * h < 1e-6:
            z1 = z0 + h * (v - a * z0)
        else:
            zss = v / a
            z1 = zss + (z0 - zss) * math.exp(-a * h)
        self.z = z1
        zdot = (z1 - z0) / h
        self._zdot = zdot
        return self.s0 * 0.5 * (z0 + z1) + self.s1 * zdot + self.s2 * v

    def torque_now(self, v: float) -> float:
        return self.s0 * self.z + self.s1 * self._zdot + self.s2 * v

    @property
    def presliding(self) -> float:
        return self.fs / self.s0

    def stuck(self, v: float) -> bool:
        """Presliding regime: the bristles carry the load well below their slip limit."""
        return abs(self.s0 * self.z) < 0.98 * self.g(v) and abs(v) < self.vs


class MaxwellSlip:
    """Generalised Maxwell-slip friction: ``N`` parallel elasto-slide elements.

    Element ``i`` has stiffness ``k_i`` and a slip limit ``w_i s(omega)`` with
    ``s(omega) = (Fc + (Fs - Fc) exp(-(omega/vs)^2)) / Fs`` (the Stribeck
    curve, normalised); its force ``F_i`` follows the hub elastically until it
    reaches its limit, then slides. The total is ``sum F_i + s2 omega``: at
    rest the presliding curve is hysteretic with non-local memory, break-away
    is ``Fs = sum w_i`` and sliding friction ``Fc``.
    """

    kind = "maxwell"

    def __init__(self, stiffness: np.ndarray, limits: np.ndarray, sigma2: float, coulomb: float, static: float, v_stribeck: float, damping: float = 0.0) -> None:
        self.k = np.asarray(stiffness, dtype=float)
        self.w = np.asarray(limits, dtype=float)
        if self.k.shape != self.w.shape or (self.k <= 0).any() or (self.w <= 0).any():
            raise ValueError("MaxwellSlip needs positive stiffness and limits of equal length")
        self.s2, self.fc, self.fs, self.vs = float(sigma2), float(coulomb), float(static), float(v_stribeck)
        self.damping = float(damping)
        self.F = np.zeros_like(self.k)

    @classmethod
    def uniform(cls, n: int, k_total: float, static: float, coulomb: float, sigma2: float, v_stribeck: float, damping: float = 0.0) -> "MaxwellSlip":
        """Elements whose slip deflections spread from 0.2 to 1.8 of the mean (a smooth presliding curve)."""
        frac = np.linspace(0.2, 1.8, n)  # relative slip deflection of each element
        w = np.full(n, static / n)
        # choose k_i so that sum k_i = k_total with deflection w_i / k_i proportional to frac
        k = w / frac
        k *= k_total / k.sum()
        return cls(k, w, sigma2, coulomb, static, v_stribeck, damping)

    def reset(self) -> None:
        self.F[:] = 0.0

    def step(self, v: float, h: float) -> float:
        s = (self.fc + (self.fs - self.fc) * math.exp(-((v / self.vs) ** 2))) / self.fs
        lim = self.w * s
        F0 = self.F.sum()
        self.F = np.clip(self.F + self.k * (v * h), -lim, lim)
        F1 = self.F.sum()
        return 0.5 * (F0 + F1) + self.s2 * v + self.damping * v * (abs(F1) < 0.98 * lim.sum())

    @property
    def presliding(self) -> float:
        return self.fs / self.k.sum()

    def stuck(self, v: float) -> bool:
        return abs(self.F.sum()) < 0.98 * self.fs and abs(v) < self.vs


def friction_from_spec(spec: dict, rig: Rig, J_total: float):
    """Build a friction law from a small spec dict (``{'law': 'lugre', ...}``).

    Keys by law: ``nominal`` (coulomb, viscous, tanh_velocity); ``spring``
    (k_p or presliding, breakaway or breakaway_ratio, coulomb, viscous,
    damping_ratio); ``lugre`` and ``maxwell`` (breakaway_ratio, presliding,
    coulomb, viscous, v_stribeck, damping_ratio, elements). Missing values
    come from the rig.
    """
    law = spec.get("law", "nominal")
    fc = float(spec.get("coulomb", rig.coulomb))
    b = float(spec.get("viscous", rig.viscous))
    if law == "nominal":
        return NominalFriction(fc, b, float(spec.get("tanh_velocity", rig.tanh_velocity)))
    ratio = float(spec.get("breakaway_ratio", rig.breakaway_ratio))
    tau_s = float(spec.get("breakaway", ratio * fc))
    pres = float(spec.get("presliding", rig.presliding))
    k = float(spec.get("k_p", tau_s / pres))
    zeta = float(spec.get("damping_ratio", rig.presliding_damping_ratio))
    c = 2.0 * zeta * math.sqrt(k * J_total)
    if law == "spring":
        return SpringStiction(k, tau_s, fc, b, c)
    vs = float(spec.get("v_stribeck", 1e-3))
    if law == "lugre":
        return LuGre(k, c, b, fc, tau_s, vs)
    if law == "maxwell":
        return MaxwellSlip.uniform(int(spec.get("elements", 8)), k, tau_s, fc, b, vs, damping=c)
    raise ValueError(f"unknown friction law {law!r}; use nominal, spring, lugre or maxwell")
