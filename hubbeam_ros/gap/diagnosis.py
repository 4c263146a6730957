"""The sim-to-real diagnosis: where the gap lies, which effect causes it, how far it shrinks.

Pipeline (:func:`diagnose`):

1. Each recording is prepared (:class:`Prepared`): the nominal-model Kalman
   estimate, back-to-back prediction segments (re-anchored every
   ``horizon`` seconds), the nominal model's multi-step-ahead residuals, its
   free run from the initial state, and the floor
   (:mod:`hubbeam_ros.gap.floor`).
2. Localisation: the gap per channel, per segment with the regime labelled
   (hub slewing, settling, hub at rest), and per mode: the modes of the
   mean gauge strain in the recording and in the nominal model's free run,
   window by window (:mod:`hubbeam_ros.gap.modes`).
3. Every vocabulary effect is fitted on the fit data (a batched grid search,
   :mod:`hubbeam_ros.gap.candidates`) and scored on the withheld data: the
   ``--validate`` recordings, or else a withheld third of the segments of the
   one recording (every third segment). Ranking by withheld gap. On the
   withheld data a candidate whose beam differs (tip mass, damping) is
   re-anchored from its own rig's Kalman filter (:meth:`Prepared.estimate_for`;
   one or two extra filter passes per validation recording, the rigs of one
   scoring call side by side; not one per grid point). On the fit data a spec
   with another beam is anchored by the nearest of the nominal rig and the
   beam singles' first fits (:meth:`Prepared.fit_estimate_for`: one more pass
   over the fit recording), and the beam singles are fitted again from there.
4. Verdict: ``none`` if the nominal model is within the floor's margin on
   the withheld data (:data:`NONE_MARGIN`); else the best candidate if it
   closes at least :data:`MIN_SHARE` of the above-floor gap; else
   ``unexplained`` if the gap is clear (:data:`UNEXPLAINED_MIN` floors), ``none``
   if it is not. Pairs among the best singles are refitted jointly and scored
   on the withheld data too (:mod:`hubbeam_ros.gap.pairs`); a pair is the
   verdict (``a+b``, ``verdict.effects`` most important first) only when its
   second effect earns its place there and the pair closes :data:`MIN_SHARE`.
5. Model-form honesty (``consistency``): the explanation (the best single,
   and the pair when it earns its place) is refitted on each validation bag
   alone. An effect of the rig has one value whatever the excitation; one
   stretched over a wrong structure takes what each bag needs. More than
   :data:`CONSISTENCY_MAX_Z` combined sigmas apart, the verdict is
   ``unexplained`` (``none`` below :data:`UNEXPLAINED_MIN` floors), and the
   reason names the bag, the parameter and the worst channel left
   (``form``: each bag's channel gaps with the model against the nominal one).

The gap metric is documented in :mod:`hubbeam_ros.gap.metric`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import numpy as np

from ..blas import single_blas_thread
from ..rig.params import Rig, dotted_get, load_rig
from .candidates import EFFECTS, Candidate, candidates
from .errors import TooShortError
from .estimator import KalmanEstimate, kalman_estimate, kalman_estimates
from .floor import truncation_floor
from .metric import gap_by_channel, normalized_residuals
from .model import CHANNELS, ModelSpec, nominal_spec
from .modes import modal_estimate
from .pairs import JOINT_GRID, PAIR_MIN_GAIN, PAIR_TOP, PairFit, compatible, fit_pair, joint_candidate, masking_pairs
from .predict import Segments, free_run, make_segments, predict
from .recording import Recording

__all__ = ["diagnose", "Diagnosis", "Prepared", "prepare", "NONE_MARGIN", "MIN_SHARE", "UNEXPLAINED_MIN", "HORIZON"]

#: Prediction horizon between re-anchorings, s.
HORIZON = 2.0
#: ``none`` if the nominal gap is within this factor of the floor.
NONE_MARGIN = 1.25
#: An effect must close at least this share of the above-floor gap.
MIN_SHARE = 0.6
#: ``unexplained`` needs a nominal gap of at least this many floors; a smaller gap that
#: no candidate closes is within what the floor's own spread allows: ``none``.
UNEXPLAINED_MIN = 2.0
#: Regime threshold on the estimated hub rate, rad/s (slewing above).
SLEW_RATE = 0.02
#: An explanation refitted on a validation bag alone more than this many combined (curvature) sigmas
#: from its fit-bag value, that also leaves more than FORM_GAP_MIN floors on the withheld data, is not
#: an effect of the rig. Set on the development seeds 0-50 (2026-12-18): right verdicts reached 14 sigma
#: (the curvature sigmas are too small) but none left more than 2.5 floors beyond 3.7 sigma; the three
#: Rayleigh-Ritz cases were 8.4-12.2 sigma apart and left 2.7-3.4 floors.
CONSISTENCY_MAX_Z = 5.0
#: ... the withheld gap, in floors, above which an inconsistent explanation is refused.
FORM_GAP_MIN = 2.5
#: Share of each parameter's search box, about the fit-bag value, searched when a validation bag refits it.
CONSISTENCY_BOX = 0.4
#: Channels below this many floors after a model are not judged by the form check (noise-level).
FORM_CHANNEL_MIN = 1.25
#: Extra rounds of the fine grid of a ``polish`` fit (joint pairs), each at half the last spacing.
ZOOM_ROUNDS = 2
#: Points along each Newton step of a ``polish`` fit, as fractions of the step.
LINE_FRACTIONS = (0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0, 1.25)
#: Step of the local design of a joint refit from a start (:func:`local_fit`: a pair of three or more
#: parameters after block coordinate descent), as a share of each parameter's search box (in search
#: coordinates): between the singles' last grid spacings (1/24 of the box in 1-D, 1/8 in 2-D).
LOCAL_STEP = 1.0 / 16.0
#: Designs of a :func:`local_fit` at most: each about the last minimum while that lies beyond the last design.
LOCAL_ROUNDS = 3


def _log(progress, msg: str) -> None:
    if progress:
        progress(msg)


@dataclass
class Prepared:
    """One recording made ready for scoring."""

    rec: Recording
    role: str  # 'fit', 'validate', 'fit+validate'
    est: KalmanEstimate
    seg: Segments
    fit_idx: np.ndarray  # segments used to fit
    val_idx: np.ndarray  # segments used to score
    nominal_res: np.ndarray  # (S, N, 4), in floor units
    floor: dict
    scale: np.ndarray  # (4,) per-channel floor in sensor-sigma units
    x0: np.ndarray
    free_nominal: np.ndarray  # (n, 4)
    regimes: list[str] = field(default_factory=list)
    rig: Rig | None = None
    #: per spec (``ModelSpec.key()``) scored on the fit segments: the per-segment sums of squares and
    #: counts of its residuals, so that a grid point met again (a zoom's centre) is not predicted again
    memo: dict = field(default_factory=dict, init=False, repr=False)  # not carried by replace()
    #: Kalman estimates of this recording by the rig of a structural variant (``ModelSpec.rig_overrides``:
    #: another tip mass, damping, stiffness), for scoring it on withheld data from its own anchors
    own_est: dict = field(default_factory=dict, init=False, repr=False)
    #: the structural variants (``rig_overrides``) whose filters also anchor the *fit* segments
    #: (:meth:`fit_estimate_for`): the beam singles' first fits (:func:`diagnose`)
    fit_refs: list = field(default_factory=list, init=False, repr=False)

    def estimate_for(self, spec: ModelSpec) -> KalmanEstimate:
        """The anchors' estimate for scoring ``spec`` on withheld data: the nominal one, or, for a spec
        whose beam differs, the filter of its own rig (the nominal filter's states of a heavier tip are off
        by more than the modal basis map mends: the true model of a 0.040 kg tip scored 5.09 floors from
        the nominal anchors, 1.06 from its own, on a benchmark steps bag; development seed 37)."""
        ro = spec.rig_overrides
        if not ro:
            return self.est
        if ro not in self.own_est:
            self.add_estimates([ro])
        return self.own_est[ro]

    def fit_estimate_for(self, spec: ModelSpec) -> KalmanEstimate:
        """The anchors for scoring ``spec`` on the fit segments: the filter of the rig nearest to
        ``spec``'s beam among the nominal one and :attr:`fit_refs` (distance: the squared log ratios of the
        overridden values, a value not overridden taken from the nominal rig). A filter per grid point
        would cost 0.3 s of CPU per point over a 30 s bag; the nearest reference is one pass for all."""
        ro = spec.rig_overrides
        if not ro or not self.fit_refs:
            return self.est
        base = self.est.spec.base
        best, d_best = None, _beam_distance(ro, (), base)
        for ref in self.fit_refs:
            d = _beam_distance(ro, ref, base)
            if d < d_best:
                best, d_best = ref, d
        return self.est if best is None else self.own_est[best]

    def add_fit_refs(self, refs: Sequence[tuple]) -> None:
        """Anchor the fit segments of specs near these rigs (``rig_overrides``) from their filters (one
        pass for the new ones); the remembered fit scores are dropped, their anchors may have changed."""
        new = [r for r in dict.fromkeys(refs) if r and r not in self.fit_refs]
        if new:
            self.add_estimates(new)
            self.fit_refs.extend(new)
            self.memo.clear()

    def add_estimates(self, overrides: Sequence[tuple]) -> None:
        """Run the filters of these rigs (``rig_overrides``) not run yet over the recording, in one pass."""
        todo = list(dict.fromkeys(ro for ro in overrides if ro and ro not in self.own_est))
        if todo:
            base = self.est.spec
            ests = kalman_estimates([self.rec] * len(todo), base.rig, specs=[base.with_(rig_overrides=ro) for ro in todo])
            self.own_est.update(zip(todo, ests))


def _beam_distance(a: tuple, b: tuple, base: Rig) -> float:
    """Squared log-ratio distance between two rigs' overrides (a key one of them lacks: the base rig's
    value; every overridden beam value is positive: masses, damping ratios, moduli)."""
    da, db = dict(a), dict(b)
    keys = sorted(set(da) | set(db))
    if not keys:
        return 0.0
    bd = base.to_dict() if any(k not in da or k not in db for k in keys) else {}
    out = 0.0
    for k in keys:
        va = np.atleast_1d(np.asarray(da[k] if k in da else dotted_get(bd, k), dtype=float))
        vb = np.atleast_1d(np.asarray(db[k] if k in db else dotted_get(bd, k), dtype=float))
        out += float(np.sum(np.log(np.maximum(np.abs(va), 1e-300) / np.maximum(np.abs(vb), 1e-300)) ** 2))
    return out


def prepare(rec: Recording, rig: Rig, role: str, horizon: float = HORIZON, seed: int = 0) -> Prepared:
    est = kalman_estimate(rec, rig)
    N = int(round(horizon / rec.dt))
    seg = make_segments(rec.n, N)
    spec = nominal_spec(rig)
    x0 = est.x[0].copy()
    x0[len(x0) // 2 :] = 0.0  # at rest at the start
    fl = truncation_floor(rec, rig, x0, seg, seed=seed)
    scale = np.array([x if np.isfinite(x) else 1.0 for x in fl["by_channel"]])
    scale = np.maximum(scale, 1.0)
    fl["residuals"] = fl["residuals"] / scale
    res = normalized_residuals(rec, predict([spec], rec, est, seg), seg, rig, scale)[0]
    S = seg.S
    allidx = np.arange(S)
    if role == "fit":
        fit_idx, val_idx = allidx, np.array([], dtype=int)
    elif role == "validate":
        fit_idx, val_idx = np.array([], dtype=int), allidx
    else:  # one recording: every third segment withheld
        val_idx = allidx[allidx % 3 == 2]
        fit_idx = allidx[allidx % 3 != 2]
        if len(val_idx) == 0:
            raise TooShortError(
                f"{rec.source}: {rec.duration:.1f} s is too short to fit and withhold data from one bag "
                f"(needs 3 prediction windows of {horizon:.0f} s, i.e. at least {3 * horizon + 0.1:.1f} s; or pass --validate BAG)"
            )
    regimes = [regime(rec, est, a, a + N + 1, rig) for a in seg.starts]
    return Prepared(
        rec=rec,
        role=role,
        est=est,
        seg=seg,
        fit_idx=fit_idx,
        val_idx=val_idx,
        nominal_res=res,
        floor=fl,
        scale=scale,
        x0=x0,
        free_nominal=free_run(spec, rec, x0),
        regimes=regimes,
        rig=rig,
    )


def regime(rec: Recording, est: KalmanEstimate, a: int, b: int, rig: Rig) -> str:
    """Label samples ``a:b``: 'hub at rest' (the encoder stays within 2 counts),
    'hub slewing' (estimated hub rate reaches :data:`SLEW_RATE`), else 'settling'."""
    enc = rec.encoder[a:b]
    if np.ptp(enc) <= 2.5 * rig.encoder_resolution:
        return "hub at rest"
    nd = est.x.shape[1] // 2
    return "hub slewing" if np.abs(est.x[a:b, nd]).max() >= SLEW_RATE else "settling"


def _pooled(res_list: list[np.ndarray]) -> float:
    ss = 0.0
    n = 0
    for r in res_list:
        ok = np.isfinite(r)
        ss += float(np.where(ok, r * r, 0.0).sum())
        n += int(ok.sum())
    return math.sqrt(ss / max(n, 1))


def _score(specs: list[ModelSpec], preps: list[Prepared], which: str, rig: Rig) -> tuple[np.ndarray, list[np.ndarray]]:
    """Pooled gap of each spec over the ``which`` ('fit' or 'val') segments of ``preps``;
    also the residual arrays per prep, (G, S', N, 4)."""
    G = len(specs)
    ss = np.zeros(G)
    cnt = np.zeros(G)
    per = []
    for p in preps:
        idx = p.fit_idx if which == "fit" else p.val_idx
        if len(idx) == 0:
            per.append(None)
            continue
        seg = p.seg.subset(idx)
        if which == "val":  # each spec from its own rig's anchors (see Prepared.estimate_for)
            p.add_estimates(list(dict.fromkeys(sp.rig_overrides for sp in specs)))
            anchor = p.estimate_for
        else:  # the nearest of the nominal rig and the beam singles' first fits (Prepared.fit_estimate_for)
            anchor = p.fit_estimate_for
        pred = predict(specs, p.rec, [anchor(sp) for sp in specs], seg)
        r = normalized_residuals(p.rec, pred, seg, rig, p.scale)
        ok = np.isfinite(r)
        ss += np.where(ok, r * r, 0.0).sum(axis=(1, 2, 3))
        cnt += ok.sum(axis=(1, 2, 3))
        per.append(r)
    return np.sqrt(ss / np.maximum(cnt, 1)), per


def _segment_robust(per: list) -> np.ndarray:
    """(G,) segment-robust fit objective in gap units: the square root of the sample-weighted
    geometric mean of the per-segment mean squares. It is the profile likelihood of residuals
    whose scale is unknown and separate per segment (``sum_s n_s log ms_s``), so one segment the
    model cannot explain anyway (a poor anchor, a drifting integrator) cannot pull the
    parameters the way it does the pooled mean square."""
    num = 0.0
    den = 0.0
    for r in per:
        if r is None:
            continue
        ok = np.isfinite(r)
        ss = np.where(ok, r * r, 0.0).sum(axis=(2, 3))  # (G, S)
        n = ok.sum(axis=(2, 3))
        ms = ss / np.maximum(n, 1)
        num = num + (n * np.log(ms + 1e-9)).sum(axis=1)
        den = den + n.sum(axis=1)
    return np.exp(0.5 * num / np.maximum(den, 1))


def _objective(specs: list[ModelSpec], preps: list[Prepared], rig: Rig, robust: bool, need_residuals: bool = True):
    """``(objective, pooled gap, residuals per prep)`` of each spec on the fit segments. Without
    ``need_residuals`` the residuals are None and a spec already scored on these preps is not predicted
    again (its segment sums are remembered on each prep)."""
    keys = [s.key() for s in specs]
    if need_residuals:
        g, per = _score(specs, preps, "fit", rig)
        _remember(keys, preps, per)
        return (_segment_robust(per) if robust else g), g, per
    todo = [i for i, k in enumerate(keys) if any(k not in p.memo for p in preps if len(p.fit_idx))]
    if todo:
        _, per = _score([specs[i] for i in todo], preps, "fit", rig)
        _remember([keys[i] for i in todo], preps, per)
    ss = np.zeros(len(specs))
    cnt = np.zeros(len(specs))
    num = np.zeros(len(specs))
    for p in preps:
        if not len(p.fit_idx):
            continue
        for i, k in enumerate(keys):
            s_seg, n_seg = p.memo[k]
            ss[i] += s_seg.sum()
            cnt[i] += n_seg.sum()
            num[i] += (n_seg * np.log(s_seg / np.maximum(n_seg, 1) + 1e-9)).sum()
    g = np.sqrt(ss / np.maximum(cnt, 1))
    return (np.exp(0.5 * num / np.maximum(cnt, 1)) if robust else g), g, None


def _remember(keys: list, preps: list[Prepared], per: list) -> None:
    for p, r in zip(preps, per):
        if r is None:
            continue
        ok = np.isfinite(r)
        s_seg = np.where(ok, r * r, 0.0).sum(axis=(2, 3))  # (G, S')
        n_seg = ok.sum(axis=(2, 3))
        for i, k in enumerate(keys):
            p.memo[k] = (s_seg[i], n_seg[i])


def _corr_length(r: np.ndarray) -> float:
    """Integrated autocorrelation length (samples) of residuals (S, N, 4), the largest channel."""
    best, tau = -1.0, 1.0
    for c in range(r.shape[-1]):
        x = r[..., c]
        ok = np.isfinite(x)
        if ok.sum() < 100:
            continue
        e = float(np.nansum(x**2))
        if e <= best:
            continue
        best = e
        z = np.where(ok, x, 0.0)
        z = z - z.mean(axis=1, keepdims=True)
        N = z.shape[1]
        f = np.fft.rfft(z, 2 * N, axis=1)
        ac = np.fft.irfft(f * f.conj(), axis=1)[:, :N].sum(axis=0)
        ac = ac / ac[0] if ac[0] > 0 else ac
        neg = np.flatnonzero(ac < 0.05)
        L = int(neg[0]) if len(neg) else N
        tau = float(1.0 + 2.0 * ac[1:L].sum())
    return max(1.0, tau)


@dataclass
class Fit:
    candidate: Candidate
    values: list[float]
    sigma: list[float | None]
    fit_gap: float
    spec: ModelSpec
    evaluations: int = 0


def fit_candidate(cand: Candidate, nominal: ModelSpec, preps: list[Prepared], rig: Rig, n_coarse: int | None = None,
                  polish: bool = False) -> Fit:
    """Fit one candidate's parameters on the fit segments (batched grid search).

    1-D: 9 grid points, then 7 around the best, then a parabolic step (tip mass,
    whose every point needs a new mode search: 7, then 5).
    2-D: 5 x 5, then 5 x 5 around the best, then a parabolic step per axis.
    ``polish``: the fine grid :data:`ZOOM_ROUNDS` times more, each around the
    last best at the last grid's spacing (batched, as the rest), then Newton
    steps on a quadratic model of the objective (:func:`_newton_polish`), for
    objectives with a narrow diagonal valley, as two effects that mask each
    other have, which one parabolic step per axis crosses instead of follows.
    """
    ps = cand.params
    dim = len(ps)
    costly = cand.costly
    nc = n_coarse or ((7 if costly else 9) if dim == 1 else 5)
    nf = (5 if costly else 7) if dim == 1 else 5
    evals = 0
    # coarse grid (in search coordinates)
    axes = [p.to_u(p.grid(nc)) for p in ps]
    pts = np.array(np.meshgrid(*axes, indexing="ij")).reshape(dim, -1).T
    vals = [[float(p.from_u(u)) for p, u in zip(ps, pt)] for pt in pts]
    robust = cand.robust
    gaps, _, _ = _objective([cand.spec(nominal, v) for v in vals], preps, rig, robust, need_residuals=False)
    evals += len(vals)
    i = int(np.argmin(gaps))
    centre = pts[i]
    steps = [ax[1] - ax[0] for ax in axes]
    # fine grid around the best cell (``polish``: twice more, each around the last best at half the spacing)
    for _ in range(ZOOM_ROUNDS + 1 if polish else 1):
        faxes = []
        for d, p in enumerate(ps):
            lo_u, hi_u = p.to_u(p.lo), p.to_u(p.hi)
            a = max(lo_u, centre[d] - steps[d])
            b = min(hi_u, centre[d] + steps[d])
            faxes.append(np.linspace(a, b, nf))
        fpts = np.array(np.meshgrid(*faxes, indexing="ij")).reshape(dim, -1).T
        fvals = [[float(p.from_u(u)) for p, u in zip(ps, pt)] for pt in fpts]
        fgaps, fpooled, _ = _objective([cand.spec(nominal, v) for v in fvals], preps, rig, robust, need_residuals=False)
        evals += len(fvals)
        J = (fgaps**2).reshape([nf] * dim)
        j = np.unravel_index(int(np.argmin(J)), J.shape)
        best_u = np.array([faxes[d][j[d]] for d in range(dim)])
        best_J = float(J[j])
        centre, steps = best_u, [(f[1] - f[0]) for f in faxes]
    if polish:
        return _newton_polish(cand, nominal, preps, rig, fpts, J.reshape(-1), np.array(steps), evals)
    # parabolic step per axis through the best point and its neighbours; curvature -> sigma
    new_u = best_u.copy()
    curv = [None] * dim
    for d in range(dim):
        k = j[d]
        if 0 < k < nf - 1:
            sl = list(j)
            ys = []
            for kk in (k - 1, k, k + 1):
                sl[d] = kk
                ys.append(float(J[tuple(sl)]))
            h = faxes[d][1] - faxes[d][0]
            c2 = (ys[0] - 2 * ys[1] + ys[2]) / h**2
            c1 = (ys[2] - ys[0]) / (2 * h)
            if c2 > 0:
                new_u[d] = best_u[d] - c1 / c2
                new_u[d] = float(np.clip(new_u[d], faxes[d][k - 1], faxes[d][k + 1]))
                curv[d] = c2
    cand_vals = [float(p.from_u(u)) for p, u in zip(ps, new_u)]
    best_vals = [float(p.from_u(u)) for p, u in zip(ps, best_u)]
    g2, p2, per = _objective([cand.spec(nominal, cand_vals)], preps, rig, robust)
    evals += 1
    if g2[0] ** 2 <= best_J:
        values, gfit, gobj = cand_vals, float(p2[0]), float(g2[0])
    else:
        values, gobj = best_vals, math.sqrt(best_J)
        gfit = float(fpooled.reshape([nf] * dim)[j])
        per = None
    # uncertainty: var(u) = 2 J / (N_eff J''), N_eff = samples / correlation length
    sig: list[float | None] = [None] * dim
    nres = sum(int(np.isfinite(r[0]).sum()) for r in (per or []) if r is not None)
    if per:
        tau = _corr_length(next(r for r in per if r is not None)[0])
        neff = max(1.0, nres / tau)
        for d in range(dim):
            if curv[d] is not None and curv[d] > 0:
                su = math.sqrt(2.0 * gobj**2 / (neff * curv[d]))
                p = ps[d]
                sig[d] = float(su * values[d]) if p.log else float(su)
    return Fit(cand, values, sig, gfit, cand.spec(nominal, values), evals)


def local_fit(cand: Candidate, nominal: ModelSpec, preps: list[Prepared], rig: Rig, values) -> Fit:
    """Refit all of ``cand``'s parameters together from ``values``: a face-centred composite design about
    them (the centre, one step either way along each axis, the 2**d corners; steps :data:`LOCAL_STEP` of
    each box), then Newton steps on the quadratic model of the objective (:func:`_newton_polish`), whose
    Hessian gives each parameter's *marginal* sigma.

    For pairs of three or more parameters, which block coordinate descent fits one effect at a time
    (a grid over all of them would cost 5**d points): the descent's values moved jointly, and the
    correlations between the two effects' parameters in the sigmas (the descent's conditional
    curvatures would overstate how well each is known)."""
    ps = cand.params
    d = len(ps)
    lo = np.array([float(p.to_u(p.lo)) for p in ps])
    hi = np.array([float(p.to_u(p.hi)) for p in ps])
    steps = LOCAL_STEP * (hi - lo)
    z = [np.zeros(d)] + [s * e for e in np.eye(d) for s in (-1.0, 1.0)]
    z += [np.array(c, dtype=float) for c in np.array(np.meshgrid(*[(-1.0, 1.0)] * d, indexing="ij")).reshape(d, -1).T]
    evals = 0
    f = None
    for _ in range(LOCAL_ROUNDS):
        u0 = np.clip(np.array([float(p.to_u(max(v, p.lo) if p.log else v)) for p, v in zip(ps, values)]), lo, hi)
        pts = np.array([np.clip(u0 + zz * steps, lo, hi) for zz in z])
        vals = [[float(p.from_u(u)) for p, u in zip(ps, pt)] for pt in pts]
        gaps, _, _ = _objective([cand.spec(nominal, v) for v in vals], preps, rig, cand.robust, need_residuals=False)
        f = _newton_polish(cand, nominal, preps, rig, pts, np.asarray(gaps) ** 2, steps, evals + len(vals))
        evals = f.evaluations
        u1 = np.array([float(p.to_u(max(v, p.lo) if p.log else v)) for p, v in zip(ps, f.values)])
        if np.all(np.abs(u1 - u0) <= steps * (1.0 + 1e-9)):  # the minimum lies within the design: done
            break
        values = f.values  # it moved beyond the design (a descent far from the joint minimum): again there
    return f


def _total_sigma(cons: dict, curv: dict) -> tuple[dict, dict, dict]:
    """(curvature sigmas, total sigmas, their degrees of freedom): the total adds in quadrature the sample
    spread (n - 1) of the values the fit bag and each validation bag give alone, the part of the error that
    depends on the excitation (on the development seeds the curvature alone held the truth in 15 of 36 95 %
    intervals, with the spread 38 of 41).

    A spread over three bags is itself uncertain (two degrees of freedom): the total's degrees of freedom
    follow Welch-Satterthwaite, ``nu = total^4 / (spread^4 / (n - 1))`` (the curvature's are taken as
    many), and a 95 % interval takes Student's quantile at ``nu`` (:func:`_intervals_95`), 4.30 for a
    spread alone over three bags where 1.96 would hold 81 % of normal errors."""
    total, dof = {}, {}
    for name, v0 in cons["fit_bag"].items():
        vals = [v0] + [r["values"][name] for r in cons["by_bag"]]
        spread = float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0
        s0 = curv.get(name)
        # without a curvature, a spread of nothing (each bag's refit left the value where it started: a
        # rough objective, no Newton step taken) is no sigma at all, not a zero one
        moved = spread > 1e-9 * max(abs(float(v0)), 1e-300)
        total[name] = math.hypot(s0 or 0.0, spread) if (s0 is not None or moved) else None
        if total[name] is None:
            dof[name] = None
        elif moved:
            dof[name] = (len(vals) - 1) * (total[name] / spread) ** 4
        else:
            dof[name] = math.inf
    return dict(curv), total, dof


def _intervals_95(params: dict, sigma: dict, dof: dict | None, box: dict | None = None) -> dict:
    """``value -+ t sigma`` per parameter, ``t`` Student's 97.5 % quantile at the sigma's degrees of freedom
    (1.96 where they are unknown or many), cut to the parameter's search box ``box[name] = (lo, hi)`` where
    given (the values the candidate can take: a presliding angle is positive, a break-away ratio at least
    1; with one validation bag the spread has one degree of freedom, t = 12.7, and the published case's
    presliding interval reached -1.3e-4 rad); ``None`` without a sigma."""
    from scipy.stats import t as student

    out = {}
    for name, v in params.items():
        s = (sigma or {}).get(name)
        if s is None or not math.isfinite(s):
            out[name] = None
            continue
        nu = (dof or {}).get(name)
        q = 1.959963984540054 if nu is None or not math.isfinite(nu) else float(student.ppf(0.975, nu))
        lo, hi = float(v) - q * s, float(v) + q * s
        if box and name in box:
            lo, hi = max(lo, float(box[name][0])), min(hi, float(box[name][1]))
        out[name] = [lo, hi]
    return out


def _narrowed(cand: Candidate, values, share: float = CONSISTENCY_BOX) -> Candidate:
    """``cand`` with its search box cut to ``share`` of its width about ``values`` (search coordinates):
    a refit that only has to say whether another bag agrees (a value at the cut edge is far off anyway)."""
    ps = []
    for p, v in zip(cand.params, values):
        lo_u, hi_u = float(p.to_u(p.lo)), float(p.to_u(p.hi))
        half = 0.5 * share * (hi_u - lo_u)
        u = float(p.to_u(max(v, p.lo) if p.log else v))
        a, b = max(lo_u, u - half), min(hi_u, u + half)
        ps.append(replace(p, lo=float(p.from_u(a)), hi=float(p.from_u(b))))
    return replace(cand, params=tuple(ps))


def _consistency(cand: Candidate, values, sigma, nominal: ModelSpec, val_preps: list[Prepared], rig: Rig,
                 n_coarse: int | None = None, local: bool = False) -> dict:
    """``cand`` refitted on each validation bag alone (its withheld segments), against the fit-bag values:
    per bag the values, their sigmas and how many combined sigmas they lie from the fit bag's.

    ``local``: each refit is a :func:`local_fit` from the fit-bag values (pairs of three or more
    parameters), not a grid over the narrowed box.

    An effect of the rig has one value whatever the excitation; an effect stretched over a wrong model
    (another beam) takes the value each excitation needs: a one-mode Ritz plant's strain gain comes out
    0.906 on pulses and 0.866 on steps, 12 sigma apart, a real 1.09 strain gain 1.095 and 1.091."""
    rows = []
    zmax = None
    narrow = _narrowed(cand, values)
    for p in val_preps:
        if p.role != "validate":
            continue
        q = replace(p, fit_idx=p.val_idx)
        q.own_est = p.own_est  # a cache of filters by rig: shared
        ref = cand.spec(nominal, values).rig_overrides
        if ref:  # anchored as the fit bag's fit was (Prepared.fit_estimate_for)
            q.add_fit_refs([ref])
        if local:
            f = local_fit(cand, nominal, [q], rig, values)
        else:
            f = fit_candidate(narrow, nominal, [q], rig, None, polish=n_coarse is not None)
        zs = {}
        for par, v0, s0, v1, s1 in zip(cand.params, values, sigma, f.values, f.sigma):
            if s0 is None or s1 is None or not (s0 > 0 or s1 > 0):
                zs[par.name] = None
                continue
            zs[par.name] = round(abs(v1 - v0) / math.hypot(s0, s1), 2)
        rows.append({"bag": p.rec.source, "values": {par.name: float(v) for par, v in zip(cand.params, f.values)},
                     "sigma": {par.name: s for par, s in zip(cand.params, f.sigma)}, "z": zs,
                     "fit_gap": round(f.fit_gap, 4)})
        known = [z for z in zs.values() if z is not None]
        if known:
            zmax = max(known) if zmax is None else max(zmax, max(known))
    return {"fit_bag": {par.name: float(v) for par, v in zip(cand.params, values)}, "by_bag": rows, "max_z": zmax}


def _form_check(after: list[np.ndarray], nominal: list[np.ndarray], preps: list[Prepared]) -> dict:
    """Each validation bag's channels with a model against the nominal one: the worst ratio of
    channel gaps (after / nominal), over channels above :data:`FORM_CHANNEL_MIN` floors after.

    An effect that is there brings every channel toward its floor; a vocabulary effect stretched
    over a wrong structure (another beam model) buys one channel with another, and this ratio
    says where: the bag, the channel, both gaps."""
    worst = {"worst_ratio": 0.0, "bag": None, "channel": None, "nominal": None, "after": None}
    for p, ra, rn in zip(preps, after, nominal):
        for ch, a, n in zip(CHANNELS, gap_by_channel(ra), gap_by_channel(rn)):
            if not (np.isfinite(a) and np.isfinite(n)) or n <= 0 or a < FORM_CHANNEL_MIN:
                continue
            if a / n > worst["worst_ratio"]:
                worst = {"worst_ratio": round(float(a / n), 4), "bag": p.rec.source, "channel": ch,
                         "nominal": round(float(n), 4), "after": round(float(a), 4)}
    return worst


def _quadratic(z: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares quadratic ``y ~ c + b.z + z.H.z / 2`` over points ``z`` (n, d): (b, H)."""
    n, d = z.shape
    pairs = [(i, k) for i in range(d) for k in range(i, d)]
    A = np.column_stack([np.ones(n), z] + [z[:, i] * z[:, k] for i, k in pairs])
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    b = coef[1 : 1 + d]
    H = np.zeros((d, d))
    for (i, k), c in zip(pairs, coef[1 + d :]):
        H[i, k] += c
        H[k, i] += c
    return b, H  # the diagonal got 2 c: the Hessian of c z_i^2


def _newton_polish(cand, nominal, preps, rig, pts: np.ndarray, J: np.ndarray, steps: np.ndarray, evals: int,
                   rounds: int = 3) -> Fit:
    """Quadratic model of the objective over the last grid (and each new point), Newton steps to its
    minimum; the Hessian gives the *marginal* uncertainty of each parameter (a masked pair's values
    trade along a valley: the curvature along one axis alone would overstate how well each is known)."""
    ps = cand.params
    lo = np.array([float(p.to_u(p.lo)) for p in ps])
    hi = np.array([float(p.to_u(p.hi)) for p in ps])
    P, Y = [*pts], [*J]
    k = int(np.argmin(Y))
    best_u, best_J = np.array(P[k]), float(Y[k])
    last = None
    H = None  # the last positive definite Hessian (a later round's model, fitted where the points crowd
    # along the last Newton step, can lose it; its curvature is still the one about the minimum)
    for _ in range(rounds):
        z = (np.array(P) - best_u) / steps
        near = np.argsort(Y)[: max(len(pts), 3 * len(ps) * len(ps))]
        b, Hr = _quadratic(z[near], np.array(Y)[near])
        try:
            ok = bool(np.all(np.linalg.eigvalsh(Hr) > 0))
        except np.linalg.LinAlgError:
            ok = False
        if not ok:
            break
        H = Hr
        # along the Newton step, batched (the flat direction's curvature is the least well known)
        step = np.linalg.solve(H, -b) * steps
        us = [np.clip(best_u + t * step, lo, hi) for t in LINE_FRACTIONS]
        vs = [[float(p.from_u(x)) for p, x in zip(ps, u)] for u in us]
        g, pooled, per_all = _objective([cand.spec(nominal, v) for v in vs], preps, rig, cand.robust)
        evals += len(vs)
        P.extend(us)
        Y.extend(float(x) ** 2 for x in g)
        i = int(np.argmin(g))
        if float(g[i]) ** 2 < best_J:
            per = [None if r is None else r[i : i + 1] for r in per_all]
            best_u, best_J, last = us[i], float(g[i]) ** 2, (float(pooled[i]), per)
        else:
            break
    values = [float(p.from_u(x)) for p, x in zip(ps, best_u)]
    if last is None:
        _, pooled, per = _objective([cand.spec(nominal, values)], preps, rig, cand.robust)
        evals += 1
        last = (float(pooled[0]), per)
    gfit, per = last
    sig: list[float | None] = [None] * len(ps)
    if H is not None and per:
        tau = _corr_length(next(r for r in per if r is not None)[0])
        nres = sum(int(np.isfinite(r[0]).sum()) for r in per if r is not None)
        neff = max(1.0, nres / tau)
        cov_z = 2.0 * best_J / neff * np.linalg.inv(H)  # in grid steps; J(z) = gap^2
        for d, p in enumerate(ps):
            su = math.sqrt(max(cov_z[d, d], 0.0)) * steps[d]
            sig[d] = float(su * values[d]) if p.log else float(su)
    return Fit(cand, values, sig, gfit, cand.spec(nominal, values), evals)


def _windows_modes(p: Prepared, preds: np.ndarray, names: list[str]) -> list[dict]:
    """Modes per prediction segment: the recording's mean gauge strain and (where the
    spot stays in range) PSD, against each model's re-anchored prediction of them.

    ``preds`` (G, S, N, 4) are the predictions of the models ``names``. Modes weaker
    than 5 A/D steps are ignored; each segment keeps its regime label."""
    rec = p.rec
    rig = p.rig
    dt = rec.dt
    idx = p.seg.sample_index()
    amin = {"strain": 5.0 * rig.strain_lsb, "psd": 5.0 * rig.psd_lsb}
    out = []
    for s, a in enumerate(p.seg.starts):
        ii = idx[s]
        sig = {"strain": (0.5 * (rec.strain_a[ii] + rec.strain_b[ii]), 0.5 * (preds[:, s, :, 1] + preds[:, s, :, 2]))}
        if rec.psd_valid[ii].all():
            sig["psd"] = (rec.psd_x[ii], preds[:, s, :, 3])
        w = {"t0": round(float(rec.t[ii[0]]), 3), "t1": round(float(rec.t[ii[-1]]), 3), "regime": p.regimes[s]}
        for key, (yr, ys) in sig.items():
            w[key] = {"real": modal_estimate(yr, dt, min_amplitude=amin[key])}
            for g, nm in enumerate(names):
                w[key][nm] = modal_estimate(ys[g], dt, min_amplitude=amin[key])
        out.append(w)
    return out


def _mode_summary(windows: list[dict], names: list[str]) -> list[dict]:
    """Per signal and regime: the strongest mode in the first (0.3-3.5 Hz) and second
    (3.5-20 Hz) band, median over the windows where the recording shows one."""
    out = []
    for key in ("strain", "psd"):
        for regime in ("hub at rest", "settling", "hub slewing"):
            ws = [w for w in windows if w["regime"] == regime and key in w and w[key]["real"]]
            for band, (lo, hi) in (("first", (0.3, 3.5)), ("second", (3.5, 20.0))):
                def pick(ms):
                    c = [m for m in ms if lo <= m["hz"] < hi]
                    return max(c, key=lambda m: m["amplitude"]) if c else None

                rows = [(pick(w[key]["real"]), {nm: pick(w[key][nm]) for nm in names}) for w in ws]
                rows = [r for r in rows if r[0] is not None]
                if not rows:
                    continue
                d = {
                    "signal": "mean strain" if key == "strain" else "psd",
                    "regime": regime,
                    "mode": band,
                    "windows": len(rows),
                    "real_hz": round(float(np.median([r[0]["hz"] for r in rows])), 3),
                    "real_damping": round(float(np.median([r[0]["damping"] for r in rows])), 4),
                }
                for nm in names:
                    hz = [r[1][nm]["hz"] for r in rows if r[1][nm] is not None]
                    zz = [r[1][nm]["damping"] for r in rows if r[1][nm] is not None]
                    d[f"{nm}_hz"] = round(float(np.median(hz)), 3) if hz else None
                    d[f"{nm}_damping"] = round(float(np.median(zz)), 4) if zz else None
                out.append(d)
    return out


@dataclass
class Diagnosis:
    """Everything :func:`diagnose` found; :meth:`to_json` gives the contract's document."""

    doc: dict
    preps: list[Prepared]
    fits: dict[str, Fit]
    winner_spec: ModelSpec | None
    combo_spec: ModelSpec | None
    rig: Rig
    val_res: dict[str, list]  # effect -> residual arrays on the withheld segments

    def to_json(self) -> dict:
        return self.doc


@single_blas_thread
def diagnose(
    fit: Recording,
    validate: Sequence[Recording] = (),
    rig: Rig | None = None,
    *,
    horizon: float = HORIZON,
    effects: Sequence[str] = EFFECTS,
    progress: Callable[[str], None] | None = None,
    seed: int = 0,
    identification: dict | None = None,
) -> Diagnosis:
    """Diagnose the gap between the nominal model and ``fit`` (and ``validate``).

    Parameters
    ----------
    fit : Recording
        The recording the candidates are fitted on (the "real bag").
    validate : sequence of Recording
        Other runs of the same rig; the gap before/after is measured on
        them. Without them, every third segment of ``fit`` is withheld.
    effects : names of the candidates to try (default: all of the vocabulary's effects).
    progress : callable, optional
        Called with one line per stage (the CLI prints them on stderr).
    identification : dict, optional
        The document of :func:`hubbeam_ros.gap.identify.identify_bags` over the identification
        experiment's bags (``hubbeam diagnose --experiment BAG``): a PSD tilt it pins down joins the
        verdict (:func:`_experiment_tilt`), which pointing bags alone cannot see.
    """
    t_start = time.perf_counter()
    rig = rig if rig is not None else load_rig()
    fit.check()
    for v in validate:
        v.check()
    _log(progress, f"preparing {fit.source} ({fit.duration:.1f} s): Kalman anchors, nominal predictions, floor")
    preps = [prepare(fit, rig, "fit" if validate else "fit+validate", horizon, seed)]
    for i, v in enumerate(validate):
        _log(progress, f"preparing validation {v.source} ({v.duration:.1f} s)")
        preps.append(prepare(v, rig, "validate", horizon, seed + 1 + i))
    fit_preps = [p for p in preps if len(p.fit_idx)]
    val_preps = [p for p in preps if len(p.val_idx)]
    nominal = nominal_spec(rig)
    cands = [c for c in candidates(nominal) if c.effect in effects]
    fits: dict[str, Fit] = {}
    for c in cands:
        t0 = time.perf_counter()
        f = fit_candidate(c, nominal, fit_preps, rig)
        fits[c.effect] = f
        _log(
            progress,
            f"  fitted {c.effect:<18} " + ", ".join(f"{p.name}={v:.4g}" for p, v in zip(c.params, f.values))
            + f"  fit gap {f.fit_gap:.2f}  ({f.evaluations} variants, {time.perf_counter() - t0:.1f} s)",
        )
    # a beam single's first fit anchors the fit segments of the specs near it (Prepared.fit_estimate_for),
    # and the beam singles are fitted again from there: the nominal filter's states of a heavier tip are
    # off (on the withheld data each spec has its own anchors anyway)
    refs = list(dict.fromkeys(fits[c.effect].spec.rig_overrides for c in cands if fits[c.effect].spec.rig_overrides))
    if refs:
        t0 = time.perf_counter()
        for p in fit_preps:
            p.add_fit_refs(refs)
        for c in cands:
            if fits[c.effect].spec.rig_overrides:
                f = fit_candidate(c, nominal, fit_preps, rig)
                fits[c.effect] = f
                _log(progress, f"  refitted {c.effect:<16} " + ", ".join(f"{p.name}={v:.4g}" for p, v in zip(c.params, f.values))
                     + f"  fit gap {f.fit_gap:.2f}  (anchored by the first fit's rig)")
        _log(progress, f"  beam singles refitted from their own anchors ({time.perf_counter() - t0:.1f} s)")
    # score on withheld data
    specs = [nominal] + [fits[c.effect].spec for c in cands]
    vgaps, vper = _score(specs, val_preps, "val", rig)
    fgaps_nom, _ = _score([nominal], fit_preps, "fit", rig)
    gap_before = float(vgaps[0])
    floor_val = _pooled([p.floor["residuals"][:, p.val_idx] for p in val_preps])
    floor_fit = _pooled([p.floor["residuals"][:, p.fit_idx] for p in fit_preps])
    val_res = {"nominal": [r[0] for r in vper if r is not None]}
    ranking = []
    for i, c in enumerate(cands):
        f = fits[c.effect]
        val_res[c.effect] = [r[i + 1] for r in vper if r is not None]
        ranking.append(
            {
                "effect": c.effect,
                "gap_after": round(float(vgaps[i + 1]), 4),
                "params": {p.name: float(v) for p, v in zip(c.params, f.values)},
                "param_sigma": {p.name: s for p, s in zip(c.params, f.sigma)},
                "units": {p.name: p.unit for p in c.params},
                "fit_gap": round(f.fit_gap, 4),
                "share_closed": _share(gap_before, float(vgaps[i + 1]), floor_val),
                "form": _form_check(val_res[c.effect], val_res["nominal"], val_preps),
            }
        )
    ranking.sort(key=lambda d: d["gap_after"])
    best = ranking[0]
    # two effects at once: the pairs among the best singles, refitted jointly (gap/pairs.py)
    pair_rows: list[dict] = []
    pair_specs: dict[str, ModelSpec] = {}
    pair_fits: dict[str, PairFit] = {}
    if gap_before > NONE_MARGIN * floor_val and len(ranking) >= 2:
        # screen: every other effect fitted on top of the best single; the best PAIR_TOP - 1 of the screen
        # by fit gap, and the pair of the next two singles, are then refitted jointly
        first = fits[ranking[0]["effect"]]
        screened = []
        for r in ranking[1:]:
            b = fits[r["effect"]].candidate
            if compatible(first.candidate, b):
                if len(first.candidate.params) + len(b.params) == 2:  # masked pairs need both at once
                    # the first about its single fit (CONSISTENCY_BOX of its box), the second over all of its
                    # box: on the whole of both, the coarse grid's steps (a factor of 1.7 in tip mass, 7.5 ms
                    # of delay) passed a true 0.036 kg tip with a 4.6 ms delay by (development seed 31)
                    fb = fit_candidate(joint_candidate(_narrowed(first.candidate, first.values), b), nominal, fit_preps, rig)
                else:
                    fb = fit_candidate(b, first.spec, fit_preps, rig)
                screened.append((fb.fit_gap, first, fits[r["effect"]], fb.spec))
        # the screen's best by fit gap (choosing on the withheld data too was tried: it let a 0.994 strain
        # gain ride on a true tip mass, the withheld data then no longer an independent judge of the pair)
        todo = [(a, b) for _, a, b, _ in sorted(screened, key=lambda x: x[0])[: PAIR_TOP - 1]]
        if len(ranking) >= 3:
            a, b = fits[ranking[1]["effect"]], fits[ranking[2]["effect"]]
            if compatible(a.candidate, b.candidate):
                todo.append((a, b))
        # and the pairs that can mask one another (one signal, gap/pairs.py), whatever the singles say
        todo += [(fits[a.effect], fits[b.effect]) for a, b in masking_pairs([f.candidate for f in fits.values()])]
        for a, b in todo:
            name = "+".join(sorted((a.candidate.effect, b.candidate.effect)))
            if name in pair_fits:
                continue
            t0 = time.perf_counter()
            pf = fit_pair(a.candidate, b.candidate, a.values, nominal,
                          lambda c, base, n=None: fit_candidate(c, base, fit_preps, rig, n, polish=n is not None),
                          polish_joint=lambda c, v: local_fit(c, nominal, fit_preps, rig, v))
            spec = pf.spec.with_(label=name)
            pair_fits[name], pair_specs[name] = pf, spec
            _log(progress, f"  fitted pair {name:<34} fit gap {pf.fit_gap:.2f}  ({pf.evaluations} variants, "
                           f"{time.perf_counter() - t0:.1f} s)")
        if pair_specs:
            names = list(pair_specs)
            g, pper = _score([pair_specs[n] for n in names], val_preps, "val", rig)
            for k, n in enumerate(names):
                pf = pair_fits[n]
                val_res[n] = [r[k] for r in pper if r is not None]
                pair_rows.append({
                    "effects": pf.names,  # most important first: the better single first
                    "effect": n,
                    "gap_after": round(float(g[k]), 4),
                    "params": {**{p.name: float(v) for p, v in zip(pf.first.params, pf.values_first)},
                               **{p.name: float(v) for p, v in zip(pf.second.params, pf.values_second)}},
                    "param_sigma": dict(zip([p.name for p in pf.first.params + pf.second.params],
                                            pf.sigma or [None] * (len(pf.first.params) + len(pf.second.params)))),
                    "fit_gap": round(pf.fit_gap, 4),
                    "share_closed": _share(gap_before, float(g[k]), floor_val),
                    "form": _form_check(val_res[n], val_res["nominal"], val_preps),
                })
            pair_rows.sort(key=lambda d: d["gap_after"])
    best_pair = pair_rows[0] if pair_rows else None
    # a pair earns its second effect on withheld data: it closes PAIR_MIN_GAIN of what the best single leaves
    # above the floor, and gains at least the floor's own uncertainty (NONE_MARGIN - 1 floors), so that a
    # single already near the floor needs a pair that reaches below it (a 3.4 ms delay under a 0.033 kg tip:
    # the tip alone 1.17 floors, the pair 0.85; development seed 14; it was barred outright before)
    need = best["gap_after"] - max(PAIR_MIN_GAIN * max(best["gap_after"] - floor_val, 0.0), (NONE_MARGIN - 1.0) * floor_val)
    pair_earns = best_pair is not None and best_pair["gap_after"] <= need and gap_before > NONE_MARGIN * floor_val
    combo = None
    if best_pair is not None:
        combo = {"effects": best_pair["effects"], "gap_after": best_pair["gap_after"],
                 "beats_best": bool(pair_earns), "needed": round(need, 4)}
    combo_spec = pair_specs[best_pair["effect"]] if pair_earns else None
    # is the explanation a constant of the rig? its parameters refitted on each validation bag alone
    consistency = {}
    if gap_before > NONE_MARGIN * floor_val:
        t0 = time.perf_counter()
        bf = fits[best["effect"]]
        consistency[best["effect"]] = _consistency(bf.candidate, bf.values, bf.sigma, nominal, val_preps, rig)
        if pair_earns:
            pf = pair_fits[best_pair["effect"]]
            # two one-parameter effects: a grid over the narrowed box (a masked pair's narrow valley), unless one
            # of them is a tip mass, whose every point finds new beam modes (dev seed 31: 9.9 s on two bags)
            two = len(pf.first.params) + len(pf.second.params) == 2 and not (pf.first.costly or pf.second.costly)
            consistency[best_pair["effect"]] = _consistency(
                joint_candidate(pf.first, pf.second), pf.values_first + pf.values_second,
                pf.sigma or [None] * (len(pf.first.params) + len(pf.second.params)),
                nominal, val_preps, rig, JOINT_GRID if two else None, local=not two)
        _log(progress, "  refitted on each validation bag: " + "; ".join(
            f"{k} {c['max_z']:.1f} sigma apart at most" for k, c in consistency.items() if c.get("max_z") is not None)
            + f" ({time.perf_counter() - t0:.1f} s)")
    excess = gap_before / floor_val if floor_val > 0 else float("inf")
    share = _share(gap_before, best["gap_after"], floor_val)
    if gap_before <= NONE_MARGIN * floor_val:
        effect, reason = "none", f"the nominal gap {gap_before:.2f} is within {NONE_MARGIN:.2f} x the floor {floor_val:.2f}"
    elif pair_earns and (_share(gap_before, best_pair["gap_after"], floor_val) or 0.0) >= MIN_SHARE:
        effect = best_pair["effect"]
        pshare = _share(gap_before, best_pair["gap_after"], floor_val)
        reason = (f"{' + '.join(best_pair['effects'])} refitted together close {pshare:.0%} of the above-floor gap; "
                  f"the pair earns its second effect on withheld data ({best_pair['gap_after']:.2f} against "
                  f"{best['effect']} alone {best['gap_after']:.2f}, needed <= {need:.2f})")
    elif share is not None and share >= MIN_SHARE:
        effect = best["effect"]
        reason = f"{effect} closes {share:.0%} of the above-floor gap (runner-up {ranking[1]['effect']} {ranking[1]['gap_after']:.2f})"
        if best_pair is not None:
            reason += (f"; the best pair ({' + '.join(best_pair['effects'])}, {best_pair['gap_after']:.2f}) does not "
                       f"earn a second effect (needed <= {need:.2f})")
    elif gap_before <= UNEXPLAINED_MIN * floor_val:
        effect = "none"
        reason = (
            f"no candidate closes {MIN_SHARE:.0%} of the small excess over the floor (nominal gap {gap_before:.2f}, "
            f"within {UNEXPLAINED_MIN:.1f} x the floor {floor_val:.2f}); best {best['effect']} closes {0 if share is None else share:.0%}"
        )
    else:
        effect = "unexplained"
        reason = f"the best candidate ({best['effect']}) closes only {0 if share is None else share:.0%} of the above-floor gap"
    def row_of(name: str) -> dict:
        """The pair row or the ranking row of ``name`` ({} for none / unexplained)."""
        if best_pair is not None and name == best_pair["effect"]:
            return best_pair
        return next((r for r in ranking if r["effect"] == name), {})

    # model-form honesty: an explanation whose value depends on the bag is not an effect of the rig
    cons = consistency.get(effect)
    e_gap = row_of(effect).get("gap_after")
    if (cons is not None and cons.get("max_z") is not None and cons["max_z"] > CONSISTENCY_MAX_Z
            and e_gap is not None and e_gap > FORM_GAP_MIN * floor_val):
        row = max(cons["by_bag"], key=lambda r: max([z for z in r["z"].values() if z is not None], default=0.0))
        par = max((k for k, z in row["z"].items() if z is not None), key=lambda k: row["z"][k])
        reason = (f"{effect} would close the gap ({reason}), but it is not a constant of the rig: refitted on "
                  f"{row['bag']} alone its {par} is {row['values'][par]:.4g} against {cons['fit_bag'][par]:.4g} on the "
                  f"fit bag, {row['z'][par]:.1f} sigma apart (more than {CONSISTENCY_MAX_Z:g}), and it leaves "
                  f"{e_gap:.2f} floors (more than {FORM_GAP_MIN:g}): the structure of the model is off, not one of "
                  f"its parameters")
        form = row_of(effect).get("form")
        if form and form.get("channel"):
            reason += (f"; with it, the worst channel is {form['channel']} of {form['bag']} "
                       f"({form['nominal']:.2f} -> {form['after']:.2f} floors)")
        effect = "unexplained" if gap_before > UNEXPLAINED_MIN * floor_val else "none"
    # model-form honesty: an explanation that needs a value on the bound of its search box (the range the
    # vocabulary admits) and still leaves more than FORM_GAP_MIN floors is stretched over a structure it does
    # not have (a tip mass of 2.5 x the datasheet's standing in for a softer beam); its sigma is unknown there,
    # so the consistency rule above cannot judge it
    e_row = row_of(effect)
    e_gap = e_row.get("gap_after")
    pinned = _on_bound(cands, e_row.get("params") or {}) if effect not in ("none", "unexplained") else []
    if pinned and e_gap is not None and e_gap > FORM_GAP_MIN * floor_val:
        name, v, bound = pinned[0]
        reason = (f"{effect} would close the gap ({reason}), but its {name} sits on the {bound} bound of its search "
                  f"range ({v:.4g}) and it still leaves {e_gap:.2f} floors (more than {FORM_GAP_MIN:g}): the effect is "
                  f"stretched over a structure the model does not have, not found")
        form = e_row.get("form")
        if form and form.get("channel"):
            reason += (f"; with it, the worst channel is {form['channel']} of {form['bag']} "
                       f"({form['nominal']:.2f} -> {form['after']:.2f} floors)")
        effect = "unexplained" if gap_before > UNEXPLAINED_MIN * floor_val else "none"
    # intervals: the curvature's sigma and the spread of the values the bags give, together
    sig_curv = None
    sig_total = None
    sig_dof = None
    cons = consistency.get(effect)
    if cons is not None:
        sig_curv, sig_total, sig_dof = _total_sigma(cons, row_of(effect).get("param_sigma", {}))
    is_pair = best_pair is not None and effect == best_pair["effect"]
    gap_after = gap_before if effect in ("none", "unexplained") else (best_pair["gap_after"] if is_pair else best["gap_after"])
    winner_spec = fits[effect].spec if effect in fits else (pair_specs[effect] if is_pair else None)
    if is_pair:
        params = best_pair["params"]
        sig = best_pair["param_sigma"]
    else:
        params = best["params"] if effect == best["effect"] else {}
        sig = best["param_sigma"] if effect == best["effect"] else {}
    names = list(best_pair["effects"]) if is_pair else [] if effect in ("none", "unexplained") else [effect]
    # the identification experiment: a tilt its rests pin down joins the verdict (pointing bags cannot see it)
    exp_tilt = _experiment_tilt(identification)
    if exp_tilt is not None and effect != "unexplained" and "psd_tilt" not in names:
        names.append("psd_tilt")  # last: it closes none of the gap the pointing bags show
        effect = "+".join(sorted(names)) if len(names) > 1 else "psd_tilt"
        params = {**params, "tilt": exp_tilt["tilt"]}
        sig = {**(sig_total if sig_total is not None else sig), "tilt": exp_tilt["sigma"]}
        sig_total = sig if sig_total is not None else None
        sig_curv = None if sig_curv is None else {**sig_curv, "tilt": exp_tilt["sigma"]}
        sig_dof = None if sig_dof is None else {**sig_dof, "tilt": math.inf}
        winner_spec = (winner_spec or nominal).with_(psd_scale=exp_tilt["scale"], label=effect)
        lo, hi = exp_tilt["tilt_deg_95"]
        reason += (f"; the identification experiment pins the PSD scale at {exp_tilt['scale']:.5f} (95 % "
                   f"[{exp_tilt['scale_95'][0]:.5f}, {exp_tilt['scale_95'][1]:.5f}], {exp_tilt['n_points']} rests on "
                   f"{exp_tilt['n_cells']} encoder counts): a PSD tilt of {math.degrees(exp_tilt['tilt']):.2f} deg "
                   f"(95 % [{lo:.2f}, {hi:.2f}]), which the pointing bags cannot see")
    elif exp_tilt is not None and effect == "unexplained":
        reason += (f"; the identification experiment also finds a PSD tilt of {math.degrees(exp_tilt['tilt']):.2f} deg, "
                   f"not named while the rest of the gap is unexplained")
    verdict = {
        "effect": effect,
        "gap_before": round(gap_before, 4),
        "gap_after": round(gap_after, 4),
        "floor": round(floor_val, 4),
        "shrink": round(1.0 - gap_after / gap_before, 4) if gap_before > 0 else 0.0,
        "share_closed": _share(gap_before, gap_after, floor_val),
        "excess_over_floor": round(excess, 4),
        "effects": names,
        "params": params,
        "param_sigma": sig_total if sig_total is not None else sig,
        "param_sigma_curvature": sig_curv if sig_curv is not None else sig,
        "sigma_from": ("curvature and the spread over the bags" if sig_total is not None else "curvature only"),
        "param_interval_95": _intervals_95(params, sig_total if sig_total is not None else sig, sig_dof,
                                           {p.name: (p.lo, p.hi) for c in cands for p in c.params}),
        "reason": reason,
        "form": row_of(effect).get("form"),
        "measured_on": [p.rec.source + ("" if p.role == "validate" else " (withheld segments)") for p in val_preps],
    }
    if combo is not None:
        verdict["best_two"] = combo
    doc = {
        "verdict": verdict,
        "ranking": ranking,
        "pairs": pair_rows,
        "consistency": consistency,
        "localization": _localization(preps, rig, None if winner_spec is None else (effect, winner_spec)),
        "identifiability": {**_identifiability(preps, rig),
                            **({"experiment": _experiment_summary(identification)} if identification else {})},
        "metric": {
            "name": "pooled normalized multi-step-ahead prediction RMS",
            "definition": "sqrt(sum over valid (channel, sample) of ((reading - prediction) / sigma_channel)^2 / count); "
            "predictions re-anchored to a Kalman estimate every horizon_s; sigma_channel = datasheet noise and quantisation RMS",
            "horizon_s": horizon,
            "sigma": dict(zip(CHANNELS, [float(s) for s in _sig(rig)])),
            "floor_fit": round(floor_fit, 4),
            "gap_before_fit": round(float(fgaps_nom[0]), 4),
        },
        "bags": [
            {"source": p.rec.source, "role": p.role, "duration_s": round(p.rec.duration, 3), "segments": p.seg.S,
             "psd_in_range": round(float(p.rec.psd_valid.mean()), 4)}
            for p in preps
        ],
        "elapsed_s": round(time.perf_counter() - t_start, 2),
    }
    _log(progress, f"verdict: {effect} ({reason}); gap {gap_before:.2f} -> {gap_after:.2f}, floor {floor_val:.2f}")
    return Diagnosis(doc, preps, fits, winner_spec, combo_spec, rig, val_res)


def _on_bound(cands: Sequence[Candidate], params: dict) -> list[tuple[str, float, str]]:
    """The parameters among ``params`` that sit on a bound of their candidate's search box (within 1e-6 of
    its width in search coordinates): ``(name, value, 'lower' | 'upper')``."""
    box = {p.name: p for c in cands for p in c.params}
    out = []
    for name, v in params.items():
        p = box.get(name)
        if p is None:
            continue
        lo, hi = float(p.to_u(p.lo)), float(p.to_u(p.hi))
        u = float(p.to_u(max(v, p.lo) if p.log else v))
        tol = 1e-6 * (hi - lo)
        if u <= lo + tol:
            out.append((name, float(v), "lower"))
        elif u >= hi - tol:
            out.append((name, float(v), "upper"))
    return out


def _experiment_tilt(ident: dict | None) -> dict | None:
    """The PSD tilt the identification experiment pins down, or None: its rests must pin the scale with
    a 95 % interval above 1 (``tilt_found`` of :func:`hubbeam_ros.gap.identify.psd_scale_from_rest`: a
    level PSD reads at scale 1, a tilted one at 1/cos(tilt) > 1, so an interval that holds 1 is no
    evidence of a tilt)."""
    if not ident:
        return None
    e = ident.get("psd_scale") or {}
    if not e.get("tilt_found") or e.get("scale") is None:
        return None
    lo, hi = (float(x) for x in e["scale_95"])
    scale = float(e["scale"])
    tilt = math.radians(float(e["tilt_deg"]))  # identify's tilt of this scale (its one home)
    sigma = float(e["sigma"]) / (scale * math.tan(tilt)) if e.get("sigma") else None  # d scale / d tilt = scale tan(tilt)
    return {"tilt": tilt, "sigma": sigma, "scale": scale, "scale_95": [lo, hi], "tilt_deg_95": list(e["tilt_deg_95"]),
            "n_points": int(e.get("n_points", 0)), "n_cells": int(e.get("n_cells", 0))}


def _experiment_summary(ident: dict) -> dict:
    """What the identification experiment's bags gave (the PSD scale, the probe's stiffness), for the document."""
    e = dict(ident.get("psd_scale") or {})
    e.pop("posterior", None)
    return {"bags": list(ident.get("bags", [])), "psd_tilt": e,
            "presliding": [{k: v for k, v in p.items() if k in ("bag", "k_p", "k_p_95", "cycles", "reason")}
                           for p in ident.get("presliding", [])]}


def _identifiability(preps, rig) -> dict:
    """What these bags can pin that the fits cannot: the PSD tilt, from the hub's rests in encoder count
    cells (:mod:`hubbeam_ros.gap.identify`; a pointing bag rests on one or two counts and says so; the
    identification experiment's bag pins it). Information: the verdict does not use it yet."""
    from dataclasses import asdict

    from .identify import psd_scale_from_rest, rest_points

    pts = [pt for i, p in enumerate(preps) for pt in rest_points(p.rec, rig, i)]
    tilt = asdict(psd_scale_from_rest(pts, rig))
    tilt.pop("posterior", None)
    return {"psd_tilt": tilt,
            "presliding_stiffness": "from the identification experiment's probe: hubbeam identify on its bag"}


def _sig(rig):
    from .estimator import channel_sigmas

    return channel_sigmas(rig)


def _share(before: float, after: float, floor: float):
    den = before - floor
    if den <= 0:
        return None
    return round(float((before - after) / den), 4)


def _localization(preps: list[Prepared], rig: Rig, winner: tuple[str, ModelSpec] | None) -> dict:
    """Where the gap lives: by bag and channel, time window and regime, and mode frequency (nominal
    against ``winner``, the verdict's (name, model), when there is one)."""
    by_channel = []
    by_window = []
    by_mode = []
    for p in preps:
        gc = gap_by_channel(p.nominal_res)
        fc = p.scale
        ss = np.sqrt(np.nanmean((p.rec.encoder - p.free_nominal[:, 0]) ** 2)) / (_sig(rig)[0] * p.scale[0])
        by_channel.append(
            {
                "bag": p.rec.source,
                "channels": {
                    c: {"gap": None if not np.isfinite(g) else round(float(g), 4), "floor_sigma": round(float(f), 4)}
                    for c, g, f in zip(CHANNELS, gc, fc)
                },
                "free_run_encoder_gap": round(float(ss), 2),
            }
        )
        for s, a in enumerate(p.seg.starts):
            r = p.nominal_res[s]
            g = gap_by_channel(r[None])
            ok = np.isfinite(r)
            by_window.append(
                {
                    "bag": p.rec.source,
                    "t0": round(float(p.rec.t[a]), 3),
                    "t1": round(float(p.rec.t[a] + p.seg.N * p.rec.dt), 3),
                    "regime": p.regimes[s],
                    "gap": round(float(math.sqrt(np.where(ok, r * r, 0).sum() / max(ok.sum(), 1))), 4),
                    "by_channel": {c: (None if not np.isfinite(x) else round(float(x), 3)) for c, x in zip(CHANNELS, g)},
                    "role": "fit" if s in set(p.fit_idx.tolist()) else "withheld",
                }
            )
        names = ["nominal"] + ([winner[0]] if winner is not None else [])
        specs = [nominal_spec(rig)] + ([winner[1]] if winner is not None else [])
        wins = _windows_modes(p, predict(specs, p.rec, p.est, p.seg), names)
        by_mode.append({"bag": p.rec.source, "models": names, "summary": _mode_summary(wins, names), "windows": wins})
    # regime summary pooled over bags
    regimes = {}
    for w in by_window:
        regimes.setdefault(w["regime"], []).append(w["gap"])
    return {
        "by_channel": by_channel,
        "by_time_window": by_window,
        "by_regime": {k: {"windows": len(v), "median_gap": round(float(np.median(v)), 4)} for k, v in regimes.items()},
        "by_mode_frequency": by_mode,
        "nominal_modes_hz": _nominal_modes(rig),
    }


def _nominal_modes(rig: Rig) -> dict:
    from .model import hub_beam_model

    m = hub_beam_model(rig, 2)
    return {
        "hub_free": [round(x.hz, 4) for x in m.modes("free") if x.turns_hub],
        "hub_stuck": [round(x.hz, 4) for x in m.modes("clamped")][::2],
    }
