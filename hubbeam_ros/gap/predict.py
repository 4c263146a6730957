"""Multi-step-ahead predictions of model variants, many at once.

Every ``N`` samples the state is re-anchored to the Kalman estimate
(:mod:`hubbeam_ros.gap.estimator`) and each model variant predicts the next
``N`` samples from there, open loop on the recorded command. The segments are
independent, so all segments of all variants of one call are simulated
together, in one compiled loop (:mod:`hubbeam_ros.gap.kernels`) whose
innermost level runs over the segments; its cost grows with variants x
segments x samples x states squared.

Friction per variant: the nominal sliding law (Coulomb ``tanh`` part
evaluated at the step's start and held, viscous part exact in the transition
matrix), or :class:`~hubbeam_ros.rig.friction.SpringStiction` simulated phase
by phase at the sample period: both linear phases (stuck on the presliding
spring, sliding) are advanced exactly, break-away and sticking are detected
at the end of each step (the hub's velocity is zeroed when it sticks).

:func:`free_run` is the plain simulation of one variant over a whole
recording from one initial state (the drift-prone comparison).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..rig.friction import SpringStiction
from .estimator import KalmanEstimate
from .model import ModelSpec, linear_parts, nominal_spec
from .recording import Recording

__all__ = ["Segments", "make_segments", "anchor_states", "predict", "free_run", "STICK_RATE"]

#: A hub slower than this at an anchor (rad/s) starts a stick-slip variant stuck.
STICK_RATE = 2e-3


@dataclass(frozen=True)
class Segments:
    """Anchor samples ``starts`` and horizon ``N``: segment ``s`` predicts samples
    ``starts[s] + 1 .. starts[s] + N``."""

    starts: np.ndarray
    N: int

    @property
    def S(self) -> int:
        return len(self.starts)

    def sample_index(self) -> np.ndarray:
        """(S, N) sample numbers predicted by each segment."""
        return self.starts[:, None] + 1 + np.arange(self.N)[None, :]

    def subset(self, which) -> "Segments":
        return Segments(self.starts[np.asarray(which)], self.N)


def make_segments(n: int, N: int, skip: int = 0) -> Segments:
    """Back-to-back segments of ``N`` samples over ``n`` samples (after ``skip``)."""
    N = int(min(N, n - 2 - skip))
    starts = np.arange(skip, n - N - 1, N, dtype=np.int64)
    return Segments(starts, N)


def _basis_map(spec: ModelSpec, nominal: ModelSpec, dt: float) -> np.ndarray | None:
    """Map nominal modal coordinates to ``spec``'s when its mode shapes differ
    (another tip mass): per beam, match the gauge strain and the line-of-sight
    deflection ``w + (D - r_h - x_d) w'`` at the diode. None if identical."""
    if all(k != "beam.point_mass" for k, _ in spec.rig_overrides + nominal.rig_overrides):
        return None
    m0 = linear_parts(nominal, dt).model
    m1 = linear_parts(spec, dt).model
    n = m0.n_modes
    if m1.n_modes != n or n != 2:
        return None
    R0 = np.vstack([m0.Cq[1, 1 : 1 + n], m0.Cq[3, 1 : 1 + n]])
    R1 = np.vstack([m1.Cq[1, 1 : 1 + n], m1.Cq[3, 1 : 1 + n]])
    Tb = np.linalg.solve(R1, R0)
    nd = m0.ndof
    T = np.eye(nd)
    T[1 : 1 + n, 1 : 1 + n] = Tb
    T[1 + n :, 1 + n :] = Tb
    return np.block([[T, np.zeros((nd, nd))], [np.zeros((nd, nd)), T]])


def anchor_states(spec: ModelSpec, est: KalmanEstimate, starts: np.ndarray, dt: float) -> np.ndarray:
    """(S, ns) initial states of ``spec`` at the anchors, from the nominal estimate
    """
    x = est.x[starts].copy()
    if spec.strain_gain != 1.0:
        x += (1.0 / spec.strain_gain - 1.0) * est.dx_strain[starts]
    if spec.psd_scale != 1.0:
        x += (1.0 / spec.psd_scale - 1.0) * est.dx_psd[starts]
    T = _basis_map(spec, est.spec, dt)
    if T is not None:
        x = x @ T.T
    return x


def _windows(a: np.ndarray, starts: np.ndarray, N: int) -> np.ndarray:
    """(..., S, N): a[..., starts[s] + j] for j < N."""
    idx = starts[:, None] + np.arange(N)[None, :]
    return a[..., idx]


def predict(specs: list[ModelSpec], rec: Recording, est: KalmanEstimate | Sequence[KalmanEstimate], seg: Segments) -> np.ndarray:
    """Predicted readings (noise-free, unquantised) of every spec, anchored to ``est`` (one estimate for
    all, or one per spec: variants anchored by different filters still share one pass over the samples).

    Returns
    -------
    (G, S, N, 4) array in :data:`hubbeam_ros.gap.model.CHANNELS` order, for
    the samples ``seg.sample_index()``.
    """
    dt = rec.dt
    ests = list(est) if isinstance(est, (list, tuple)) else [est] * len(specs)
    if len(ests) != len(specs):
        raise ValueError(f"predict: {len(ests)} estimates for {len(specs)} specs")
    out = np.empty((len(specs), seg.S, seg.N, 4))
    plain = [i for i, s in enumerate(specs) if not isinstance(s.friction_law, SpringStiction)]
    spring = [i for i, s in enumerate(specs) if isinstance(s.friction_law, SpringStiction)]
    if plain:
        out[plain] = _predict_plain([specs[i] for i in plain], rec, [ests[i] for i in plain], seg, dt)
    if spring:
        out[spring] = _predict_spring([specs[i] for i in spring], rec, [ests[i] for i in spring], seg, dt)
    return out


