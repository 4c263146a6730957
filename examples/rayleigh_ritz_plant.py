"""An example plant plug-in, written independently of hubbeam_ros's own physics.

It follows the plant plug-in contract of ``shared/contract/INTERFACES.md`` and
nothing else: ``FACTORY(rig: dict, seed: int)`` returns an object with
``reset(hub_angle)``, ``advance(voltage, dt)`` and ``outputs()``. Use it as a
template for a bridge to another simulator or to hardware:

    hubbeam sim --plant examples.rayleigh_ritz_plant:make_plant   (from the repo root)

Physics, deliberately simpler than the built-in stand-in: the hub plus one
Rayleigh-Ritz mode per beam (the static cantilever shape
``psi(x) = x^2 (3L - x) / (2 L^3)``, unit tip deflection), the DC motor, the
datasheet's sliding friction; fixed-step RK4 with 0.25 ms sub-steps.
It reads only the rig dict it is given.
"""

from __future__ import annotations

import math

import numpy as np


class RayleighRitzPlant:
    def __init__(self, rig: dict, seed: int) -> None:
        bm, hub, mot, fr, sen = rig["beam"], rig["hub"], rig["motor"], rig["friction"], rig["sensors"]
        L, b, h = bm["length"], bm["height"], bm["thickness"]
        EI = bm["youngs_modulus"] * b * h**3 / 12
        mu = bm["density"] * b * h
        r, md, xd = bm["clamp_radius"], bm["point_mass"], bm["point_mass_position"]
        xs, ws = np.polynomial.legendre.leggauss(60)
        x = 0.5 * L * (xs + 1)
        w = 0.5 * L * ws
        psi = x**2 * (3 * L - x) / (2 * L**3)
        psi_d = xd**2 * (3 * L - xd) / (2 * L**3)
        dpsi_d = xd * (2 * L - xd) * 3 / (2 * L**3)
        ddpsi = lambda s: 3 * (L - s) / L**3
        m_qq = mu * np.sum(w * psi**2) + md * psi_d**2
        k_qq = EI * np.sum(w * ddpsi(x) ** 2)
        g = mu * np.sum(w * (r + x) * psi) + md * (r + xd) * psi_d
        J = hub["inertia"] + 2 * (mu * np.sum(w * (r + x) ** 2) + md * (r + xd) ** 2)
        # symmetric motion only: q_A = q_B = q (the antisymmetric mode is not driven by the hub)
        self.M = np.array([[J, 2 * g], [2 * g, 2 * m_qq]])
        self.K = np.array([[0.0, 0.0], [0.0, 2 * k_qq]])
        zeta = bm["damping_ratio"][0]
        self.C = np.array([[fr["viscous"] + mot["torque_constant"] * mot["back_emf_constant"] / mot["resistance"], 0.0],
                           [0.0, 2 * zeta * math.sqrt(2 * k_qq * 2 * m_qq)]])
        self.Minv = np.linalg.inv(self.M)
        self.gain = mot["torque_constant"] / mot["resistance"]
        self.vmax = mot["voltage_limit"]
        self.fc, self.vt = fr["coulomb"], fr["tanh_velocity"]
        self.D, self.r, self.xd = sen["psd_distance"], r, xd
        self.psi_d, self.dpsi_d, self.strain_per_q = psi_d, dpsi_d, 0.5 * h * ddpsi(bm["gauge_position"])
        self.x = np.zeros(4)

    def reset(self, hub_angle: float) -> None:
        self.x = np.array([hub_angle, 0.0, 0.0, 0.0])

    def _f(self, x: np.ndarray, v: float) -> np.ndarray:
        q, qd = x[:2], x[2:]
        tau = self.gain * v - self.fc * math.tanh(qd[0] / self.vt)
        qdd = self.Minv @ (np.array([tau, 0.0]) - self.C @ qd - self.K @ q)
        return np.concatenate([qd, qdd])

    def advance(self, voltage: float, dt: float) -> None:
        v = max(-self.vmax, min(self.vmax, float(voltage)))
        n = max(1, int(math.ceil(dt / 2.5e-4)))
        h = dt / n
        x = self.x
        for _ in range(n):
            k1 = self._f(x, v)
            k2 = self._f(x + 0.5 * h * k1, v)
            k3 = self._f(x + 0.5 * h * k2, v)
            k4 = self._f(x + h * k3, v)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.x = x

    def outputs(self) -> dict:
        th, q = float(self.x[0]), float(self.x[1])
        spot = self.D * th + self.psi_d * q + (self.D - self.r - self.xd) * self.dpsi_d * q
        s = self.strain_per_q * q
        return {"hub_angle": th, "strain_a": s, "strain_b": s, "spot_x": spot, "spot_y": 0.0}


def make_plant(rig: dict, seed: int) -> RayleighRitzPlant:
    return RayleighRitzPlant(rig, seed)
