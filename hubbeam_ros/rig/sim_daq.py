"""A simulated DAQ: the plant stand-in behind the DAQ seam, in real time.

It lets the bench graph (``bench.launch.py``: a ``daq`` node, the sensor
drivers, the controllers, the supervisor, the ``amplifier_driver``) run off
the bench exactly as it runs on the rig: the graph only sees digitised
readings from ``read()`` and only acts through ``write(volts)``.

Like real hardware it does not wait for the software. The plant advances
with the wall clock (``time.monotonic_ns``) in whole sample periods, whatever
the graph does: a read that comes late finds the plant already moved on with
the voltage last written (the missed samples are counted), and a write takes
effect at the instant it is made (to 0.1 ms), held until the next one: the
loop's latency is physics here, not a modelling choice.

Per period the cost is constant: the plant is advanced in a few segments
whose lengths are whole multiples of 0.1 ms, so its step matrices come from
a small cache (no matrix exponential per sample, whatever the timing jitter).

The options of :func:`make_sim_daq` (given after the spec,
``hubbeam_ros.rig.sim_daq:make_sim_daq,seed=2,initial_angle=-0.3``):
``seed`` (sensor noise and the stand-in's hidden friction), ``initial_angle``
(rad), ``plant`` (a plant plug-in ``MODULE:FACTORY``, default the stand-in),
``process`` (1, the default: the stand-in in a process of its own,
:mod:`hubbeam_ros.rig.daq_process`; 0: inside the caller).
"""

from __future__ import annotations

import math
import time
from typing import Any, Mapping

from ..plugins import load_factory
from .params import Rig, load_rig
from .sensors import Encoder, Psd, StrainGauges, sensor_rng

__all__ = ["SimDaq", "make_sim_daq"]

_QUANTUM_NS = 100_000  # write instants are kept to 0.1 ms


