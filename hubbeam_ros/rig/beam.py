"""Clamped-free Euler-Bernoulli beam modes with an interior point mass.

Exact mode shapes of a uniform cantilever (bending stiffness ``EI``, mass per
length ``mu``, length ``L``) carrying a point mass ``m`` at ``x_d``: the beam
is split at ``x_d``; on the root side the shape is
``a1 (cosh bx - cos bx) + a2 (sinh bx - sin bx)`` (clamped), on the tip side,
with ``xi = L - x``, ``c1 (cosh b xi + cos b xi) + c2 (sinh b xi + sin b xi)``
(free end). Continuity of deflection, slope and moment at ``x_d`` and the
shear jump ``EI [w''']  = m w^2 w(x_d)`` give a 4x4 system whose determinant
vanishes at the modal wavenumbers ``b`` (``b^4 = mu w^2 / EI``).

Modes are normalised to unit modal mass including the point mass:
``int mu phi^2 dx + m phi(x_d)^2 = 1``; they are then orthogonal with respect
to the same mass, and the modal stiffness is ``w^2``.
"""

from __future__ import annotations

import functools

from dataclasses import dataclass

import numpy as np

__all__ = ["CantileverModes", "cantilever_modes"]


def _root_basis(b: np.ndarray | float, x: np.ndarray | float, d: int) -> np.ndarray:
    """d-th x-derivative of the two clamped-root basis functions at x (one wavenumber at points ``x``, or
    wavenumbers ``b`` at one point): shape ``(..., 2)``."""
    b = np.asarray(b, dtype=float)
    bx = b * np.asarray(x, dtype=float)
    ch, sh, c, s = np.cosh(bx), np.sinh(bx), np.cos(bx), np.sin(bx)
    # derivatives of cosh - cos, sinh - sin
    if d == 0:
        f = (ch - c, sh - s)
    elif d == 1:
        f = (sh + s, ch - c)
    elif d == 2:
        f = (ch + c, sh + s)
    elif d == 3:
        f = (sh - s, ch + c)
    else:  # pragma: no cover
        raise ValueError(d)
    return np.stack(f, axis=-1) * (b**d)[..., None]


def _tip_basis(b: np.ndarray | float, L: float, x: np.ndarray | float, d: int) -> np.ndarray:
    """d-th x-derivative of the two free-tip basis functions (in xi = L - x) at x (as :func:`_root_basis`)."""
    b = np.asarray(b, dtype=float)
    xi = L - np.asarray(x, dtype=float)
    bx = b * xi
    ch, sh, c, s = np.cosh(bx), np.sinh(bx), np.cos(bx), np.sin(bx)
    # derivatives with respect to xi of cosh + cos, sinh + sin
    if d == 0:
        f = (ch + c, sh + s)
    elif d == 1:
        f = (sh - s, ch + c)
    elif d == 2:
        f = (ch - c, sh - s)
    elif d == 3:
        f = (sh + s, ch - c)
    else:  # pragma: no cover
        raise ValueError(d)
    # d/dx = -d/dxi
    return np.stack(f, axis=-1) * (b**d * (-1.0) ** d)[..., None]


def _matching_matrices(b: np.ndarray | float, L: float, x_d: float, EI: float, mu: float, m: float) -> np.ndarray:
    """The 4x4 matching conditions at x_d for every wavenumber in ``b``: shape ``b.shape + (4, 4)``;
    unknowns (a1, a2, c1, c2). A whole grid of wavenumbers is one array operation (the root search
    evaluates thousands)."""
    b = np.asarray(b, dtype=float)
    w2 = EI * b**4 / mu  # omega^2
    A = np.empty(b.shape + (4, 4))
    for row, d in enumerate((0, 1, 2)):
        A[..., row, :2] = _root_basis(b, x_d, d)
        A[..., row, 2:] = -_tip_basis(b, L, x_d, d)
    # EI (w_tip''' - w_root''') = m w^2 w(x_d)
    A[..., 3, :2] = -EI * _root_basis(b, x_d, 3) - (m * w2)[..., None] * _root_basis(b, x_d, 0)
    A[..., 3, 2:] = EI * _tip_basis(b, L, x_d, 3)
    return A


def _matching_matrix(b: float, L: float, x_d: float, EI: float, mu: float, m: float) -> np.ndarray:
    """The 4x4 matching conditions at x_d for one wavenumber; unknowns (a1, a2, c1, c2)."""
    return _matching_matrices(float(b), L, x_d, EI, mu, m)


def _scaled_det(b: np.ndarray | float, L: float, x_d: float, EI: float, mu: float, m: float) -> np.ndarray:
    """Determinant of the matching matrices with unit rows (O(1) despite the cosh growth)."""
    A = _matching_matrices(b, L, x_d, EI, mu, m)
    A = A / np.sqrt(np.einsum("...ij,...ij->...i", A, A))[..., None]
    return np.linalg.det(A)


