"""The diagnosis's per-sample recursions, compiled (numba): the Kalman pass and the free-run predictions.

They were numpy, batched over recordings or variants and segments but
stepped per sample in Python: a handful of small array operations a sample,
each paying numpy's call overhead on arrays of a few dozen numbers. Under
cProfile, on development case 50 (the Ritz plant) the Kalman passes took 5.6 s
and the tanh-friction predictions 10.7 s of its 23.4 s; on case 13 (stiction
and a strain gain) the stick-slip predictions took 8.9 s of 20.6 s. Here each
is one compiled loop over the same products.

Imported on first use only (:func:`hubbeam_ros.gap.estimator.kalman_estimates`,
:func:`hubbeam_ros.gap.predict.predict`): importing numba takes about 0.4 s,
which the rest of the package (``hubbeam sim``, the nodes) does not pay. The
compiled code is cached on disk (``cache=True``: ``__pycache__`` beside this
file, else numba's per-user cache), so only the first run on a machine
compiles; where neither can be written, each process compiles its own
(:func:`_compiled`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["kalman_pass", "plain_prediction", "spring_prediction"]


def _compiled(fn):
    """``fn`` compiled by numba, its machine code cached on disk; where numba finds no writable place for
    the cache (it raises ``RuntimeError: cannot cache function ...: no locator available``), compiled in
    each process instead: slower to start, the same results."""
    try:
        return njit(cache=True, error_model="numpy")(fn)
    except RuntimeError:
        return njit(error_model="numpy")(fn)


@_compiled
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


@_compiled
def plain_prediction(X, Phi, Gu, Gt, U, fc, vt, Cq, Y):  # pragma: no cover - compiled
    """Each variant's free run over each segment under the recorded drive, the hub on the tanh friction law.

    Per variant ``g``, segment ``s`` and step ``k``: ``tau = fc[g] tanh(w / vt[g])`` (``w = x[nd]``, the
    hub rate), ``x = Phi[g] x + U[g, s, k] Gu[g] - tau Gt[g]``, its readings ``Cq[g] q`` (``q`` the
    positions, the first ``nd`` states) into ``Y[g, s, k]``. The
    segments of a variant are stepped side by side (the innermost loop runs over them: independent, so
    the compiler vectorises it). Measured in session 14, one run each beside the test suite, on 25
    variants of 14 two-second segments writing positions: 38 ms; one segment at a time 42 ms; the two
    state arrays swapped instead of copied 71 ms; the numpy loop 140 ms.

    Shapes: ``X`` (G, S, ns) the anchors; ``Phi`` (G, ns, ns); ``Gu``, ``Gt`` (G, ns); ``U`` (G, S, N);
    ``fc``, ``vt`` (G,); ``Cq`` (G, 4, nd); ``Y`` (G, S, N, 4) written.
    """
    G, S, ns = X.shape
    N = U.shape[2]
    nd = Cq.shape[2]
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
                for c in range(4):
                    acc = 0.0
                    for j in range(nd):
                        acc += Cq[g, c, j] * x[j, s]
                    Y[g, s, k, c] = acc


@_compiled
def spring_prediction(X, PhiS, GuS, GtS, PhiF, GuF, GtF, U, kp, tau_s, fc, stuck0, anchor0, direction0, Cq,
                      Y):  # pragma: no cover - compiled
    """Each variant's free run on the presliding-spring stick-slip law, events at the sample grid.

    Per variant ``g`` and segment ``s``, stuck: ``x = PhiS x + u GuS + kp anchor GtS`` (the hub on its
    spring about ``anchor``), else sliding: ``x = PhiF x + u GuF - direction fc GtF``; then a stuck hub
    whose spring torque ``kp |theta - anchor|`` reaches ``tau_s`` slips (``direction`` the sign of
    ``theta - anchor``), and a sliding hub whose rate turns against ``direction`` sticks where it is (its
    rate set to 0). The readings ``Cq[g] q`` into ``Y[g, s, k]``. Both phases' products are formed for every
    segment and one is kept (the segments stay side by side in the innermost loop).

    Shapes: ``X`` (G, S, ns); ``PhiS``, ``PhiF`` (G, ns, ns); ``GuS``, ``GtS``, ``GuF``, ``GtF`` (G, ns);
    ``U`` (G, S, N); ``kp``, ``tau_s``, ``fc`` (G,); ``stuck0`` (G, S) bool, ``anchor0``, ``direction0``
    (G, S); ``Cq`` (G, 4, nd); ``Y`` (G, S, N, 4) written.
    """
    G, S, ns = X.shape
    N = U.shape[2]
    nd = Cq.shape[2]
    x = np.empty((ns, S))
    ys = np.empty((ns, S))
    yf = np.empty((ns, S))
    u = np.empty(S)
    cs = np.empty(S)
    cf = np.empty(S)
    stuck = np.empty(S, dtype=np.bool_)
    anchor = np.empty(S)
    direction = np.empty(S)
    for g in range(G):
        for s in range(S):
            for j in range(ns):
                x[j, s] = X[g, s, j]
            stuck[s] = stuck0[g, s]
            anchor[s] = anchor0[g, s]
            direction[s] = direction0[g, s]
        for k in range(N):
            for s in range(S):
                u[s] = U[g, s, k]
                cs[s] = kp[g] * anchor[s]
                cf[s] = -direction[s] * fc[g]
            for j in range(ns):
                gus, gts, guf, gtf = GuS[g, j], GtS[g, j], GuF[g, j], GtF[g, j]
                for s in range(S):
                    ys[j, s] = u[s] * gus + cs[s] * gts
                    yf[j, s] = u[s] * guf + cf[s] * gtf
                for m in range(ns):
                    a, b = PhiS[g, j, m], PhiF[g, j, m]
                    for s in range(S):
                        ys[j, s] += a * x[m, s]
                        yf[j, s] += b * x[m, s]
            for s in range(S):
                st = stuck[s]
                for j in range(ns):
                    x[j, s] = ys[j, s] if st else yf[j, s]
                th, w = x[0, s], x[nd, s]
                if st:
                    if kp[g] * abs(th - anchor[s]) >= tau_s[g]:  # the spring torque reaches the break-away
                        direction[s] = 1.0 if th > anchor[s] else (-1.0 if th < anchor[s] else 0.0)
                        stuck[s] = False
                elif direction[s] * w <= 0.0:  # the sliding hub's rate reverses: it sticks where it is
                    anchor[s] = th
                    x[nd, s] = 0.0
                    stuck[s] = True
                for c in range(4):
                    acc = 0.0
                    for j in range(nd):
                        acc += Cq[g, c, j] * x[j, s]
                    Y[g, s, k, c] = acc