class SimDaq:
    """The stand-in and the datasheet's sensor chain behind ``read()`` / ``write(volts)``.

    Parameters
    ----------
    rig : Rig
    plant : object
        A plant of the plug-in contract (``reset``, ``advance``, ``outputs``).
    seed : int
        Seed of the sensor noise.
    initial_angle : float
        Hub angle at the first read, rad, at rest.
    clock : callable, optional
        Monotonic clock in ns (default ``time.monotonic_ns``); tests pass their own.
    max_catch_up : int
        Most periods advanced in one read; a longer stall of the caller is
        counted (``stalls``) and the plant skips the rest (its time re-anchors).
    """

    def __init__(self, rig: Rig, plant: Any, *, seed: int = 0, initial_angle: float = 0.0,
                 clock=time.monotonic_ns, max_catch_up: int = 200) -> None:
        self.rig = rig
        self.plant = plant
        self.initial_angle = float(initial_angle)
        self.period_ns = int(round(rig.dt * 1e9))
        self._clock = clock
        self.max_catch_up = int(max_catch_up)
        self.encoder = Encoder.from_rig(rig)
        self.gauges = StrainGauges.from_rig(rig, sensor_rng(int(seed), "strain"))
        self.psd = Psd.from_rig(rig, sensor_rng(int(seed), "psd"))
        self._t0: int | None = None
        self._epoch = 0
        self.k = 0
        self._v = 0.0  # the voltage held at the amplifier now
        self._writes: list[tuple[int, float]] = []  # (monotonic ns, volts) since the plant's last period
        self.missed = 0  # sample instants no read came for
        self.stalls = 0
        self.writes = 0
        self._last: dict[str, Any] | None = None

    # -- the seam -----------------------------------------------------------------
    def read(self, now_ns: int | None = None) -> dict[str, Any]:
        """The latest sample: digitised readings, its stamp and counter, and the truth.

        ``now_ns`` is the caller's clock (ROS time) at the first read: the DAQ's
        own clock starts there, so stamps are ``epoch + counter * period``.
        Reading twice within one period returns the same sample (same counter).
        """
        m = self._clock()
        if self._t0 is None:
            return self.begin(m, int(now_ns) if now_ns is not None else 0)
        target = (m - self._t0) // self.period_ns
        if target <= self.k:
            return dict(self._last)
        n = target - self.k
        self.missed += n - 1
        if n > self.max_catch_up:
            self.stalls += 1
            skip = n - self.max_catch_up
            self._t0 += skip * self.period_ns  # the plant's time re-anchors: it cannot run the stall
            self._epoch += skip * self.period_ns
            n = self.max_catch_up
            target = self.k + n
        for _ in range(n):
            self._advance_period()
        return self._sample()

    def begin(self, t0_mono_ns: int, epoch_ns: int) -> dict[str, Any]:
        """Start acquiring: sample 0 (the plant reset, at rest) is at monotonic ``t0_mono_ns``, stamp ``epoch_ns``."""
        self._t0 = int(t0_mono_ns)
        self._epoch = int(epoch_ns)
        self.plant.reset(self.initial_angle)
        return self._sample()

    def write(self, volts: float, at_ns: int | None = None) -> None:
        """Hold ``volts`` at the amplifier from now (or monotonic ``at_ns``) on (saturated at the rig's limit)."""
        v = float(volts)
        if not math.isfinite(v):
            v = 0.0
        v = max(-self.rig.v_max, min(self.rig.v_max, v))
        self._writes.append((self._clock() if at_ns is None else int(at_ns), v))
        self.writes += 1

    def close(self) -> None:
        self.write(0.0)

    # -- internals -------------------------------------------------------------------
    def _advance_period(self) -> None:
        start = self._t0 + self.k * self.period_ns
        end = start + self.period_ns
        pos = 0
        while self._writes and self._writes[0][0] < end:
            t_w, v = self._writes.pop(0)
            off = min(self.period_ns, max(0, int(round((t_w - start) / _QUANTUM_NS)) * _QUANTUM_NS))
            if off > pos:
                self.plant.advance(self._v, (off - pos) * 1e-9)
                pos = off
            self._v = v
        if pos < self.period_ns:
            self.plant.advance(self._v, (self.period_ns - pos) * 1e-9)
        self.k += 1

    def _sample(self) -> dict[str, Any]:
        o = self.plant.outputs()
        x, y, ok = self.psd.read(o["spot_x"], o["spot_y"])
        a, b = self.gauges.read((o["strain_a"], o["strain_b"])).tolist()
        truth = dict(o)
        truth["hub_rate"] = float(getattr(self.plant, "hub_rate", math.nan))
        truth["hub_stuck"] = bool(self.plant.is_stuck()) if hasattr(self.plant, "is_stuck") else False
        self._last = {
            "stamp_ns": self._epoch + self.k * self.period_ns,
            "counter": self.k,
            "hub_angle": float(self.encoder.read(o["hub_angle"])),
            "strain_a": a,
            "strain_b": b,
            "x": float(x),
            "y": float(y),
            "in_range": bool(ok),
            "truth": truth,
            "voltage": self._v,
        }
        return dict(self._last)


def make_sim_daq(rig: Mapping[str, Any] | Rig, options: Mapping[str, Any]) -> Any:
    """DAQ factory: the stand-in (or ``options['plant']``) behind the DAQ seam, in real time.

    With ``process=1`` (the default) the stand-in runs in a process of its own
    (:class:`~hubbeam_ros.rig.daq_process.SimDaqProcess`), as the rig runs
    beside the lab PC; ``process=0`` computes it inside the caller, on the
    caller's time (:class:`SimDaq`).
    """
    r = rig if isinstance(rig, Rig) else load_rig(rig)
    if _flag(options.get("process", 1)):
        from .daq_process import SimDaqProcess

        return SimDaqProcess(r.to_dict(), options)
    seed = int(options.get("seed", 0))
    factory = load_factory(str(options.get("plant", "hubbeam_ros.rig.standin:make_standin")), "plant")
    plant = factory(r.to_dict(), seed)
    return SimDaq(r, plant, seed=seed, initial_angle=float(options.get("initial_angle", 0.3)))


def _flag(value: Any) -> bool:
    if isinstance(value, bool):
        return value
    text = str(value).strip().lower()
    if text in ("1", "true", "yes", "on"):
        return True
    if text in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"simulated DAQ option process={value!r}: give 1 (the stand-in in its own process) or 0 (in the caller)")