@dataclass(frozen=True)
class CantileverModes:
    """The first ``n`` mass-normalised modes of the cantilever with point mass.

    Attributes
    ----------
    omega : ndarray, shape (n,)
        Natural frequencies, rad/s.
    beta : ndarray, shape (n,)
        Wavenumbers, 1/m.
    coeffs : ndarray, shape (n, 4)
        Shape coefficients (a1, a2, c1, c2) after mass normalisation.
    """

    L: float
    x_d: float
    EI: float
    mu: float
    m: float
    omega: np.ndarray
    beta: np.ndarray
    coeffs: np.ndarray

    @property
    def n(self) -> int:
        return len(self.omega)

    @property
    def hz(self) -> np.ndarray:
        return self.omega / (2 * np.pi)

    def shape(self, x: np.ndarray | float, d: int = 0) -> np.ndarray:
        """d-th derivative of every mode shape at ``x``: shape ``(len(x), n)`` or ``(n,)``."""
        xa = np.atleast_1d(np.asarray(x, dtype=float))
        out = np.empty((len(xa), self.n))
        root = xa <= self.x_d
        for i in range(self.n):
            b = self.beta[i]
            a = self.coeffs[i]
            if root.any():
                out[root, i] = _root_basis(b, xa[root], d) @ a[:2]
            if (~root).any():
                out[~root, i] = _tip_basis(b, self.L, xa[~root], d) @ a[2:]
        return out[0] if np.ndim(x) == 0 else out

    def integral(self, weight_power: int, offset: float) -> np.ndarray:
        """``int_0^L mu (offset + x)^p phi_i(x) dx`` for each mode (Gauss-Legendre)."""
        xs, ws = _quadrature(self.L, self.x_d)
        phi = self.shape(xs)
        return self.mu * ((offset + xs) ** weight_power * ws) @ phi


def _quadrature(L: float, x_d: float, n: int = 80) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes on [0, x_d] and [x_d, L] (the shapes are smooth on each)."""
    g, w = np.polynomial.legendre.leggauss(n)
    xs, ws = [], []
    for a, b in ((0.0, x_d), (x_d, L)):
        xs.append(0.5 * (b - a) * g + 0.5 * (b + a))
        ws.append(0.5 * (b - a) * w)
    return np.concatenate(xs), np.concatenate(ws)


def cantilever_modes(L: float, EI: float, mu: float, m: float, x_d: float, n: int) -> CantileverModes:
    """Compute the first ``n`` exact modes of the cantilever with point mass ``m`` at ``x_d``.

    Roots of the matching determinant are bracketed on a fine grid of the
    wavenumber (scaled by the bare-beam values, 1.875/L, 4.694/L, ...) and
    refined with Brent's method; each root is checked to be a true singular
    point of the matching matrix, not a pole of the determinant.

    The search takes 0.7 s here for two modes, and every model of the graph
    (plant, stages, supervisor, TF publisher) asks for the same ones: results
    are kept per process, keyed by the exact arguments, and handed out with
    read-only arrays (a caller that wants to change one copies it), and on
    disk (:mod:`hubbeam_ros.design_cache`) for the next process.
    """
    if n < 1:
        raise ValueError("n must be >= 1")
    return _cantilever_modes(float(L), float(EI), float(mu), float(m), float(x_d), int(n))


@functools.lru_cache(maxsize=64)
def _cantilever_modes(L: float, EI: float, mu: float, m: float, x_d: float, n: int) -> CantileverModes:
    from ..design_cache import cached

    modes = cached("modes", [L, EI, mu, m, x_d, n], lambda: _compute_modes(L, EI, mu, m, x_d, n), [__file__])
    for a in (modes.omega, modes.beta, modes.coeffs):
        a.flags.writeable = False
    return modes


def _compute_modes(L: float, EI: float, mu: float, m: float, x_d: float, n: int) -> CantileverModes:
    from scipy.optimize import brentq  # here: scipy.optimize takes over a second to import, and a cached search needs none

    if n < 1:
        raise ValueError("n must be >= 1")

    def det(b: float) -> float:
        return float(_scaled_det(b, L, x_d, EI, mu, m))

    roots: list[float] = []
    grid = np.linspace(0.3 / L, (n + 2) * np.pi / L, 400 * (n + 2))
    vals = _scaled_det(grid, L, x_d, EI, mu, m)
    for i in range(len(grid) - 1):
        if vals[i] == 0.0 or np.sign(vals[i]) != np.sign(vals[i + 1]):
            r = brentq(det, grid[i], grid[i + 1], xtol=1e-14, rtol=1e-14)
            A = _matching_matrix(r, L, x_d, EI, mu, m)
            A = A / np.linalg.norm(A, axis=1, keepdims=True)
            sv = np.linalg.svd(A, compute_uv=False)
            if sv[-1] < 1e-8 * sv[0]:
                roots.append(r)
        if len(roots) >= n:
            break
    if len(roots) < n:  # pragma: no cover - the grid spans well past mode n
        raise RuntimeError(f"found only {len(roots)} of {n} cantilever modes")

    beta = np.array(roots[:n])
    coeffs = np.empty((n, 4))
    xs, ws = _quadrature(L, x_d)
    for i, b in enumerate(beta):
        A = _matching_matrix(b, L, x_d, EI, mu, m)
        _, _, vt = np.linalg.svd(A)
        c = vt[-1]
        tmp = CantileverModes(L, x_d, EI, mu, m, np.array([0.0]), np.array([b]), c[None, :])
        phi = tmp.shape(xs)[:, 0]
        mass = mu * (ws @ phi**2) + m * tmp.shape(x_d)[0] ** 2
        c = c / np.sqrt(mass)
        # sign convention: positive tip deflection
        tip = CantileverModes(L, x_d, EI, mu, m, np.array([0.0]), np.array([b]), c[None, :]).shape(L)[0]
        coeffs[i] = c if tip >= 0 else -c
    omega = beta**2 * np.sqrt(EI / mu)
    return CantileverModes(L, x_d, EI, mu, m, omega, beta, coeffs)
