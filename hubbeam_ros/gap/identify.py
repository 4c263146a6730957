"""What a bag pins down about the PSD and the stuck hub: the PSD scale (tilt) and the presliding stiffness.

Two estimators that lean on physics a bag carries, not on a model fit:

**PSD scale from rest points** (:func:`psd_scale_from_rest`). The encoder
counts 15 arcsec, 0.74 mm of spot at 10.13 m, so one reading says little of
the scale; but each time the hub comes to rest (stuck, the beams quiet: the
PSD steady to a few microns over a window), the bag holds a *rest point*:
the PSD reading ``x`` and the count ``c``, and the hub's true angle lies in
that count's cell, ``(c - 1/2) q <= theta < (c + 1/2) q``. With the PSD
reading ``x = scale * D * theta + offset``, every rest point is an interval
constraint on ``(scale, offset)``; rest points on both sides of count
boundaries at both ends of the PSD pin the scale to a fraction of a per
cent. The estimate is a posterior on a grid (flat priors): each point's
likelihood is the probability that its reading, with the PSD's noise and a
margin for what is left of the beams' motion, falls in its cell; an outlier
(a point taken while the hub crept) costs at most ``OUTLIER_PROB``. The
interval is the posterior's central 95 %. Edges crossed while the hub moves
are not used: the hub moves only in slips, which bend the beams by
millimetres of line of sight, and a gauge's LSB is about 0.45 mm of it.

A pointing run rests at one target (its hold): one cell, which bounds the
scale only loosely; the report says how large a tilt the data can tell
from none. The identification experiment (:mod:`hubbeam_ros.control.experiment`)
rests on both sides of count boundaries at both ends of the PSD.

**Presliding stiffness from the stick probe** (:func:`presliding_from_probe`).
During the experiment's probe (an open-loop sine of a few tens of mV around
the holding command, far below break-away), the hub sits on its presliding
spring: the hub angle ``x / scale / D`` follows the motor torque
``(K_t / R) V`` with slope ``1 / k_p``. The probe is slow (10 s period: the
beams follow the hub; the 23 Hz hub-on-spring mode is far above). One slope
per cycle; the interval comes from their spread (Student t), the PSD scale's
interval, and each fit's own error. The torque is the nominal motor gain's:
what is measured is ``k_p / motor_gain``. It is the secant stiffness over the
probe's swing, around the holding command: a hysteretic bearing (the
stand-in's LuGre law) is softer over a larger swing or a larger preload, so
the figure is the small-amplitude one the fine stage holds on.

Nothing here reads the stand-in's settings: only the bag's sensor, command
and status topics.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..blas import single_blas_thread
from ..rig.params import Rig
from .estimator import channel_sigmas
from .recording import MAX_HOLE, Recording

__all__ = [
    "ScaleFit",
    "ProbeFit",
    "RestPoint",
    "rest_points",
    "psd_scale_from_rest",
    "probe_windows",
    "presliding_from_probe",
    "identify_bags",
    "format_identification",
    "SCALE_RANGE",
    "PROBE_PHASE",
    "PROBE_DETAIL",
]

#: The scales searched: a PSD's gain a few per cent low up to a 30 deg tilt (1/cos = 1.155).
SCALE_RANGE = (0.95, 1.16)
#: A rest window: one period of the stuck beam's first mode (its ringing averages out over it) with the
#: encoder on one count and the PSD, less a straight line (the hub creeping), within this RMS (noise alone
#: is about 1.04 LSB; the holding loop's DAC steps jitter the hub by a few microns more): the beams are quiet.
REST_QUIET_LSB = 4.0
#: Samples per independent one in a rest window's jitter (the hub-on-spring and beam modes ring for tens of
#: ms): a window's mean has the jitter's RMS over sqrt(W / REST_CORRELATION).
REST_CORRELATION = 50
#: Rest points of the same count closer than this (m of PSD) are one position (a long hold is one point).
REST_SAME = 10e-6
#: Margin added to a rest point's reading noise for what is left of the beams' motion, m.
REST_MARGIN = 2e-6
#: Probability that a rest point is wrong (the hub crept, the beams rang): the most one point can cost.
OUTLIER_PROB = 1e-3
#: The supervisor's phase and status-detail prefix while its probe runs (control/supervisor.py).
PROBE_PHASE = "excite"
PROBE_DETAIL = "excite: probe"
#: Samples dropped at each end of a probe window (the switch from the fine stage to the sine and back).
PROBE_TRIM = 0.2  # s
Z95 = 1.959964
#: Longest run of PSD samples missing from a bag that a rest or the probe bridges: the loader's bound for
#: a dropped message or a few (``ros2 bag record`` takes sensor topics best effort; on a 200 s real-ROS
#: run it lost 1.8 % of the PSD's, in runs of 1 to 6); the spot leaving the range lasts far longer.
PSD_MISSING_MAX = MAX_HOLE


@dataclass(frozen=True)
class RestPoint:
    """The hub at rest: mean PSD reading ``x`` (m), its standard error, the encoder ``count``, from sample ``k``."""

    k: int
    count: int
    x: float
    sigma: float
    bag: int = 0


@dataclass
class ScaleFit:
    """The PSD scale (1/cos(tilt)) from rest points: posterior mean, sigma, 95 % interval, what it rests on."""

    scale: float | None
    sigma: float | None
    scale_95: tuple[float, float] | None
    n_points: int
    n_cells: int
    span_m: float
    tilt_deg: float | None
    tilt_deg_95: tuple[float, float] | None
    smallest_tilt_deg: float | None  # the tilt whose scale is the 95 % upper bound: a larger one shows
    tilt_found: bool
    pinned: bool
    reason: str
    posterior: list[tuple[float, float]] | None = None  # (scale, density) on a coarse grid, for the plot


@dataclass
class ProbeFit:
    """Presliding stiffness from the stick probe (N m/rad at the nominal motor gain)."""

    k_p: float | None
    sigma: float | None
    k_p_95: tuple[float, float] | None
    cycles: int
    per_cycle: list[float]
    amplitude_v: float | None
    amplitude_nm: float | None
    swing_urad: float | None
    hold_command_v: float | None
    creep_urad_s: float | None
    reason: str


def rest_points(rec: Recording, rig: Rig, bag: int = 0) -> list[RestPoint]:
    """The hub's rest points in ``rec``: windows of one period of the stuck beam's first mode (half a period
    apart) with the encoder on one count and the PSD in range and quiet (its RMS about a straight line
    under :data:`REST_QUIET_LSB` LSB); the mean reading of each, consecutive ones at the same position
    merged. Every sample of such a window had the hub inside the count's cell."""
    q = rig.encoder_resolution
    enc = np.asarray(rec.encoder, dtype=float)
    x = np.asarray(rec.psd_x, dtype=float)
    # a sample with a non-finite reading of either sensor (a dropped message, a bad bag) belongs to no rest
    fin = np.isfinite(enc)
    c = np.zeros(len(enc), dtype=np.int64)
    c[fin] = np.round(enc[fin] / q).astype(np.int64)
    got = np.asarray(rec.psd_valid, dtype=bool) & np.isfinite(x)
    v = _bridged(got) & fin  # the PSD in range, short drop-outs of the recording bridged
    W = max(4, int(round(_ringing_period(rig) / rec.dt)))
    ramp = np.linspace(-1.0, 1.0, W)
    quiet = REST_QUIET_LSB * rig.psd_lsb
    # stretches of one count with the PSD valid
    brk = np.flatnonzero((np.diff(c) != 0) | (np.diff(v.astype(np.int8)) != 0)) + 1
    starts = np.concatenate([[0], brk])
    stops = np.concatenate([brk, [len(c)]])
    pts: list[RestPoint] = []
    for a, b in zip(starts, stops):
        if not v[a] or b - a < W:
            continue
        for w0 in range(a, b - W + 1, W // 2):
            g = got[w0 : w0 + W]
            s, rp = x[w0 : w0 + W][g], ramp[g]
            if len(s) < 0.9 * W:
                continue
            sd = float(np.std(s - np.polyval(np.polyfit(rp, s, 1), rp)))
            if sd >= quiet:
                continue
            m = float(np.mean(s))
            last = pts[-1] if pts else None
            if last is not None and last.count == c[a] and abs(last.x - m) < REST_SAME and last.k >= a:
                continue  # the same rest as the window before
            pts.append(RestPoint(int(w0), int(c[a]), m, sd / math.sqrt(W / REST_CORRELATION), bag))
    return pts


def _bridged(ok: np.ndarray, longest: int = PSD_MISSING_MAX) -> np.ndarray:
    """``ok`` with its interior runs of at most ``longest`` False samples set True."""
    ok = np.asarray(ok, dtype=bool)
    out = ok.copy()
    edges = np.flatnonzero(np.diff(np.concatenate(([0], (~ok).astype(np.int8), [0]))))
    for a, b in edges.reshape(-1, 2):
        if 0 < a and b < len(ok) and b - a <= longest:
            out[a:b] = True
    return out


def _ringing_period(rig: Rig) -> float:
    """Period of the stuck beam's first mode (the hub held), s: about 1 s."""
    from .model import hub_beam_model  # cached

    return 1.0 / hub_beam_model(rig, 2).modes("clamped")[0].hz


def psd_scale_from_rest(points: Sequence[RestPoint], rig: Rig, grid: int = 1201) -> ScaleFit:
    """The posterior of the PSD scale given rest points (one offset per bag; see the module docstring)."""
    from scipy.special import ndtr

    pts = list(points)
    cells = {(p.bag, p.count) for p in pts}
    empty = dict(scale=None, sigma=None, scale_95=None, tilt_deg=None, tilt_deg_95=None, smallest_tilt_deg=None,
                 tilt_found=False, pinned=False)
    if len(cells) < 2:
        return ScaleFit(n_points=len(pts), n_cells=len(cells), span_m=0.0, reason=(
            f"{len(pts)} rest point(s) on {len(cells)} encoder count(s): the scale needs the hub at rest on two "
            f"counts or more (the identification experiment rests on a dozen)"), **empty)
    Dq = rig.D * rig.encoder_resolution
    sig_psd = float(channel_sigmas(rig)[3])
    S = np.linspace(SCALE_RANGE[0], SCALE_RANGE[1], grid)
    logpost = np.zeros(grid)
    for b in sorted({p.bag for p in pts}):
        bp = [p for p in pts if p.bag == b]
        x = np.array([p.x for p in bp])
        c = np.array([p.count for p in bp], dtype=float)
        sx = np.sqrt(np.array([p.sigma for p in bp]) ** 2 + (sig_psd / 10.0) ** 2 + REST_MARGIN**2)
        # the offset: flat over a count either side of the values the points allow at the mid scale
        o_mid = float(np.median(x - 1.0 * Dq * c))
        O = np.linspace(o_mid - 1.2 * Dq, o_mid + 1.2 * Dq, 481)
        do = O[1] - O[0]
        # u = (x - o) / (s Dq) - c must lie in [-1/2, 1/2): P = Phi((hi - x)/sx) - Phi((lo - x)/sx), lo/hi the
        # cell's edges in PSD metres
        for i0 in range(0, grid, 64):  # in blocks of scales: (scales, offsets, points) stays small
            Sb = S[i0 : i0 + 64, None, None]
            lo = Sb * Dq * (c[None, None, :] - 0.5) + O[None, :, None]
            p = ndtr((lo + Sb * Dq - x) / sx) - ndtr((lo - x) / sx)
            ll = np.log(OUTLIER_PROB + (1.0 - OUTLIER_PROB) * np.clip(p, 0.0, 1.0)).sum(axis=2)
            m = ll.max(axis=1, keepdims=True)
            logpost[i0 : i0 + 64] += (m + np.log(np.exp(ll - m).sum(axis=1, keepdims=True) * do))[:, 0]
    post = np.exp(logpost - logpost.max())
    post /= post.sum()
    cdf = np.cumsum(post)
    mean = float(np.sum(S * post))
    sd = float(math.sqrt(max(0.0, np.sum((S - mean) ** 2 * post))))
    lo95 = float(np.interp(0.025, cdf, S))
    hi95 = float(np.interp(0.975, cdf, S))
    span = float(max(p.x for p in pts) - min(p.x for p in pts))
    at_edge = post[0] > 1e-3 * post.max() or post[-1] > 1e-3 * post.max()
    pinned = not at_edge and (hi95 - lo95) < 0.5 * (SCALE_RANGE[1] - SCALE_RANGE[0])
    found = pinned and lo95 > 1.0
    if not pinned:
        reason = (f"{len(pts)} rest points on {len(cells)} counts over {span * 1e3:.2f} mm do not pin the scale "
                  f"(95 % [{lo95:.4f}, {hi95:.4f}]): run the identification experiment")
    elif found:
        reason = f"the scale is above 1 at 95 % ([{lo95:.5f}, {hi95:.5f}]): the PSD is tilted"
    elif hi95 < 1.0:
        reason = (f"the scale is below 1 at 95 % ([{lo95:.5f}, {hi95:.5f}]): not a tilt (a tilt only enlarges); the "
                  f"PSD's gain or the distance differs")
    else:
        reason = f"the scale holds 1 ([{lo95:.5f}, {hi95:.5f}]): no tilt larger than {_tilt_deg(hi95):.1f} deg"
    return ScaleFit(scale=mean, sigma=sd, scale_95=(lo95, hi95), n_points=len(pts), n_cells=len(cells), span_m=span,
                    tilt_deg=_tilt_deg(mean), tilt_deg_95=(_tilt_deg(lo95), _tilt_deg(hi95)),
                    smallest_tilt_deg=_tilt_deg(hi95), tilt_found=bool(found), pinned=bool(pinned), reason=reason,
                    posterior=[(float(a), float(d)) for a, d in zip(S[::4], post[::4] / (S[1] - S[0]))])


def _tilt_deg(scale: float) -> float:
    """The tilt whose 1/cos is ``scale`` (0 at and below 1), degrees."""
    return float(math.degrees(math.acos(1.0 / scale))) if scale > 1.0 else 0.0


def probe_windows(status: Any, t0_ns: int, dt: float, n: int) -> list[tuple[int, int]]:
    """Sample ranges ``[k0, k1)`` of the recording during which the supervisor ran its probe, from the
    bag's ``pointing/status`` (phase ``excite``, detail starting ``excite: probe``)."""
    if status is None or not len(status.stamp_ns):
        return []
    phase = np.asarray(status["phase"]).astype(str)
    detail = np.asarray(status["detail"]).astype(str)
    on = (phase == PROBE_PHASE) & np.char.startswith(detail, PROBE_DETAIL)
    k = np.round((np.asarray(status.stamp_ns, dtype=np.int64) - int(t0_ns)) * 1e-9 / dt).astype(np.int64)
    out = []
    trim = int(round(PROBE_TRIM / dt))
    i = 0
    while i < len(on):
        if not on[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(on) and on[j + 1] and detail[j + 1] == detail[i]:
            j += 1
        k0 = int(k[i]) + trim
        k1 = int(k[j + 1]) - trim if j + 1 < len(k) else int(k[j]) - trim
        if k1 - k0 > 2 * trim and k0 >= 0:
            out.append((k0, min(k1, n)))
        i = j + 1
    return out


def presliding_from_probe(rec: Recording, rig: Rig, windows: Sequence[tuple[int, int]], scale: float = 1.0,
                          scale_sigma: float = 0.0) -> ProbeFit:
    """The presliding stiffness from the probe windows of one recording (see the module docstring)."""
    from scipy.stats import t as student_t

    empty = dict(k_p=None, sigma=None, k_p_95=None, cycles=0, per_cycle=[], amplitude_v=None, amplitude_nm=None,
                 swing_urad=None, hold_command_v=None, creep_urad_s=None)
    if not windows:
        return ProbeFit(reason="no probe in this bag (run the identification experiment: the supervisor's excite)",
                        **empty)
    x = np.asarray(rec.psd_x, dtype=float)
    V = np.asarray(rec.voltage, dtype=float)
    got = np.asarray(rec.psd_valid, dtype=bool) & np.isfinite(x)
    ks, errs, amps, swings, holds, creeps = [], [], [], [], [], []
    for k0, k1 in windows:
        idx = np.arange(max(k0, 1), k1)
        if not _bridged(got)[idx].all():
            return ProbeFit(reason="the spot left the PSD during the probe: the hub slipped", **empty)
        if np.ptp(rec.encoder[idx]) > 1.5 * rig.encoder_resolution:
            return ProbeFit(reason="the encoder moved more than a count during the probe: the hub slid, not stuck",
                            **empty)
        theta = x[idx] / scale / rig.D
        tau = rig.motor_gain * V[idx - 1]  # the torque acting over the sample before the reading
        period = _dominant_period(tau, rec.dt)
        if period is None:
            return ProbeFit(reason="the probe's command does not vary: no excitation", **empty)
        m = int(len(idx) * rec.dt // period)
        for c in range(m):
            sl = slice(int(round(c * period / rec.dt)), int(round((c + 1) * period / rec.dt)))
            g = got[idx][sl]  # the readings the bag has (a dropped one is left out, not filled)
            # a trend: under a held preload the DAC's steps ring the hub and a hysteretic bearing creeps
            X = np.column_stack([np.ones(sl.stop - sl.start), tau[sl], np.linspace(-0.5, 0.5, sl.stop - sl.start)])[g]
            beta, *_ = np.linalg.lstsq(X, theta[sl][g], rcond=None)
            r = theta[sl][g] - X @ beta
            cov = np.linalg.inv(X.T @ X) * float(np.mean(r**2))
            if not beta[1] > 0:
                return ProbeFit(reason="the hub does not follow the probe's torque (slope <= 0)", **empty)
            ks.append(1.0 / beta[1])
            errs.append(math.sqrt(cov[1, 1]) / beta[1] ** 2)
            amps.append(0.5 * float(np.ptp(V[idx - 1][sl])))
            swings.append(float(np.ptp(X[:, 1] * beta[1])) * 1e6)
            creeps.append(float(beta[2]) * 1e6 / (len(r) * rec.dt))
            holds.append(float(np.mean(V[idx - 1][sl])))
    if not ks:
        return ProbeFit(reason="the probe windows are shorter than one cycle", **empty)
    ks_a = np.asarray(ks)
    kp = float(np.mean(ks_a))
    n = len(ks_a)
    spread = float(np.std(ks_a, ddof=1) / math.sqrt(n)) if n > 1 else 0.0
    fit = float(np.sqrt(np.sum(np.square(errs)))) / n
    sig = math.hypot(math.hypot(spread, fit), kp * scale_sigma / scale)
    q = float(student_t.ppf(0.975, n - 1)) if n > 1 else Z95
    amp_v = float(np.mean(amps))
    return ProbeFit(
        k_p=kp, sigma=sig, k_p_95=(kp - q * sig, kp + q * sig), cycles=n, per_cycle=[float(v) for v in ks_a],
        amplitude_v=amp_v, amplitude_nm=amp_v * rig.motor_gain, swing_urad=float(np.mean(swings)),
        hold_command_v=float(np.mean(holds)), creep_urad_s=float(np.mean(creeps)),
        reason=(f"{n} probe cycle(s) of +/-{amp_v * 1e3:.0f} mV (+/-{amp_v * rig.motor_gain * 1e3:.1f} mN m) on "
                f"{np.mean(holds) * 1e3:+.0f} mV: the hub swung {np.mean(swings):.2f} urad peak to peak, and crept "
                f"{np.mean(creeps):+.3f} urad/s"))


def _dominant_period(u: np.ndarray, dt: float) -> float | None:
    """The period of the strongest component of ``u`` (its mean removed), s; None if flat."""
    u = u - np.mean(u)
    if not np.any(u):
        return None
    spec = np.abs(np.fft.rfft(u))
    spec[0] = 0.0
    i = int(np.argmax(spec))
    return None if i == 0 else len(u) * dt / i


@single_blas_thread
def identify_bags(paths: Sequence[str | Path], rig: Rig, keep_points: bool = True) -> dict:
    """Read the bags, pin the PSD scale over the rest points of all of them, then the presliding stiffness
    from each bag's probe (with that scale)."""
    from ..runtime.bag import read_bag
    from .recording import recording_from_bag

    recs, statuses, pts = [], [], []
    for b, p in enumerate(paths):
        rec = recording_from_bag(p)
        try:
            st = read_bag(p, topics=("pointing/status",))["pointing/status"]
        except Exception:  # noqa: BLE001 - a bag without the supervisor's status: no probe windows
            st = None
        recs.append(rec)
        statuses.append(st)
        pts += rest_points(rec, rig, b)
    fit = psd_scale_from_rest(pts, rig)
    scale = fit.scale if fit.pinned and fit.scale is not None else 1.0
    ssig = fit.sigma if fit.pinned and fit.sigma is not None else 0.0
    probes = []
    for rec, st in zip(recs, statuses):
        w = probe_windows(st, rec.meta.get("t0_ns", 0), rec.dt, rec.n)
        probes.append({"bag": rec.source, **asdict(presliding_from_probe(rec, rig, w, scale, ssig))})
    doc = {"bags": [str(p) for p in paths], "psd_scale": asdict(fit), "presliding": probes,
           "scale_used_for_stiffness": scale}
    if keep_points:
        doc["rest_points"] = [asdict(p) | {"t": p.k * recs[p.bag].dt} for p in pts]
    return doc


def format_identification(doc: dict) -> str:
    """The plain-text report of :func:`identify_bags`."""
    e = doc["psd_scale"]
    lines = [f"PSD scale from rest points ({e['n_points']} points on {e['n_cells']} encoder counts, "
             f"spanning {e['span_m'] * 1e3:.1f} mm):"]
    if e["scale"] is not None:
        lo, hi = e["scale_95"]
        tlo, thi = e["tilt_deg_95"]
        lines.append(f"  scale {e['scale']:.5f} +/- {e['sigma']:.5f}, 95 % [{lo:.5f}, {hi:.5f}]")
        lines.append(f"  tilt {e['tilt_deg']:.2f} deg, 95 % [{tlo:.2f}, {thi:.2f}] deg")
    lines.append(f"  {e['reason']}")
    lines.append("Presliding stiffness from the stick probe (at the nominal motor gain):")
    for p in doc["presliding"]:
        if p["k_p"] is None:
            lines.append(f"  {p['bag']}: {p['reason']}")
        else:
            lo, hi = p["k_p_95"]
            lines.append(f"  {p['bag']}: k_p {p['k_p']:.4g} +/- {p['sigma']:.2g} N m/rad, 95 % [{lo:.4g}, {hi:.4g}]; "
                         f"{p['reason']}")
    return "\n".join(lines)
