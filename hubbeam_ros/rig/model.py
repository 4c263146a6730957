"""Hub-beam dynamics from Lagrange's equations with assumed modes.

Generalised coordinates ``q = [theta, qA_1..qA_n, qB_1..qB_n]``: the hub angle
and ``n`` clamped-free modal coordinates per beam (the exact cantilever modes
with the diode / balance mass, :mod:`hubbeam_ros.rig.beam`). Both beams'
deflections are measured in the sense a positive hub rotation carries them.

Kinetic energy of each beam (the hub turns in the horizontal plane; rotary
inertia of the point masses and centrifugal stiffening are neglected)::

    T = 1/2 int mu ((r_h + x) theta' + w')^2 dx + 1/2 m_d ((r_h + x_d) theta' + w'(x_d))^2

gives the mass matrix ``M = [[J, g^T, g^T], [g, I, 0], [g, 0, I]]`` with the
total hub inertia ``J = J_h + 2 (int mu (r_h+x)^2 dx + m_d (r_h+x_d)^2)`` and
the coupling ``g_i = int mu (r_h+x) phi_i dx + m_d (r_h+x_d) phi_i(x_d)``.
Stiffness and damping are modal: ``diag(omega_i^2)``, ``diag(2 zeta_i omega_i)``.

The DC motor (inductance neglected) adds ``(K_t/R) V`` of torque and
``K_t K_b / R`` of viscous back-EMF damping on the hub. Friction is a torque
``tau_f`` opposing the hub, added by the friction laws of
:mod:`hubbeam_ros.rig.friction`.

Outputs (first-order line of sight, datasheet): hub angle, strain at each
root gauge ``(h/2) w''(x_g)``, spot position
``s = D theta + w_A(x_d) + (D - r_h - x_d) w_A'(x_d)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
import scipy.linalg as sla

from .beam import CantileverModes, cantilever_modes
from .params import Rig

__all__ = ["HubBeamModel", "StepMatrices", "Mode", "LinearModel", "HubCondition", "OUTPUTS", "INPUTS"]

HubCondition = Literal["free", "spring", "clamped"]

#: Output channel order of every linear model.
OUTPUTS = ("hub_angle", "strain_a", "strain_b", "spot_x")
#: Input order of every linear model: motor voltage, then an external torque on the hub.
INPUTS = ("voltage", "hub_torque")


@dataclass(frozen=True)
class Mode:
    """One oscillatory mode of a linear model."""

    hz: float  # damped natural frequency
    undamped_hz: float
    damping: float
    turns_hub: bool
    controllable: bool  # from the motor voltage (PBH test)
    observable: dict[str, bool]
    shape: np.ndarray  # normalised displacement part of the eigenvector (theta, qA..., qB...)

    def as_dict(self) -> dict:
        return {
            "hz": round(float(self.hz), 6),
            "undamped_hz": round(float(self.undamped_hz), 6),
            "damping_ratio": round(float(self.damping), 6),
            "turns_hub": bool(self.turns_hub),
            "controllable": bool(self.controllable),
            "observable": {k: bool(v) for k, v in self.observable.items()},
        }


@dataclass(frozen=True)
class LinearModel:
    """A continuous linear model ``x' = A x + B u``, ``y = C x + D u``.

    States are ``[q, q']`` of the retained coordinates; inputs :data:`INPUTS`;
    outputs :data:`OUTPUTS`. ``condition`` says how the hub is held.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    condition: str
    ndof: int

    def ss(self):
        """The python-control ``StateSpace`` of this model."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, inputs=list(INPUTS), outputs=list(OUTPUTS))

    def discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Exact zero-order-hold discretisation: ``(Ad, Bd)`` at period ``dt``."""
        return zoh(self.A, self.B, dt)

    def dss(self, dt: float):
        """The python-control discrete ``StateSpace`` (ZOH) at period ``dt``."""
        import control

        Ad, Bd = self.discretize(dt)
        return control.ss(Ad, Bd, self.C, self.D, dt, inputs=list(INPUTS), outputs=list(OUTPUTS))


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretisation via the block matrix exponential (Van Loan)."""
    n, m = B.shape
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = A * dt
    blk[:n, n:] = B * dt
    e = sla.expm(blk)
    return e[:n, :n], e[:n, n:]


#: :meth:`StepMatrices.flow` uses the modal form only when the eigenvectors' condition number is below this
#: (the stand-in's sliding hub: 480; its rounding error then stays near 1e-14 of the exponential's).
MODAL_MAX_COND = 1e6


class StepMatrices:
    """ZOH transition matrices of ``(A, B)`` for any step length, without a matrix exponential per length.

    A step of ``h`` is ``m`` whole quanta (``quantum``, 1 us) and a remainder
    ``delta < quantum``: the flow over ``m`` quanta is the product of the flows
    over the powers of two in ``m`` (each a matrix exponential computed once,
    on first use), the remainder a 4th-order Taylor series (the stand-in's fastest
    mode, 396 rad/s, turns by 4e-4 rad in a quantum; the 3rd order already
    agrees with :func:`zoh` to 1.2e-14). The flows of one LTI system commute, so the
    product is exact up to rounding (within 1e-13 of :func:`zoh` here, test_rig_plant.py); the
    cost is at most one small matrix product per bit of ``m`` (10 for 1 ms),
    whatever ``h`` is: a real timer's jitter no longer costs an exponential
    per tick. :meth:`flow` applies the flow of any length to a state without
    forming a matrix (the modal form), cheaper still.
    """

    def __init__(self, A: np.ndarray, B: np.ndarray, quantum: float = 1e-6) -> None:
        n, m = B.shape
        self.n = n
        self.quantum = float(quantum)
        self._M = np.zeros((n + m, n + m))
        self._M[:n, :n] = A
        self._M[:n, n:] = B
        self._pow: list[np.ndarray] = []  # _pow[k]: the augmented flow over 2^k quanta
        self._eye = np.eye(n + m)
        self._A, self._B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
        self._modal: tuple | None | bool = False  # False: not tried yet; None: A is not safely diagonalisable

    def _power(self, k: int) -> np.ndarray:
        while len(self._pow) <= k:
            self._pow.append(sla.expm(self._M * (self.quantum * (1 << len(self._pow)))))
        return self._pow[k]

    def _modal_form(self):
        """``A = V diag(lam) V^-1`` when that is safe (distinct eigenvalues, V well conditioned), else None."""
        if self._modal is False:
            self._modal = None
            lam, V = np.linalg.eig(self._A)
            if np.linalg.cond(V) < MODAL_MAX_COND:
                Vi = np.linalg.inv(V)
                scale = max(float(np.abs(self._A).max()), 1e-300)
                if np.abs((V * lam) @ Vi - self._A).max() <= 1e-10 * scale:
                    # an exact zero eigenvalue (a free rigid mode) as 1e-200: exp(z) is then 1 and
                    # expm1(z) / lam is h to the last bit, with no branch per step
                    lam = np.where(lam == 0.0, 1e-200, lam)
                    self._modal = (lam, V, Vi, Vi @ self._B, 1.0 / lam)
        return self._modal

    def flow(self, h: float, x: np.ndarray, u) -> np.ndarray:
        """``Phi(h) x + Gamma(h) u`` without forming the matrices: a constant handful of vector operations.

        In modal coordinates when ``A`` is diagonalisable (``exp(lam h)`` per mode, the input through
        ``(exp(lam h) - 1) / lam``, ``h`` for a zero eigenvalue); otherwise through :meth:`augmented`.
        """
        if not h > 0:
            raise ValueError(f"step length must be positive, got {h}")
        md = self._modal_form()
        if md is None:
            E = self.augmented(h)
            n = self.n
            return E[:n, :n] @ x + E[:n, n:] @ np.asarray(u, dtype=float)
        lam, V, Vi, ViB, inv_lam = md
        z = lam * h
        w = np.exp(z) * (Vi @ x) + (np.expm1(z) * inv_lam) * (ViB @ np.asarray(u, dtype=float))
        return (V @ w).real

    def __call__(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        E = self.augmented(h)
        n = self.n
        return E[:n, :n].copy(), E[:n, n:].copy()

    def augmented(self, h: float) -> np.ndarray:
        """The flow over ``h`` of the augmented system ``[[A, B], [0, 0]]`` (``[[Phi, Gamma], [0, I]]``)."""
        if not h > 0:
            raise ValueError(f"step length must be positive, got {h}")
        m = int(h / self.quantum)
        delta = h - m * self.quantum
        if delta < 0:  # h / quantum rounded up
            m -= 1
            delta += self.quantum
        X = self._M * delta  # delta < 1 us: the 4th-order series (Horner) is exact to rounding here
        I = self._eye
        E = I + X * 0.25
        for j in (3.0, 2.0, 1.0):
            E = I + (X @ E) * (1.0 / j)
        k = 0
        while m:
            if m & 1:
                E = E @ self._power(k)
            m >>= 1
            k += 1
        return E


class HubBeamModel:
    """The hub with two flexible beams, ``n_modes`` assumed modes per beam.

    Parameters
    ----------
    rig : Rig
        Rig parameters (:func:`hubbeam_ros.rig.params.load_rig`).
    n_modes : int
        Cantilever modes per beam. The nominal model uses 2 (datasheet); the
        plant stand-in uses more, so that a truncation gap exists.
    beam_b_stiffness : float
        Beam B's bending stiffness ``EI`` as a factor of beam A's (the
        datasheet's rig: 1, two identical beams). A uniform cantilever's mode
        shapes do not depend on ``EI`` (with the masses unchanged): beam B
        keeps A's shapes, its modal frequencies scale by ``sqrt(factor)`` at
        the same damping ratios. An asymmetric rig's motor then also drives
        the modes in which the beams bend oppositely.
    """

    def __init__(self, rig: Rig, n_modes: int = 2, beam_b_stiffness: float = 1.0) -> None:
        if n_modes < 1:
            raise ValueError("n_modes must be >= 1")
        if not (0.5 <= float(beam_b_stiffness) <= 2.0):
            raise ValueError(f"beam_b_stiffness {beam_b_stiffness!r} must lie in [0.5, 2] (a factor on beam A's EI)")
        self.beam_b_stiffness = float(beam_b_stiffness)
        self.rig = rig
        self.n_modes = n_modes
        self.beam: CantileverModes = cantilever_modes(rig.L, rig.EI, rig.mu, rig.m_d, rig.x_d, n_modes)
        r = rig
        n = n_modes
        self.ndof = 1 + 2 * n
        xs_int = self.beam.integral  # int mu (r_h + x)^p phi dx
        g = xs_int(1, r.r_h) + r.m_d * (r.r_h + r.x_d) * self.beam.shape(r.x_d)
        # rigid inertia of one beam about the hub axis
        Lb = r.L
        j_beam = r.mu * (((r.r_h + Lb) ** 3 - r.r_h**3) / 3.0) + r.m_d * (r.r_h + r.x_d) ** 2
        self.J_total = r.J_h + 2.0 * j_beam
        self.coupling = g
        M = np.eye(self.ndof)
        M[0, 0] = self.J_total
        M[0, 1 : 1 + n] = g
        M[1 : 1 + n, 0] = g
        M[0, 1 + n :] = g
        M[1 + n :, 0] = g
        w = self.beam.omega
        zeta = np.array([r.damping_ratio(i) for i in range(n)])
        K = np.zeros((self.ndof, self.ndof))
        C = np.zeros((self.ndof, self.ndof))
        for blk, s in ((slice(1, 1 + n), 1.0), (slice(1 + n, 1 + 2 * n), self.beam_b_stiffness)):
            K[blk, blk] = np.diag(s * w**2)
            C[blk, blk] = np.diag(2 * zeta * np.sqrt(s) * w)
        C[0, 0] = r.viscous + r.back_emf_damping  # viscous bearing + back EMF
        self.M, self.K, self.C = M, K, C
        self.Minv = np.linalg.inv(M)
        # generalised force directions
        self.f_torque = np.zeros(self.ndof)
        self.f_torque[0] = 1.0
        # output rows on the displacement coordinates
        phi_d = self.beam.shape(r.x_d)
        dphi_d = self.beam.shape(r.x_d, 1)
        ddphi_g = self.beam.shape(r.x_g, 2)
        self.phi_d, self.dphi_d, self.ddphi_g = phi_d, dphi_d, ddphi_g
        Cq = np.zeros((4, self.ndof))
        Cq[0, 0] = 1.0
        Cq[1, 1 : 1 + n] = 0.5 * r.h * ddphi_g
        Cq[2, 1 + n :] = 0.5 * r.h * ddphi_g
        Cq[3, 0] = r.D
        Cq[3, 1 : 1 + n] = phi_d + (r.D - r.r_h - r.x_d) * dphi_d
        self.Cq = Cq

    # -- state-space -----------------------------------------------------------
    @property
    def nstate(self) -> int:
        return 2 * self.ndof

    def linear(
        self,
        condition: HubCondition = "free",
        *,
        k_spring: float | None = None,
        c_spring: float | None = None,
        friction_slope: float = 0.0,
        viscous: float | None = None,
    ) -> LinearModel:
        """A linear model with the hub free, on its presliding spring, or clamped.

        Parameters
        ----------
        condition : {'free', 'spring', 'clamped'}
        k_spring : float, optional
            Presliding stiffness, N m/rad (``'spring'``); default the rig's nominal.
        c_spring : float, optional
            Presliding damping, N m s/rad; default from the rig's presliding
            damping ratio on the total hub inertia.
        friction_slope : float
            Extra viscous slope on the hub (e.g. the nominal law's low-speed
            slope ``coulomb / tanh_velocity``), N m s/rad (``'free'``).
        viscous : float, optional
            Replace the bearing's viscous coefficient.
        """
        r = self.rig
        M, K, C = self.M.copy(), self.K.copy(), self.C.copy()
        if viscous is not None:
            C[0, 0] = viscous + r.back_emf_damping
        if condition == "free":
            C[0, 0] += friction_slope
        elif condition == "spring":
            k = r.presliding_stiffness if k_spring is None else float(k_spring)
            c = self.presliding_damping(k) if c_spring is None else float(c_spring)
            K[0, 0] += k
            C[0, 0] += c
        elif condition == "clamped":
            keep = np.arange(1, self.ndof)
            M, K, C = M[np.ix_(keep, keep)], K[np.ix_(keep, keep)], C[np.ix_(keep, keep)]
        else:
            raise ValueError(f"condition must be 'free', 'spring' or 'clamped', not {condition!r}")
        nd = M.shape[0]
        Minv = np.linalg.inv(M)
        F = np.zeros((nd, 2))
        if condition != "clamped":
            F[0, 0] = r.motor_gain
            F[0, 1] = 1.0
            Cq = self.Cq
        else:
            Cq = self.Cq[:, 1:]
        A = np.block([[np.zeros((nd, nd)), np.eye(nd)], [-Minv @ K, -Minv @ C]])
        B = np.vstack([np.zeros((nd, 2)), Minv @ F])
        Cy = np.hstack([Cq, np.zeros((4, nd))])
        return LinearModel(A, B, Cy, np.zeros((4, 2)), condition, nd)

    def presliding_damping(self, k_spring: float) -> float:
        """Damping of the presliding spring from the rig's damping ratio on the hub inertia."""
        return 2.0 * self.rig.presliding_damping_ratio * np.sqrt(k_spring * self.J_total)

    # -- modes -----------------------------------------------------------------
    def modes(self, condition: HubCondition = "free", **kw) -> list[Mode]:
        """Oscillatory modes of a linear model, lowest first.

        ``turns_hub`` is true when the hub angle's share of the mode's
        displacement (in kinetic-energy-weighted terms) is not negligible;
        ``controllable`` is the PBH test from the motor voltage, relative to
        the largest modal input; ``observable`` the same for each output.
        """
        lm = self.linear(condition, **kw)
        lam, V = np.linalg.eig(lm.A)
        W = np.linalg.inv(V)  # rows: left eigenvectors, W V = I
        nd = lm.ndof
        # scale-free PBH measures: |w_i B| |C v_i| relative to modal size
        b_mod = np.abs(W @ lm.B[:, 0]) * np.linalg.norm(V, axis=0)
        c_mod = {name: np.abs(lm.C[j] @ V) / np.linalg.norm(V, axis=0) for j, name in enumerate(OUTPUTS)}
        out: list[Mode] = []
        osc = [i for i in range(len(lam)) if lam[i].imag > 1e-9]
        if not osc:
            return out
        bmax = max(b_mod[i] for i in osc)
        cmax = {k: max(v[i] for i in osc) for k, v in c_mod.items()}
        Mfull = self.M if condition != "clamped" else self.M[1:, 1:]
        for i in osc:
            v = V[:nd, i]
            # kinetic share of the hub in the mode
            vr = np.real(v * np.exp(-1j * np.angle(v[np.argmax(np.abs(v))])))
            energy = vr @ Mfull @ vr
            hub_share = 0.0
            if condition != "clamped":
                hub_share = (self.J_total * vr[0] ** 2) / energy if energy > 0 else 0.0
            wn = abs(lam[i])
            out.append(
                Mode(
                    hz=lam[i].imag / (2 * np.pi),
                    undamped_hz=wn / (2 * np.pi),
                    damping=-lam[i].real / wn,
                    turns_hub=bool(hub_share > 1e-6),
                    controllable=bool(b_mod[i] > 1e-6 * bmax),
                    observable={k: bool(c_mod[k][i] > 1e-6 * cmax[k]) if cmax[k] > 0 else False for k in c_mod},
                    shape=vr / np.max(np.abs(vr)),
                )
            )
        out.sort(key=lambda m: m.hz)
        return out

    # -- helpers for simulators --------------------------------------------------
    @cached_property
    def strain_rows(self) -> np.ndarray:
        """Rows (2, ndof) mapping displacements to strain_a, strain_b."""
        return self.Cq[1:3]

    def deflection_from_strain(self, strain: float, x: float) -> tuple[float, float]:
        """Quasi-static estimate of a beam's deflection and slope at ``x`` from its root strain.

        Assumes the beam bends in its first mode (the mode that dominates the
        static and low-frequency shape): ``q_1 = strain / ((h/2) phi_1''(x_g))``,
        ``w(x) = phi_1(x) q_1``. For display (TF frames), not for control.
        """
        q1 = strain / (0.5 * self.rig.h * self.ddphi_g[0])
        return float(self.beam.shape(x)[0] * q1), float(self.beam.shape(x, 1)[0] * q1)

    def tip_deflection(self, q: np.ndarray) -> tuple[float, float, float, float]:
        """(w_A(x_d), w_A'(x_d), w_B(x_d), w_B'(x_d)) from the displacement vector."""
        n = self.n_modes
        qa, qb = q[1 : 1 + n], q[1 + n : 1 + 2 * n]
        return (
            float(self.phi_d @ qa),
            float(self.dphi_d @ qa),
            float(self.phi_d @ qb),
            float(self.dphi_d @ qb),
        )
