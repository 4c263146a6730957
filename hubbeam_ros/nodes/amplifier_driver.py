"""Node ``amplifier_driver``: the only writer of the amplifier's DAC.

It applies each ``motor/cmd`` (the supervisor's command) to the DAC, after
enforcing the amplifier's voltage limit (``rig.yaml``: ``drive.v_max``) and,
when set, a slew limit; and it is the graph's last line of safety: when the
newest command is older than ``command_deadline`` (the supervisor died, hung,
or its messages stopped), it writes 0 V and says so on ``/diagnostics``,
until commands come again. A non-finite command is refused (0 V, counted).

**Playout** (``playout_latency`` > 0, for a graph whose 1 kHz path crosses
processes over DDS): the command of the sample stamped ``t_k`` is written
at ``t_k + playout_latency``, not at its arrival: at the first watchdog
tick at or after that instant (the watchdog then ticks every sample; the
tick's phase is learnt, so that a late tick never moves a write to the
next one). This node's clock must be the acquisition's (one machine, or
the DAQ's own clock: the DAC and the ADC are one card). The hops' jitter
then no longer changes how long each command acts (a fine-stage pulse of
2 ms stays 2 ms); the price is a constant delay, which the controllers see
as the loop's latency. A command that arrives after its instant is written
at once and counted (``late``); a sample whose command never comes holds
the previous one. ``playout_latency: 0`` (the default; the ``rig`` layout,
where the path is one process) writes each command as it arrives.

**Who may move the motor.** Only the nodes named in ``motor_publishers``
(the supervisor) may: a ``motor/cmd`` from any other publisher is refused
(not written, not counted as a command), counted (``refused_publisher``)
and named on ``/diagnostics``, where the runtime identifies the publisher:
the embedded runtime always (in ``rig_host`` a command that comes over DDS
from another process is such a publisher, ``<dds>``; a replayed recording,
``<bag>``, is accepted). Under plain rclpy the publisher is not identified
here; there the middleware's security (SROS2 permissions) has to keep
other nodes off the topic.

What it writes is published on ``amplifier/applied`` (MotorCommand, stamped
with the command's sample stamp; the watchdog's 0 V with the node clock), so
a bag records what really reached the amplifier.

``sink`` names the DAC: ``topic`` in simulation (the ``plant_sim`` node
applies ``amplifier/applied`` to the stand-in), or a hardware spec
``MODULE:FACTORY[,key=value...]`` whose object has ``write(volts)``
(:mod:`hubbeam_ros.nodes._hardware`; the simulated DAQ is
``hubbeam_ros.rig.sim_daq:make_sim_daq``). So the simulated and the bench
graphs differ only in their sources and sinks.
"""

from __future__ import annotations

import math
import sys
from typing import Any, Mapping

from ..parameters import ParameterError, ParamSpec
from . import messages as M
from ._hardware import open_hardware
from .base import REPLAYED, AgeStats, NodeComponent, Port, Publish, QOS_RELIABLE, rig_for

PARAMS = (
    ParamSpec("sink", "str", "the DAC: 'topic' (simulation: plant_sim applies amplifier/applied) or "
              "MODULE:FACTORY[,key=value...] of the hardware, write(volts)", read_only=True),
    ParamSpec("command_deadline", "float", "write 0 V when the newest command is older than this", 0.002, 1.0, unit="s"),
    ParamSpec("watchdog_period", "float", "how often the command age is checked (with playout: at most the sample period)",
              0.001, 0.1, unit="s"),
    ParamSpec("playout_latency", "float", "write the command of sample t_k at t_k + this (0: as it arrives); the "
              "controllers' loop_latency", 0.0, 0.05, unit="s", read_only=True),
    ParamSpec("slew_limit", "float", "largest change of the written voltage per second (0: none)", 0.0, 1e7, unit="V/s"),
    ParamSpec("diagnostics_period", "float", "period of the amplifier's /diagnostics", 0.01, 60.0, unit="s"),
    ParamSpec("rig_file", "str", "rig YAML; empty for the package's config/rig.yaml", read_only=True),
    ParamSpec("motor_publishers", "str", "comma-separated nodes whose motor/cmd is applied; any other publisher is "
              "refused where the runtime identifies it", read_only=True),
)


