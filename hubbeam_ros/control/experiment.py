"""The identification experiment: what the supervisor's ``excite`` runs, segment by segment.

A pointing bag leaves two things loose (``hubbeam diagnose``, DIAGNOSIS-NOTES):
the PSD's scale (a tilt) hides in the encoder's 0.74 mm of spot per count,
and the presliding stiffness and the PSD scale enter the stuck hub's gain
only as their ratio. The experiment separates them, with the spot on the PSD
the whole time and the command far inside the amplifier's limit:

1. **unload**, then **probe**: the fine stage stopped, the supervisor ramps
   the holding command to 0 V over ``excite_unload_time`` (a preloaded
   hysteretic bearing is softer and creeps), then sends a slow sine of
   ``excite_probe_voltage`` (a few tens of mV, a tenth of break-away or
   less) for ``excite_probe_cycles`` periods of ``excite_probe_period``: the
   hub rocks on its presliding spring by a few microradians, seen through
   the PSD's 10 m lever; the beams follow (the period is ten times the
   first mode's).
2. **moves**: around each of ``excite_clusters`` (the PSD's two ends and its
   centre) the fine stage is moved to ``+/- excite_cluster_half`` about the
   centre (a little more than one encoder count apart: 0.74 mm of spot, so
   the two rests lie on different counts), then ``excite_bisections`` times
   to the middle of the two rests on either side of the count boundary
   between them, as measured by the PSD: a bisection that closes in on the
   boundary, so that rests fall ever nearer to it on both sides. Each move
   ends once the spot has been held there for ``excite_settle_time`` (the
   hub stuck, the beams quiet: a *rest point*, whose encoder count and PSD
   reading the bag records), or after ``excite_move_time``;
3. a last move back to the target the experiment began at.

Why rest points and not the edges the encoder crosses while the hub moves:
the hub moves only in the fine stage's micro-slips, which bend the beams by
millimetres of line of sight, and the gauges' 0.1 microstrain LSB is about
0.45 mm of it; at rest the beams are straight.

:func:`hubbeam_ros.gap.identify.identify_bags` reads the bag: the PSD
scale from the rest points of step 2, the stiffness from step 1.

If the spot drifts more than ``excite_guard`` from where the probe began
(the hub slipped: it does not stick, or the probe was too strong), the probe
ends and the supervisor hands back to the fine stage at the original target.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from ..rig.params import Rig

__all__ = ["Segment", "Experiment", "Bracket", "ExcitationError"]


class ExcitationError(ValueError):
    """The experiment's parameters would leave the PSD or the amplifier's range."""


@dataclass(frozen=True)
class Segment:
    """One step of the experiment. ``probe``: ``duration`` s of ``amplitude`` V at ``period`` s around the
    holding command. ``move``: the fine stage towards ``target_x`` (m), for at most ``duration`` s."""

    kind: str
    duration: float
    target_x: float = 0.0
    amplitude: float = 0.0
    period: float = 0.0
    cluster: int | None = None  # a move of the cluster whose bracket it feeds (and, for a bisection, follows)

    def command(self, elapsed: float, start: float) -> float:
        """An ``unload`` or ``probe`` segment's command ``elapsed`` s into it, from ``start`` V at its start."""
        if self.kind == "unload":
            return start * max(0.0, 1.0 - elapsed / self.duration)
        return self.amplitude * math.sin(2.0 * math.pi * elapsed / self.period)

    def describe(self) -> str:
        if self.kind == "unload":
            return f"unload: the holding command to 0 V over {self.duration:g} s"
        if self.kind == "probe":
            return (f"probe: +/-{self.amplitude * 1e3:.0f} mV sine, {self.period:g} s period, "
                    f"{self.duration / self.period:.0f} cycles")
        return f"move to {self.target_x * 1e3:+.2f} mm"


