"""State estimates along a recording: a Kalman filter on the nominal model.

The multi-step-ahead predictions of :mod:`hubbeam_ros.gap.predict` start,
every ``N`` samples, from the state this filter estimates there (re-anchoring),
so that the hub's integrator cannot let drift swamp the gap.

The filter is the nominal model (2 modes per beam, the datasheet's sliding
friction evaluated at the estimated hub rate and held over each step) with two
steady-state gains, one with the PSD in range and one without. Besides the
estimate itself it returns, for the output-scaling candidates, the linear
contribution of the strain and PSD channels to it (the same gains applied to
those channels alone): an estimate made with strain readings scaled by ``1/s``
is then ``x + (1/s - 1) dx_strain``, without running the filter again.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..rig.params import Rig
from .model import ModelSpec, linear_parts, nominal_spec
from .recording import Recording

__all__ = ["KalmanEstimate", "kalman_estimate", "kalman_estimates", "channel_sigmas", "measurement_matrix"]


def channel_sigmas(rig: Rig) -> np.ndarray:
    """RMS of each channel's noise plus quantisation (datasheet), in :data:`CHANNELS` order.

    Encoder: one count / sqrt(12). Gauges: sqrt(noise^2 + LSB^2/12). PSD: same.
    """
    enc = rig.encoder_resolution / np.sqrt(12.0)
    st = rig.strain_lsb * np.sqrt(rig.strain_noise_lsb**2 + 1.0 / 12.0)
    psd = rig.psd_lsb * np.sqrt(rig.psd_noise_lsb**2 + 1.0 / 12.0)
    return np.array([enc, st, st, psd])


def measurement_matrix(rec: Recording) -> np.ndarray:
    """(n, 4) readings in :data:`CHANNELS` order; PSD NaN where out of range."""
    return np.column_stack([rec.encoder, rec.strain_a, rec.strain_b, np.where(rec.psd_valid, rec.psd_x, np.nan)])


@dataclass
class KalmanEstimate:
    """Filtered states along a recording (nominal 2-mode coordinates).

    ``x``: (n, ns) filtered state after the reading at each sample;
    ``dx_strain``, ``dx_psd``: (n, ns) the strain channels' and the PSD's
    linear contribution to ``x``; ``innovation_rms``: per channel, in units
    of the channel sigma.
    """

    x: np.ndarray
    dx_strain: np.ndarray
    dx_psd: np.ndarray
    innovation_rms: np.ndarray
    spec: ModelSpec
    disturbance: np.ndarray | None = None  # (n,) estimated unmodelled hub torque, N m


def _gain(Phi, G, C, Q, R) -> np.ndarray:
    """Steady-state Kalman gain (filter form), by the doubling algorithm on a
    measurement-normalised problem (the DARE solver is ill-conditioned here)."""
    s = np.sqrt(np.diag(R))
    Cn = C / s[:, None]
    Rn = R / np.outer(s, s)
    A = Phi.T.copy()
    Gm = Cn.T @ np.linalg.solve(Rn, Cn)
    H = Q.copy()
    n = A.shape[0]
    I = np.eye(n)
    for _ in range(60):  # structured doubling: P_k converges quadratically
        W = np.linalg.inv(I + Gm @ H)
        A1 = A @ W @ A
        G1 = Gm + A @ W @ Gm @ A.T
        H1 = H + A.T @ H @ W @ A
        done = np.linalg.norm(H1 - H) <= 1e-12 * np.linalg.norm(H1)
        A, Gm, H = A1, G1, H1
        if done:
            break
    P = 0.5 * (H + H.T)
    S = Cn @ P @ Cn.T + Rn
    return (P @ Cn.T @ np.linalg.inv(S)) / s[None, :]


def kalman_estimate(rec: Recording, rig: Rig, **kw) -> KalmanEstimate:
    """Run the nominal-model Kalman filter over ``rec`` (:func:`kalman_estimates` of one recording)."""
    return kalman_estimates([rec], rig, **kw)[0]


def kalman_estimates(
    recs: Sequence[Recording],
    rig: Rig,
    *,
    spec: ModelSpec | None = None,
    specs: Sequence[ModelSpec] | None = None,
    torque_sigma: float = 0.005,
    disturbance_sigma: float = 0.5,
    modal_sigma: float = 0.05,
    strain_model_lsb: float = 1.0,
    psd_model_lsb: float = 2.0,
) -> list[KalmanEstimate]:
    """Run the nominal-model Kalman filter over each of ``recs`` (of one length and sample time), side by
    side in one pass over the samples (the floor's twins), a compiled loop (:func:`hubbeam_ros.gap.kernels.kalman_pass`).

    The state is augmented with an unmodelled hub torque ``d`` (a random
    walk), so that the filter's hub rate does not lag when the rig's
    friction or drive differs from the model's (a stuck hub, another gain).

    Parameters
    ----------
    spec : ModelSpec, optional
        The filter's model for every recording (default: the nominal one).
    specs : sequence of ModelSpec, optional
        Instead of ``spec``, one model per recording (of one number of modes): one recording's
        filters for several rigs in the same pass (a structural variant scored from its own anchors).
    torque_sigma : float
        White process noise on the hub torque, N m.
    disturbance_sigma : float
        Random-walk intensity of the unmodelled torque, N m / sqrt(s).
    modal_sigma : float or sequence
        Process noise on each modal acceleration (one value, or one per mode), 1/s^2 in modal units.
    strain_model_lsb, psd_model_lsb : float
        Model error allowed on the gauges and the PSD (two-mode truncation),
        in LSB, added to the sensors' noise and quantisation.
    """
    recs = list(recs)
    if not recs or any(r.n != recs[0].n or r.dt != recs[0].dt for r in recs):
        raise ValueError("kalman_estimates needs recordings of one length and sample time")
    if specs is None:
        specs = [spec if spec is not None else nominal_spec(rig)] * len(recs)
    elif spec is not None or len(specs) != len(recs):
        raise ValueError("kalman_estimates: give spec, or one of specs per recording")
    specs = list(specs)
    dt = recs[0].dt
    sig = channel_sigmas(rig)
    Rd = np.diag(
        [
            sig[0] ** 2,
            sig[1] ** 2 + (strain_model_lsb * rig.strain_lsb) ** 2,
            sig[2] ** 2 + (strain_model_lsb * rig.strain_lsb) ** 2,
            sig[3] ** 2 + (psd_model_lsb * rig.psd_lsb) ** 2,
        ]
    )

    def matrices(sp: ModelSpec) -> dict:
        lp = linear_parts(sp, dt)
        nd, ns = lp.nd, 2 * lp.nd
        na = ns + 1
        Phi = np.zeros((na, na))
        Phi[:ns, :ns] = lp.Phi
        Phi[:ns, ns] = lp.Gt
        Phi[ns, ns] = 1.0
        C = np.hstack([lp.Cq, np.zeros((4, nd + 1))])
        # process noise: torque on the hub, forces on each modal coordinate (held over a step)
        Gm = np.zeros((na, nd))
        Gm[nd:ns, :] = lp.model.Minv * dt
        nm = (nd - 1) // 2
        ms = np.broadcast_to(np.asarray(modal_sigma, dtype=float), (nm,)) if np.ndim(modal_sigma) else np.full(nm, float(modal_sigma))
        Wd = np.diag(np.concatenate([[torque_sigma**2], ms**2, ms**2]))
        Q = Gm @ Wd @ Gm.T + 1e-18 * np.eye(na)
        Q[ns, ns] = disturbance_sigma**2 * dt
        K_all = _gain(Phi, None, C, Q, Rd)
        K_nop = _gain(Phi, None, C[:3], Q, Rd[:3, :3])
        f = sp.friction_law
        return {"nd": nd, "PhiT": Phi.T, "CaT": C.T, "KaT": K_all.T,
                "KnT": np.vstack([K_nop.T, np.zeros((1, na))]),  # the PSD's innovation weighs nothing without it
                "Gu": np.append(lp.Gu, 0.0), "Gt": np.append(lp.Gt, 0.0), "fc": f.coulomb, "vt": f.tanh_velocity}

    built: dict = {}
    for sp in specs:
        if sp.key() not in built:
            built[sp.key()] = matrices(sp)
    per = [built[sp.key()] for sp in specs]
    nd = per[0]["nd"]
    if any(m["nd"] != nd for m in per):
        raise ValueError("kalman_estimates: the models of one pass must have the same number of modes")
    ns, na = 2 * nd, 2 * nd + 1
    F, n = len(recs), recs[0].n
    # every matrix one per recording (a model's broadcast where they share one): the compiled pass indexes them
    PhiT, CaT, KaT, KnT, Gt = (np.ascontiguousarray(np.stack([m[k] for m in per]))
                               for k in ("PhiT", "CaT", "KaT", "KnT", "Gt"))
    Gu = np.stack([m["Gu"] for m in per])
    fc, vt = (np.array([m[k] for m in per], dtype=float) for k in ("fc", "vt"))
    Y = np.stack([measurement_matrix(r) for r in recs], axis=1)  # (n, F, 4)
    valid = np.stack([r.psd_valid for r in recs], axis=1)  # (n, F)
    Y[..., 3] = np.where(valid, Y[..., 3], 0.0)  # a PSD out of range is not read (its gain row is 0)
    u = np.stack([sp.motor_voltage(r.voltage, dt) for sp, r in zip(specs, recs)], axis=1)  # (n, F)
    # initial state: at rest, hub at the first readings (PSD if in range), beams straight
    Z = np.zeros((F, 3, na))  # rows: estimate, strain contribution, PSD contribution
    k0 = min(n, 20)
    for i in range(F):
        if valid[:k0, i].any():
            Z[i, 0, 0] = np.mean(Y[:k0, i, 3][valid[:k0, i]]) / (rig.D * specs[i].psd_scale)
        else:
            Z[i, 0, 0] = float(np.mean(Y[:k0, i, 0]))
    out = np.empty((n, F, 3, na))
    E0 = np.empty((n, F, 4))
    # the readings each row of Z answers (all four; the gauges'; the PSD's), and the drive's input, for
    # every sample at once: the compiled pass is left with the filter's own products
    Yr = np.zeros((n, F, 3, 4))
    Yr[:, :, 0] = Y
    Yr[:, :, 1, 1:3] = Y[..., 1:3]
    Yr[:, :, 2, 3] = Y[..., 3]
    UG = np.ascontiguousarray(u[..., None] * Gu)  # (n, F, na)
    from .kernels import kalman_pass

    kalman_pass(Z, Yr, CaT, KaT, KnT, PhiT, UG, Gt, fc, vt, np.ascontiguousarray(valid), nd, out, E0)
    # innovations: every sample for the encoder and the gauges, the PSD's where it was read
    seen = np.concatenate([np.ones((n, F, 3), dtype=bool), valid[:, :, None]], axis=2)
    innov = np.where(seen, E0 * E0, 0.0).sum(axis=0)  # (F, 4)
    count = seen.sum(axis=0)
    irms = np.sqrt(innov / np.maximum(count, 1)) / sig
    return [
        KalmanEstimate(
            x=out[:, i, 0, :ns].copy(),
            dx_strain=out[:, i, 1, :ns].copy(),
            dx_psd=out[:, i, 2, :ns].copy(),
            innovation_rms=irms[i],
            spec=specs[i],
            disturbance=out[:, i, 0, ns].copy(),
        )
        for i in range(F)
    ]