class AmplifierDriver(NodeComponent):
    node_name = "amplifier_driver"
    subscribes = (Port("motor/cmd", M.MOTOR_COMMAND, QOS_RELIABLE),)
    publishes = (
        Port("amplifier/applied", M.MOTOR_COMMAND, QOS_RELIABLE),
        Port("/diagnostics", M.DIAGNOSTIC_ARRAY, QOS_RELIABLE),
    )
    parameters = PARAMS
    period_param = "watchdog_period"
    publisher_aware = ("motor/cmd",)

    def __init__(self, overrides: Mapping[str, Any] | None = None) -> None:
        super().__init__(overrides)
        self.rig = rig_for(self.params)
        sink = self.params["sink"]
        self.hw = None if sink == "topic" else open_hardware(sink, self.rig.to_dict(), "sink")
        self.v = 0.0
        self.last_rx: int | None = None
        self.last_write: int | None = None
        self.timed_out = False
        self.commands = 0
        self.limited = 0
        self.refused = 0
        self.deadline_trips = 0
        self.last_diag: int | None = None
        #: age of each command on arrival: the loop's latency from the acquisition to the amplifier
        self.ages = AgeStats()
        #: playout: (due instant, stamp, volts) of commands waiting for their instant, in stamp order
        from collections import deque

        self.pending: Any = deque()
        self._tick_period = int(round(self.params["watchdog_period"] * 1e9))
        self._tick_ref: int | None = None
        self._tick_early = 0
        self.late = 0
        self.superseded = 0
        self.allowed = {n.strip() for n in self.params["motor_publishers"].split(",") if n.strip()} | {REPLAYED}
        self.refused_publisher = 0
        self.intruders: set[str] = set()

    def validate(self, params: Mapping[str, Any]) -> None:
        if params["playout_latency"] > 0:
            dt = rig_for(params).dt
            if params["watchdog_period"] > dt * (1 + 1e-9):
                raise ParameterError(
                    f"amplifier_driver: playout_latency {params['playout_latency']:g} s needs watchdog_period at most the "
                    f"sample period {dt:g} s (it writes each command at a watchdog tick), got {params['watchdog_period']:g} s")

    def _write(self, stamp: int, v: float, now: int) -> Publish:
        slew = self.params["slew_limit"]
        if slew > 0 and self.last_write is not None:
            dv = slew * max(now - self.last_write, 0) * 1e-9
            if abs(v - self.v) > dv:
                v = self.v + math.copysign(dv, v - self.v)
                self.limited += 1
        self.v = v
        self.last_write = now
        if self.hw is not None:
            self.hw.write(v)
        return [("amplifier/applied", M.motor_command(stamp, v))]

    def on_message_from(self, topic: str, msg: Any, now: int, publisher: str) -> Publish:
        if publisher not in self.allowed:
            self.refused_publisher += 1
            self.intruders.add(publisher)
            return []
        return self.on_message(topic, msg, now)

    def on_message(self, topic: str, msg: Any, now: int) -> Publish:
        c = M.motor_command_values(msg)
        self.ages.add(now - c.stamp_ns)
        self.commands += 1
        self.last_rx = now
        self.timed_out = False
        v = float(c.voltage)
        if not math.isfinite(v):
            self.refused += 1
            v = 0.0
        lim = self.rig.v_max
        if abs(v) > lim:
            self.limited += 1
            v = math.copysign(lim, v)
        D = self.params["playout_latency"]
        if D > 0:
            due = self._on_tick_grid(c.stamp_ns + int(round(D * 1e9)) - self._tick_period // 2)
            if due > now:
                self.pending.append((due, c.stamp_ns, v))
                return []
            self.late += 1
            # written at once; anything still waiting is older (commands come in stamp order)
            self.superseded += len(self.pending)
            self.pending.clear()
        return self._write(c.stamp_ns, v, now)

    def _on_tick_grid(self, t: int) -> int:
        """The first instant at or after ``t`` half a period before an on-time watchdog tick.

        Called with ``due - P/2``, the write falls on the first on-time tick at or after
        ``due``, and the instant it waits for lies half a period before that tick: a tick's
        lateness (timer jitter, under half a period) never moves a write to the next
        tick, so every command acts for exactly one tick period.
        """
        if self._tick_ref is None:
            return t
        P = self._tick_period
        target = self._tick_ref + self._tick_early - P // 2  # mid-way between two on-time ticks
        return t + (target - t) % P

    def _note_tick(self, now: int) -> None:
        """Learn the phase of the on-time ticks: the earliest seen (jitter only delays a tick)."""
        P = self._tick_period
        if self._tick_ref is None:
            self._tick_ref, self._tick_early = now % P, 0
            return
        dev = (now - self._tick_ref + P // 2) % P - P // 2
        if dev < self._tick_early:
            self._tick_early = dev

    def _play(self, now: int) -> Publish:
        """Write the newest command whose instant has come (older ones that were due too are superseded)."""
        q = self.pending
        item = None
        while q and q[0][0] <= now:
            if item is not None:
                self.superseded += 1
            item = q.popleft()
        return [] if item is None else self._write(item[1], item[2], now)

    def on_timer(self, now: int) -> Publish:
        if self.params["playout_latency"] > 0:
            self._note_tick(now)
        out: Publish = self._play(now) if self.pending else []
        dl = self.params["command_deadline"] * 1e9
        if self.last_rx is not None and not self.timed_out and now - self.last_rx > dl:
            self.timed_out = True
            self.deadline_trips += 1
            self.last_write = None  # 0 V at once, whatever the slew limit
            self.pending.clear()
            out += self._write(now, 0.0, now)
        if self.last_diag is None or now - self.last_diag >= self.params["diagnostics_period"] * 1e9 - 1:
            self.last_diag = now
            age = (now - self.last_rx) * 1e-9 if self.last_rx is not None else math.inf
            level = "error" if self.timed_out else ("warn" if self.refused_publisher else "ok")
            text = (f"no command for {age:.3f} s (deadline {self.params['command_deadline']:g} s): 0 V"
                    if self.timed_out else ("waiting for the first command" if self.last_rx is None else "applying"))
            vals = {"voltage": f"{self.v:.4f}", "commands": self.commands, "limited": self.limited,
                    "refused_non_finite": self.refused, "deadline_trips": self.deadline_trips,
                    "playout_latency_s": self.params["playout_latency"], "late": self.late, "superseded": self.superseded,
                    "refused_publisher": self.refused_publisher, "intruders": ",".join(sorted(self.intruders)),
                    "sink": self.params["sink"], **self.ages.summary("sample_to_amplifier")}
            out.append(("/diagnostics", M.diagnostic_array(now, [("hubbeam: amplifier", level, text, vals, "hubbeam")])))
        return out


def main(args=None) -> int:
    from ..runtime.rclpy_binding import run_component

    return run_component(AmplifierDriver, args)


if __name__ == "__main__":
    sys.exit(main())