def _readings_matrix(parts: list) -> np.ndarray:
    """Each variant's readings of its positions, (G, 4, nd): what the compiled runs write out per sample."""
    return np.ascontiguousarray(np.stack([p.Cq for p in parts]), dtype=float)


def _predict_plain(specs, rec, ests, seg, dt) -> np.ndarray:
    parts = [linear_parts(s, dt) for s in specs]
    nd = parts[0].nd
    if any(p.nd != nd for p in parts):
        raise ValueError("variants of one prediction must have the same number of modes")
    G, S, N = len(specs), seg.S, seg.N
    Phi = np.ascontiguousarray(np.stack([p.Phi for p in parts]))
    Gu = np.stack([p.Gu for p in parts])
    Gt = np.stack([p.Gt for p in parts])
    fc = np.array([s.friction_law.coulomb for s in specs], dtype=float)
    vt = np.array([s.friction_law.tanh_velocity for s in specs], dtype=float)
    U = np.ascontiguousarray(np.stack([_windows(s.motor_voltage(rec.voltage, dt), seg.starts, N) for s in specs]))  # (G, S, N)
    X = np.stack([anchor_states(s, e, seg.starts, dt) for s, e in zip(specs, ests)])  # (G, S, ns)
    Y = np.empty((G, S, N, 4))
    from .kernels import plain_prediction  # compiled (gap/kernels.py); numba is imported only here

    plain_prediction(np.ascontiguousarray(X, dtype=float), Phi, Gu, Gt, U, fc, vt, _readings_matrix(parts), Y)
    return Y


def _spring_initial(spec: ModelSpec, f: SpringStiction, X: np.ndarray, u0: np.ndarray, parts) -> tuple:
    """Stuck flags, anchors and slide directions at the segment starts.

    A hub slower than :data:`STICK_RATE` starts stuck, its spring preloaded by
    the torque that holds it still against the drive and the beams:
    ``k_p (theta - anchor) = (K_t/R) u + sum_beams g^T (Omega^2 q + 2 Z Omega q')``.
    """
    m = parts.model
    nd = m.ndof
    q = X[:, 1:nd]
    qd = X[:, nd + 1 :]
    Kb = m.K[1:, 1:]
    Cb = m.C[1:, 1:]
    g = m.M[0, 1:]
    beam_acc = -(q @ Kb.T) - (qd @ Cb.T)  # q'' of the beams with the hub held (M_bb = I)
    tau_sp = spec.rig.motor_gain * u0 - beam_acc @ g
    w = X[:, nd]
    stuck = (np.abs(w) < STICK_RATE) & (np.abs(tau_sp) < f.breakaway)
    anchor = X[:, 0] - tau_sp / f.k_p
    direction = np.where(w != 0, np.sign(w), np.sign(tau_sp))
    direction = np.where(direction == 0, 1.0, direction)
    X = X.copy()
    X[stuck, nd] = 0.0
    return stuck, anchor, direction, X


def _predict_spring(specs, rec, ests, seg, dt) -> np.ndarray:
    parts = [linear_parts(s, dt) for s in specs]
    nd = parts[0].nd
    G, S, N = len(specs), seg.S, seg.N
    fr = [s.friction_law for s in specs]
    PhiF, GuF, GtF = (np.ascontiguousarray(np.stack([getattr(p, k) for p in parts])) for k in ("Phi", "Gu", "Gt"))
    PhiS, GuS, GtS = (np.ascontiguousarray(np.stack([getattr(p, k) for p in parts])) for k in ("PhiS", "GuS", "GtS"))
    kp = np.array([f.k_p for f in fr], dtype=float)
    tau_s = np.array([f.breakaway for f in fr], dtype=float)
    fc = np.array([f.coulomb for f in fr], dtype=float)
    U = np.ascontiguousarray(np.stack([_windows(s.motor_voltage(rec.voltage, dt), seg.starts, N) for s in specs]))
    X = np.empty((G, S, 2 * nd))
    stuck = np.empty((G, S), dtype=bool)
    anchor = np.empty((G, S))
    direction = np.empty((G, S))
    for g, s in enumerate(specs):
        x0 = anchor_states(s, ests[g], seg.starts, dt)
        stuck[g], anchor[g], direction[g], X[g] = _spring_initial(s, fr[g], x0, U[g, :, 0], parts[g])
    Y = np.empty((G, S, N, 4))
    from .kernels import spring_prediction  # compiled (gap/kernels.py)

    spring_prediction(X, PhiS, GuS, GtS, PhiF, GuF, GtF, U, kp, tau_s, fc, stuck, anchor, direction,
                      _readings_matrix(parts), Y)
    return Y


def free_run(spec: ModelSpec, rec: Recording, x0: np.ndarray) -> np.ndarray:
    """(n, 4) readings of ``spec`` simulated over the whole recording from ``x0``
    (nominal coordinates at sample 0); the drift-prone comparison."""
    from .estimator import KalmanEstimate as _KE

    n = rec.n
    fake = _KE(x=x0[None, :], dx_strain=np.zeros((1, len(x0))), dx_psd=np.zeros((1, len(x0))), innovation_rms=np.zeros(4), spec=nominal_spec(spec.base))
    seg = Segments(np.array([0]), n - 1)
    y = predict([spec], rec, fake, seg)[0, 0]
    first = (linear_parts(spec, rec.dt).Cq @ x0[: linear_parts(spec, rec.dt).nd])[None, :]
    return np.vstack([first, y])
