"""The diagnosis's two per-sample recursions, compiled (numba): the Kalman pass and the free-run prediction.

Both were numpy, batched over recordings or variants and segments but stepped
per sample in Python: eight small array operations a sample, each paying
numpy's call overhead on arrays of a few dozen numbers. On development case 50
(the Ritz plant) they took 5.6 s (11 Kalman passes) and 10.7 s (127
predictions) of its 23.4 s of CPU. Here each is one compiled loop over the
same products, in the same order.

Imported on first use only (:func:`hubbeam_ros.gap.estimator.kalman_estimates`,
:func:`hubbeam_ros.gap.predict.predict`): importing numba takes about 0.4 s,
which the rest of the package (``hubbeam sim``, the nodes) does not pay. The
compiled code is cached on disk (``cache=True``: ``__pycache__`` beside this
file, else numba's per-user cache), so only the first run on a machine
compiles.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["kalman_pass", "plain_prediction"]


@njit(cache=True, error_model="numpy")
def kalman_pass(Z, Yr, CaT, KaT, KnT, PhiT, UG, Gt, fc, vt, valid, nd, out, E0):  # pragma: no cover - compiled
    """The steady-state Kalman filter over ``n`` samples of ``F`` recordings, three rows each.

    Per sample ``k`` and recording ``i``: the innovation of each row ``E = Yr[k, i] - Z[i] CaT[i]``, the
    correction ``Z[i] += E K`` with ``K = KaT[i]`` where the PSD was read (``valid[k, i]``), else
    ``KnT[i]``; row 0's innovation into ``E0[k, i]``, the corrected rows into ``out[k, i]``; then the time
    update ``Z[i] = Z[i] PhiT[i]``, row 0 driven by ``UG[k, i] - fc[i] tanh(w / vt[i]) Gt[i]`` (``w`` the
    hub rate ``Z[i, 0, nd]`` before the update).

    Shapes: ``Z`` (F, 3, na), updated in place; ``Yr`` (n, F, 3, 4); ``CaT`` (F, na, 4); ``KaT``, ``KnT``
    (F, 4, na); ``PhiT`` (F, na, na); ``UG`` (n, F, na); ``Gt`` (F, na); ``fc``, ``vt`` (F,); ``valid``
    (n, F) bool; ``out`` (n, F, 3, na) and ``E0`` (n, F, 4) written.
    """
    n, F = Yr.shape[0], Yr.shape[1]
    na = Z.shape[2]
    E = np.empty(4)
    zn = np.empty(na)
    for k in range(n):
        for i in range(F):
            K = KaT[i] if valid[k, i] else KnT[i]
            for r in range(3):
                for c in range(4):
                    acc = 0.0
                    for j in range(na):
                        acc += Z[i, r, j] * CaT[i, j, c]
                    E[c] = Yr[k, i, r, c] - acc
                for j in range(na):
                    acc = 0.0
                    for c in range(4):
                        acc += E[c] * K[c, j]
                    Z[i, r, j] += acc
                    out[k, i, r, j] = Z[i, r, j]
                if r == 0:
                    for c in range(4):
                        E0[k, i, c] = E[c]
            tau = fc[i] * math.tanh(Z[i, 0, nd] / vt[i])
            for r in range(3):
                for j in range(na):
                    acc = 0.0
                    for m in range(na):
                        acc += Z[i, r, m] * PhiT[i, m, j]
                    zn[j] = acc
                for j in range(na):
                    Z[i, r, j] = zn[j]
            for j in range(na):
                Z[i, 0, j] += UG[k, i, j] - tau * Gt[i, j]


@njit(cache=True, error_model="numpy")
def plain_prediction(X, Phi, Gu, Gt, U, fc, vt, nd, H):  # pragma: no cover - compiled
    """Each variant's free run over each segment under the recorded drive, the hub on the tanh friction law.

    Per variant ``g``, segment ``s`` and step ``k``: ``tau = fc[g] tanh(w / vt[g])`` (``w = x[nd]``, the
    hub rate), ``x = Phi[g] x + U[g, s, k] Gu[g] - tau Gt[g]``, its positions into ``H[g, s, k]``. The
    segments of a variant are stepped side by side (the innermost loop runs over them: independent, so
    the compiler vectorises it; 25 variants of 14 two-second segments took 38 ms, stepped one segment at
    a time 42 ms, with the two state arrays swapped instead of copied 71 ms, the numpy loop 140 ms: one run each,
    beside the test suite).

    Shapes: ``X`` (G, S, ns) the anchors; ``Phi`` (G, ns, ns); ``Gu``, ``Gt`` (G, ns); ``U`` (G, S, N);
    ``fc``, ``vt`` (G,); ``H`` (G, S, N, nd) written.
    """
    G, S, ns = X.shape
    N = U.shape[2]
    x = np.empty((ns, S))
    xn = np.empty((ns, S))
    tau = np.empty(S)
    u = np.empty(S)
    for g in range(G):
        for s in range(S):
            for j in range(ns):
                x[j, s] = X[g, s, j]
        for k in range(N):
            for s in range(S):
                tau[s] = fc[g] * math.tanh(x[nd, s] / vt[g])
                u[s] = U[g, s, k]
            for j in range(ns):
                gu, gt = Gu[g, j], Gt[g, j]
                for s in range(S):
                    xn[j, s] = u[s] * gu - tau[s] * gt
                for m in range(ns):
                    a = Phi[g, j, m]
                    for s in range(S):
                        xn[j, s] += a * x[m, s]
            for j in range(ns):  # copied back, not swapped: two arrays that never alias vectorise
                for s in range(S):
                    x[j, s] = xn[j, s]
            for s in range(S):
                for j in range(nd):
                    H[g, s, k, j] = x[j, s]
