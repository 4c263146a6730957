"""Windowed modal estimates: frequency and damping of the modes in a signal.

:func:`modal_estimate` fits a sum of damped sinusoids to one window of a
signal by the matrix-pencil method (Hua & Sarkar, 1990) on a decimated (50 Hz),
de-meaned copy: the signal's Hankel matrix is truncated to the model order
by SVD, and the poles are the eigenvalues of the shifted pencil. Poles are
kept if they oscillate between ``fmin`` and ``fmax`` with a damping ratio
below 0.5; each mode's amplitude comes from a least-squares fit of the
poles to the window. The strongest modes, lowest first, are returned.

Used on the mean gauge strain ``(strain_a + strain_b)/2`` (the modes that
turn the hub) of the recording and of the simulated model, window by window,
so that a shift such as 1.43 Hz (hub free) to 1.0 Hz (hub stuck) shows as such.
"""

from __future__ import annotations

import numpy as np

__all__ = ["modal_estimate", "windowed_modes"]


def modal_estimate(
    y: np.ndarray,
    dt: float,
    *,
    order: int = 8,
    decimate: int = 20,
    fmin: float = 0.3,
    fmax: float = 20.0,
    keep: int = 2,
    min_amplitude: float = 0.0,
) -> list[dict]:
    """Modes of one window: list of ``{hz, damping, amplitude}``, strongest ``keep``, lowest first;
    modes weaker than ``min_amplitude`` (e.g. a few A/D steps) are dropped."""
    y = np.asarray(y, dtype=float)
    if len(y) < 8 * decimate or not np.all(np.isfinite(y)):
        return []
    # decimate by block means (a crude anti-alias filter is enough below fmax)
    m = len(y) // decimate
    z = y[: m * decimate].reshape(m, decimate).mean(axis=1)
    z = z - z.mean()
    h = dt * decimate
    if not np.any(z):
        return []
    L = max(order + 1, min(m // 3, 48))
    if m - L < order + 1:
        return []
    Yh = np.lib.stride_tricks.sliding_window_view(z, L + 1)  # (m - L, L + 1)
    U, s, Vt = np.linalg.svd(Yh, full_matrices=False)
    r = min(order, len(s))
    V = Vt[:r].T  # (L+1, r)
    V1, V2 = V[:-1], V[1:]
    lam = np.linalg.eigvals(np.linalg.pinv(V1) @ V2)
    lam = lam[np.abs(lam) > 1e-9]
    sp = np.log(lam.astype(complex)) / h
    wn = np.abs(sp)
    hz = sp.imag / (2 * np.pi)
    zeta = -sp.real / np.where(wn > 0, wn, 1)
    sel = (hz > fmin) & (hz < fmax) & (zeta < 0.5) & (zeta > -0.05)
    if not sel.any():
        return []
    poles = lam[sel]
    # amplitudes: least squares of the window on the selected poles (and their conjugates)
    allp = np.concatenate([poles, poles.conj()])
    k = np.arange(m)
    Vm = allp[None, :] ** k[:, None]
    coef = np.linalg.lstsq(Vm, z.astype(complex), rcond=None)[0]
    amp = 2 * np.abs(coef[: len(poles)])
    out = [
        {"hz": float(f), "damping": float(zz), "amplitude": float(a)}
        for f, zz, a in zip(hz[sel], zeta[sel], amp)
        if a >= min_amplitude
    ]
    out.sort(key=lambda d: -d["amplitude"])
    out = out[:keep]
    out.sort(key=lambda d: d["hz"])
    return out


def windowed_modes(y: np.ndarray, dt: float, windows: list[tuple[int, int]], **kw) -> list[list[dict]]:
    """:func:`modal_estimate` over each ``(start, stop)`` sample window."""
    return [modal_estimate(y[a:b], dt, **kw) for a, b in windows]
