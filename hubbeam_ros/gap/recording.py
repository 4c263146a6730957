"""Recordings: the arrays the diagnosis works on, read from bags or made from a simulation.

A :class:`Recording` holds one run on a common 1 kHz time line: at sample
``k`` (time ``t[k]``) the sensor readings taken *before* the command
``voltage[k]`` acts, and that command, held over ``[t[k], t[k+1])`` (the
bag convention: a command stamped ``t_k`` is applied over ``[t_k, t_{k+1})``;
a sensor sample stamped ``t_k`` is taken before it acts).

Sources:

* :func:`recording_from_bag` reads ``/hubbeam/encoder``, ``/hubbeam/strain``,
  ``/hubbeam/psd`` and ``/hubbeam/motor/cmd`` through
  :func:`hubbeam_ros.runtime.bag.read_bag` (MCAP or sqlite3), and never
  ``/hubbeam/plant/truth``;
* :func:`recording_from_outputs` passes a simulation's noise-free outputs
  through the datasheet's sensor chain (:mod:`hubbeam_ros.rig.sensors`);
* :func:`write_bag` records a :class:`Recording` as a rosbag2 bag with the
  frozen topics (what the benchmark does with the stand-in's runs).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping

import numpy as np

from ..rig.params import Rig
from ..rig.sensors import Encoder, Psd, StrainGauges
from .errors import NoExcitationError, RecordingError, TooShortError

__all__ = [
    "Recording",
    "recording_from_bag",
    "recording_from_outputs",
    "write_bag",
    "TOPICS",
    "MIN_DURATION",
]

#: Topics the diagnosis reads, relative to the namespace (truth is never read).
TOPICS = ("encoder", "strain", "psd", "motor/cmd")
#: Shortest recording that can be diagnosed, s (one prediction window plus margin).
MIN_DURATION = 3.0


@dataclass
class Recording:
    """One run on a common time line (all arrays of equal length ``n``).

    Attributes
    ----------
    t : (n,) float
        Sample times, s, from 0.
    voltage : (n,) float
        Command applied over ``[t[k], t[k+1])``, V.
    encoder : (n,) float
        Hub angle as counted by the encoder, rad.
    strain_a, strain_b : (n,) float
        Gauge readings (dimensionless).
    psd_x : (n,) float
        Spot x, m; NaN where the spot is out of range.
    psd_valid : (n,) bool
        The spot is in range.
    source : str
        Where it came from (a bag path, ``'sim:...'``).
    """

    t: np.ndarray
    voltage: np.ndarray
    encoder: np.ndarray
    strain_a: np.ndarray
    strain_b: np.ndarray
    psd_x: np.ndarray
    psd_valid: np.ndarray
    source: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.t)
        for name in ("voltage", "encoder", "strain_a", "strain_b", "psd_x", "psd_valid"):
            a = getattr(self, name)
            if len(a) != n:
                raise RecordingError(f"recording {self.source or '?'}: {name} has {len(a)} samples, t has {n}")
        self.psd_valid = np.asarray(self.psd_valid, dtype=bool) & np.isfinite(self.psd_x)

    @property
    def n(self) -> int:
        return len(self.t)

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.t))) if self.n > 1 else 1e-3

    @property
    def duration(self) -> float:
        return self.n * self.dt

    def slice(self, start: int, stop: int) -> "Recording":
        """Samples ``start:stop`` with time re-based to 0."""
        s = slice(start, stop)
        return replace(
            self,
            t=self.t[s] - self.t[start],
            voltage=self.voltage[s],
            encoder=self.encoder[s],
            strain_a=self.strain_a[s],
            strain_b=self.strain_b[s],
            psd_x=self.psd_x[s],
            psd_valid=self.psd_valid[s],
            source=f"{self.source}[{start}:{stop}]",
        )

    def check(self, min_duration: float = MIN_DURATION) -> "Recording":
        """Raise a clear :class:`RecordingError` if this recording cannot be diagnosed."""
        src = self.source or "recording"
        if self.n < 2 or self.duration < min_duration:
            raise TooShortError(
                f"{src} is too short: {self.duration:.2f} s of aligned samples; the diagnosis needs at least "
                f"{min_duration:.1f} s at 1 kHz"
            )
        for name in ("voltage", "encoder", "strain_a", "strain_b"):
            a = getattr(self, name)
            bad = ~np.isfinite(a)
            if bad.any():
                raise RecordingError(f"{src}: {name} has {int(bad.sum())} non-finite samples (first at t = {self.t[bad][0]:.3f} s)")
        v = np.abs(self.voltage)
        if v.max() < 4e-3:  # below one 12-bit DAC step over +/-10 V
            raise NoExcitationError(
                f"{src} has no excitation: the motor command stays within {v.max():.3g} V of 0 "
                "(the diagnosis needs pulses, steps or a slew on /hubbeam/motor/cmd)"
            )
        return self


def _align(stamps: np.ndarray, t0: int, dt_ns: float, n: int, values: np.ndarray, fill=np.nan) -> np.ndarray:
    idx = np.rint((stamps - t0) / dt_ns).astype(np.int64)
    ok = (idx >= 0) & (idx < n)
    out = np.full(n, fill, dtype=values.dtype if values.dtype == bool else float)
    out[idx[ok]] = values[ok]
    return out


def recording_from_bag(path: str | Path, namespace: str = "/hubbeam", min_duration: float = MIN_DURATION) -> Recording:
    """Read a bag's sensor and command topics into a :class:`Recording`.

    The four topics of :data:`TOPICS` are put on the command's time line by
    header stamp (nearest sample period); ``/hubbeam/plant/truth`` is never
    read.

    Raises
    ------
    hubbeam_ros.errors.BagError
        (and subclasses) a missing bag, a missing or empty topic, a topic of
        the wrong type: the message names what is missing.
    RecordingError, TooShortError, NoExcitationError
        The topics read but cannot be diagnosed.
    """
    from ..runtime.bag import read_bag

    bag = read_bag(path, topics=TOPICS, namespace=namespace)
    cmd = bag["motor/cmd"]
    enc = bag["encoder"]
    st = bag["strain"]
    psd = bag["psd"]
    stamps = cmd.stamp_ns
    if len(stamps) < 2:
        raise TooShortError(f"bag {path}: {namespace}/motor/cmd has {len(stamps)} message(s)")
    dt_ns = float(np.median(np.diff(stamps)))
    if not dt_ns > 0:
        raise RecordingError(f"bag {path}: {namespace}/motor/cmd stamps do not increase")
    t0 = int(max(stamps[0], enc.stamp_ns[0], st.stamp_ns[0], psd.stamp_ns[0]))
    t1 = int(min(stamps[-1], enc.stamp_ns[-1], st.stamp_ns[-1], psd.stamp_ns[-1]))
    n = int(np.floor((t1 - t0) / dt_ns + 0.5)) + 1
    if n < 2:
        raise TooShortError(f"bag {path}: the four topics overlap for less than two samples")
    if "position" not in enc.fields:
        raise RecordingError(f"bag {path}: {namespace}/encoder has no position of joint 'hub'")
    volt = _align(stamps, t0, dt_ns, n, cmd["voltage"].astype(float))
    encv = _align(enc.stamp_ns, t0, dt_ns, n, np.asarray(enc["position"], dtype=float))
    sa = _align(st.stamp_ns, t0, dt_ns, n, st["strain_a"].astype(float))
    sb = _align(st.stamp_ns, t0, dt_ns, n, st["strain_b"].astype(float))
    px = _align(psd.stamp_ns, t0, dt_ns, n, psd["x"].astype(float))
    pv = _align(psd.stamp_ns, t0, dt_ns, n, psd["in_range"].astype(bool), fill=False)
    notes = list(bag.warnings)
    # A damaged bag (a chunk skipped, a cut) leaves holes on the time line: diagnose the
    # longest stretch without one, and say so.
    lo, hi, holes = _longest_whole_stretch(np.isfinite(volt) & np.isfinite(encv) & np.isfinite(sa) & np.isfinite(sb),
                                           MAX_HOLE)
    if holes:
        ms = dt_ns * 1e-9
        where = ", ".join(f"{a * ms:.3f} to {b * ms:.3f} s" for a, b in holes[:5]) + (" ..." if len(holes) > 5 else "")
        note = (f"{path}: the recorded data has {len(holes)} hole(s) longer than {MAX_HOLE} samples (t = {where}); "
                f"using the longest whole stretch, t = {lo * ms:.3f} to {hi * ms:.3f} s ({(hi - lo) * ms:.2f} s)")
        notes.append(note)
        logging.getLogger("hubbeam_ros.gap").warning("warning: %s", note)
        t0 = t0 + int(round(lo * dt_ns))
        n = hi - lo
        volt, encv, sa, sb, px, pv = (a[lo:hi].copy() for a in (volt, encv, sa, sb, px, pv))
        if n < 2:
            raise TooShortError(f"bag {path}: no stretch of two samples without a hole; " + "; ".join(notes))
    # fill isolated gaps (a dropped message) by holding the previous value; report many
    for name, a in (("motor/cmd", volt), ("encoder", encv), ("strain", sa), ("strain", sb)):
        bad = ~np.isfinite(a)
        if bad.mean() > 0.01:
            raise RecordingError(f"bag {path}: {namespace}/{name} misses {bad.mean():.1%} of the samples on the 1 kHz time line")
        if bad.any():
            good = np.flatnonzero(~bad)
            a[bad] = a[good[np.searchsorted(good, np.flatnonzero(bad), side="right").clip(1, len(good)) - 1]]
    rec = Recording(
        t=np.arange(n) * dt_ns * 1e-9,
        voltage=volt,
        encoder=encv,
        strain_a=sa,
        strain_b=sb,
        psd_x=px,
        psd_valid=pv,
        source=str(path),
        meta={"storage": bag.storage, "namespace": bag.namespace, "warnings": notes, "t0_ns": int(t0)},
    )
    try:
        return rec.check(min_duration)
    except TooShortError as exc:
        if notes:  # say why it is short: the bag is damaged or was cut
            raise TooShortError(f"{exc} ({'; '.join(notes)})") from None
        raise


#: Longest run of missing samples (a dropped message or a few) that is filled by holding
#: the previous value; a longer one (a damaged chunk, a cut) splits the recording.
MAX_HOLE = 20


def _longest_whole_stretch(ok: np.ndarray, max_hole: int) -> tuple[int, int, list[tuple[int, int]]]:
    """``(lo, hi, holes)``: the longest index range ``[lo, hi)`` with no run of more than
    ``max_hole`` missing samples (``~ok``) inside it, trimmed to start and end on a good sample;
    the holes (runs longer than ``max_hole``) as ``(start, stop)``."""
    n = len(ok)
    bad = ~ok
    edges = np.flatnonzero(np.diff(np.concatenate(([0], bad.astype(np.int8), [0]))))
    runs = edges.reshape(-1, 2)  # [start, stop) of each missing run
    holes = [(int(a), int(b)) for a, b in runs if b - a > max_hole]
    if not holes:
        return 0, n, []
    cuts = [0] + [x for h in holes for x in h] + [n]
    segs = [(cuts[i], cuts[i + 1]) for i in range(0, len(cuts), 2)]
    lo, hi = max(segs, key=lambda ab: ab[1] - ab[0])
    good = np.flatnonzero(ok[lo:hi])
    if len(good):
        lo, hi = lo + int(good[0]), lo + int(good[-1]) + 1
    return lo, hi, holes


def recording_from_outputs(
    rig: Rig,
    outputs: Mapping[str, np.ndarray],
    voltages: np.ndarray,
    rng: np.random.Generator | None,
    source: str = "sim",
) -> Recording:
    """Pass noise-free outputs (``hub_angle``, ``strain_a``, ``strain_b``, ``spot_x``, ``spot_y``)
    through the datasheet's sensor chain: encoder counts, gauge and PSD noise,
    12-bit A/D, PSD range. ``rng`` None gives noise-free (but quantised) readings."""
    n = len(voltages)
    enc = Encoder.from_rig(rig).read(np.asarray(outputs["hub_angle"], dtype=float))
    sg = StrainGauges.from_rig(rig, rng)
    sa = sg.read(np.asarray(outputs["strain_a"], dtype=float))
    sb = sg.read(np.asarray(outputs["strain_b"], dtype=float))
    psd = Psd.from_rig(rig, rng)
    y = outputs.get("spot_y")
    px, _, ok = psd.read(np.asarray(outputs["spot_x"], dtype=float), np.zeros(n) if y is None else np.asarray(y, dtype=float))
    return Recording(
        t=np.arange(n) * rig.dt,
        voltage=np.asarray(voltages, dtype=float).copy(),
        encoder=np.asarray(enc, dtype=float),
        strain_a=np.asarray(sa, dtype=float),
        strain_b=np.asarray(sb, dtype=float),
        psd_x=np.asarray(px, dtype=float),
        psd_valid=np.asarray(ok, dtype=bool),
        source=source,
    )


def write_bag(rec: Recording, path: str | Path, storage: str = "mcap", namespace: str = "/hubbeam", overwrite: bool = True) -> Path:
    """Record ``rec`` as a rosbag2 bag with the frozen topics and types (no truth topic)."""
    from ..nodes import messages as M
    from ..runtime.bag import BagWriter

    ns = "/" + namespace.strip("/")
    topics = {
        "encoder": (M.JOINT_STATE, "sensor"),
        "strain": (M.STRAIN_GAUGES, "sensor"),
        "psd": (M.PSD_SPOT, "sensor"),
        "motor/cmd": (M.MOTOR_COMMAND, "reliable"),
    }
    stamps = np.rint(rec.t * 1e9).astype(np.int64) + 1_000_000_000  # start at 1 s, as a node clock would
    with BagWriter(path, storage=storage, overwrite=overwrite) as bag:
        for rel, (typ, qos) in topics.items():
            bag.add_topic(f"{ns}/{rel}", typ, qos=qos)
        te, ts, tp, tc = (f"{ns}/{r}" for r in topics)
        nan = float("nan")
        for k in range(rec.n):
            s = int(stamps[k])
            bag.write(te, M.joint_state(s, float(rec.encoder[k])), s)
            bag.write(ts, M.strain_gauges(s, float(rec.strain_a[k]), float(rec.strain_b[k])), s)
            ok = bool(rec.psd_valid[k])
            bag.write(tp, M.psd_spot(s, float(rec.psd_x[k]) if ok else nan, 0.0 if ok else nan, ok), s)
            bag.write(tc, M.motor_command(s, float(rec.voltage[k])), s)
    return Path(path)