@dataclass
class Bracket:
    """Two rests on either side of a count boundary, in PSD metres, closing in on it."""

    lo: tuple[float, int] | None = None  # (psd x, encoder count) of the rest below
    hi: tuple[float, int] | None = None

    def observe(self, x: float, count: int) -> None:
        if not math.isfinite(x):
            return
        if self.lo is None or self.hi is None:
            if self.lo is None or x < self.lo[0]:
                if self.lo is not None and self.hi is None:
                    self.hi = self.lo
                self.lo = (x, count)
            else:
                self.hi = (x, count)
            return
        # a new rest replaces the bracket's end with the same count (the boundary stays between the two)
        if count == self.lo[1] and x > self.lo[0]:
            self.lo = (x, count)
        elif count == self.hi[1] and x < self.hi[0]:
            self.hi = (x, count)
        elif self.lo[1] != count != self.hi[1] and self.lo[0] < x < self.hi[0]:
            self.hi = (x, count)  # a count between the two: keep the lower boundary

    def target(self) -> float | None:
        """The middle of the bracket, or None while it does not straddle a boundary."""
        if self.lo is None or self.hi is None or self.lo[1] == self.hi[1]:
            return None
        return 0.5 * (self.lo[0] + self.hi[0])


class Experiment:
    """The segments for the supervisor's parameters, ending back at ``home_target``; the bisections' targets
    are set as the rests come in (:meth:`observe`).

    Raises :class:`ExcitationError` when a target lies outside ``target_limit`` (the hand-off circle) or the
    probe would take the command beyond the amplifier's limit.
    """

    def __init__(self, params: Mapping[str, Any], rig: Rig, home_target: float,
                 target_limit: float | None = None) -> None:
        self.rig = rig
        self.limit = lim = rig.capture_radius if target_limit is None else float(target_limit)
        self.home = float(home_target)
        amp = float(params["excite_probe_voltage"])
        period = float(params["excite_probe_period"])
        cycles = int(params["excite_probe_cycles"])
        if amp > rig.v_max:
            raise ExcitationError(f"the probe (+/-{amp:g} V) would exceed the amplifier's +/-{rig.v_max:g} V: "
                                  f"lower excite_probe_voltage")
        move = float(params["excite_move_time"])
        half = float(params["excite_cluster_half"])
        segs: list[Segment] = []
        if cycles > 0 and amp > 0:
            segs.append(Segment("unload", float(params["excite_unload_time"])))
            segs.append(Segment("probe", cycles * period, amplitude=amp, period=period))
        self.centres = [float(c) for c in params["excite_clusters"]]
        for i, c in enumerate(self.centres):
            ends = (c - half, c + half) if i % 2 == 0 else (c + half, c - half)
            for x in ends:
                if not (math.isfinite(x) and abs(x) <= lim):
                    raise ExcitationError(f"excite_clusters: the target {x:.5f} m (cluster {c:g} m, "
                                          f"+/-{half:g} m) lies outside the hand-off circle (+/-{lim:g} m)")
                segs.append(Segment("move", move, target_x=x, cluster=i))
            segs += [Segment("bisect", move, target_x=c, cluster=i)] * int(params["excite_bisections"])
        if segs and (segs[-1].kind != "move" or segs[-1].target_x != home_target):
            segs.append(Segment("move", move, target_x=self.home))
        if not segs:
            raise ExcitationError("nothing to run: excite_probe_cycles is 0 and excite_clusters is empty")
        self.segments = segs
        self.brackets = [Bracket() for _ in self.centres]

    def __len__(self) -> int:
        return len(self.segments)

    @property
    def longest(self) -> float:
        """The longest the experiment can take, s."""
        return sum(s.duration for s in self.segments)

    def segment(self, i: int) -> Segment:
        """Segment ``i``, a bisection's target resolved from its cluster's bracket (the centre if it has none)."""
        seg = self.segments[i]
        if seg.kind != "bisect":
            return seg
        t = self.brackets[seg.cluster].target()
        x = seg.target_x if t is None else max(-self.limit, min(self.limit, t))
        return Segment("move", seg.duration, target_x=x, cluster=seg.cluster)

    def observe(self, seg: Segment, psd_x: float, hub_angle: float) -> None:
        """A move of a cluster has come to rest at ``psd_x`` (m) with the encoder at ``hub_angle`` (rad)."""
        if seg.cluster is not None and math.isfinite(psd_x) and math.isfinite(hub_angle):
            self.brackets[seg.cluster].observe(psd_x, int(round(hub_angle / self.rig.encoder_resolution)))

    def describe(self) -> str:
        n_b = sum(1 for s in self.segments if s.kind == "bisect")
        parts = [s.describe() for s in self.segments if s.kind == "probe"]
        parts.append(f"rests around {', '.join(f'{c * 1e3:+.1f}' for c in self.centres)} mm "
                     f"({len(self.centres)} x 2 moves and {n_b} bisections in all), then back to "
                     f"{self.home * 1e3:+.2f} mm")
        return "; ".join(parts)
