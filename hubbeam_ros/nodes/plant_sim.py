"""Node ``plant_sim``: the plant stand-in, driven by ``amplifier/applied``, publishing ``plant/truth``.

Simulation only: the physical rig behind the sensors and the amplifier. The
plant is built by ``FACTORY(rig: dict, seed: int)`` named by the ``plant``
parameter (``MODULE:FACTORY``, the contract's plug-in; default the built-in
stand-in :func:`hubbeam_ros.rig.standin.make_standin`).

Real time (``lockstep: false``, the default). At each tick of its sample
timer the plant advances over the time since the last tick *in whole
periods* (a late tick advances two or more: the rig does not wait for the
software; counted as ``overruns``), then its noise-free values are published
stamped with the plant's own sample time, which steps by whole periods and
never goes back: a clock that steps backwards (NTP) or jumps far ahead
(more than ``max_catch_up`` periods, counted as ``clock_jumps``) costs one
period, never a crash. The voltage switches at the instant each
``amplifier/applied`` message arrives (to 0.1 ms), so a command that comes
late is applied late, as on the rig. The step costs the same whatever the
timer's jitter: segment lengths are whole multiples of 0.1 ms, and the
plant caches their step matrices.

With ``physics: process`` (the ``rig`` layout's choice) the plant runs in a
process of its own on its own clock (:mod:`hubbeam_ros.rig.daq_process`),
as the rig runs beside the lab PC: this node forwards each applied voltage
to it at once and publishes its newest sample at each tick, so the
physics costs the graph's process nothing.

Lock-step (``lockstep: true``): ``plant_sim`` is the clock of a simulation
that runs across processes as fast as the graph allows (meant to repeat the
embedded runtime's run bit for bit: test/test_ros_graph_real.py).
It publishes ``/clock`` with each sample; the other nodes run with
``use_sim_time: true``. After publishing sample ``k`` it waits for the
amplifier's command stamped ``t_k`` and only then advances one period and
publishes sample ``k + 1``: the command computed from sample ``k`` acts over
``[t_k, t_k+1]``, exactly as in ``hubbeam sim``. If no command comes within
``lockstep_timeout`` of wall time (a lost message), it advances with the
held voltage and counts it; until the very first command has come (the
other nodes are still starting), it offers the first sample again instead.
"""

from __future__ import annotations

import math
import sys
from typing import Any, Mapping

from ..parameters import ParameterError, ParamSpec
from ..plugins import PluginError, load_factory
from . import messages as M
from ._hardware import open_hardware
from .base import NodeComponent, Port, Publish, QOS_RELIABLE, QOS_SENSOR, rig_for

PARAMS = (
    ParamSpec("plant", "str", "plant factory MODULE:FACTORY, called as FACTORY(rig: dict, seed: int)", read_only=True),
    ParamSpec("model_file", "str", "a hubbeam-model/1 file (hubbeam diagnose --save-model): simulate that model "
              "instead of the plant factory; empty: the factory", read_only=True),
    ParamSpec("model_structure", "str", "model_file's beam structure: 'fitted' (the file's modes, first-order line "
              "of sight) or 'converged' (the datasheet's rig converged: 8 modes, exact line of sight)", read_only=True),
    ParamSpec("seed", "int", "seed passed to the plant factory", low=0, read_only=True),
    ParamSpec("initial_angle", "float", "hub angle at start, beams straight, at rest", low=-3.2, high=3.2, read_only=True, unit="rad"),
    ParamSpec("lockstep", "bool", "be the clock (/clock) and wait for each sample's command (simulation across processes)", read_only=True),
    ParamSpec("lockstep_timeout", "float", "lock-step: wall time to wait for a sample's command before going on with the held one", 0.001, 10.0, unit="s"),
    ParamSpec("start_delay", "float", "wait this long after start before the first sample (let the other nodes come up)", 0.0, 600.0, read_only=True, unit="s"),
    ParamSpec("max_catch_up", "int", "real time: most periods one tick advances; a longer gap is a clock jump", 1, 100000),
    ParamSpec("diagnostics_period", "float", "period of the plant's /diagnostics (0: none)", 0.0, 60.0, unit="s"),
    ParamSpec("rig_file", "str", "rig YAML; empty for the package's config/rig.yaml", read_only=True),
    ParamSpec("physics", "str", "real time: 'inline' (the plant computed in this node's callbacks) or 'process' "
              "(in a process of its own on its own clock, as a rig runs beside the lab PC; "
              "hubbeam_ros.rig.daq_process)", read_only=True),
)

_REQUIRED = ("reset", "advance", "outputs")
_QUANTUM_NS = 100_000  # voltage switches are kept to 0.1 ms


class PlantSim(NodeComponent):
    node_name = "plant_sim"
    subscribes = (Port("amplifier/applied", M.MOTOR_COMMAND, QOS_RELIABLE),)
    publishes = (
        Port("plant/truth", M.PLANT_TRUTH, QOS_SENSOR),
        Port("/clock", M.CLOCK, QOS_RELIABLE),
        Port("/diagnostics", M.DIAGNOSTIC_ARRAY, QOS_RELIABLE),
    )
    parameters = PARAMS

    def __init__(self, overrides: Mapping[str, Any] | None = None) -> None:
        super().__init__(overrides)
        self.rig = rig_for(self.params)
        self.lockstep = bool(self.params["lockstep"])
        self.physics = None  # the plant's own process (physics: process)
        if self.params["physics"] not in ("inline", "process"):
            raise ParameterError(f"plant_sim: physics {self.params['physics']!r} is neither 'inline' nor 'process'")
        if self.params["physics"] == "process":
            if self.params["model_file"]:
                raise ParameterError("plant_sim: model_file runs the model inline; set physics 'inline'")
            if self.lockstep:
                raise ParameterError("plant_sim: physics 'process' runs on its own clock, in real time; "
                                     "lock-step needs physics 'inline'")
            self._init_common()
            spec = (f"hubbeam_ros.rig.sim_daq:make_sim_daq,seed={int(self.params['seed'])},"
                    f"initial_angle={float(self.params['initial_angle'])!r},plant={self.params['plant']}")
            self.physics = open_hardware(spec, self.rig.to_dict(), "source")
            self.last_counter: int | None = None
            return
        if self.params["model_file"]:
            from ..gap.model_file import model_plant

            from ..gap.model_file import STRUCTURES

            if self.params["model_structure"] not in STRUCTURES:
                raise ParameterError(f"plant_sim: model_structure {self.params['model_structure']!r} is none of "
                                     f"{', '.join(STRUCTURES)}")
            self.plant = model_plant(self.params["model_file"], self.rig, self.params["model_structure"])
        else:
            factory = load_factory(self.params["plant"], "plant")
            self.plant = factory(self.rig.to_dict(), int(self.params["seed"]))
        missing = [m for m in _REQUIRED if not callable(getattr(self.plant, m, None))]
        if missing:
            raise PluginError(f"plant {self.params['plant']} returned an object without {', '.join(missing)}() (see the plant plug-in contract)")
        self.plant.reset(float(self.params["initial_angle"]))
        self._init_common()

    def _init_common(self) -> None:
        if not self.lockstep:  # /clock only in lock-step
            self.publishes = tuple(p for p in type(self).publishes if p.topic != "/clock")
        if self.params["diagnostics_period"] <= 0:
            self.publishes = tuple(p for p in self.publishes if p.topic != "/diagnostics")
        self.period_ns = int(round(self.rig.dt * 1e9))
        self.voltage = 0.0
        self.switches: list[tuple[int, float]] = []  # (offset ns into the current period, volts)
        self.t_plant: int | None = None  # the plant's sample time (stamp of the last truth), ns
        self.anchor = 0  # node clock of the plant's sample 0 (real time)
        self.k = 0  # samples since then
        self.samples = 0
        self.overruns = 0
        self.clock_jumps = 0
        self.lockstep_timeouts = 0
        self.kicks = 0
        self.waiting_since: int | None = None
        self.last_diag: int | None = None
        self.first_now: int | None = None
        self.commanded = False  # lock-step: a command has answered a sample

    @property
    def period(self) -> float:
        return self.params["lockstep_timeout"] if self.lockstep else self.rig.dt

    # -- physics ------------------------------------------------------------------
    def _advance(self, n: int) -> None:
        """Advance ``n`` whole periods, switching the voltage at the recorded offsets."""
        total = n * self.period_ns
        pos = 0
        for off, v in self.switches:
            off = min(total, max(0, off))
            if off > pos:
                self.plant.advance(self.voltage, (off - pos) * 1e-9)
                pos = off
            self.voltage = v
        self.switches.clear()
        while pos < total:  # the rest in whole periods (a first partial one, then whole ones)
            step = self.period_ns - (pos % self.period_ns)
            self.plant.advance(self.voltage, step * 1e-9)
            pos += step

    def _truth(self, repeat: bool = False) -> Publish:
        o = dict(self.plant.outputs())
        if hasattr(self.plant, "hub_rate"):
            o["hub_rate"] = self.plant.hub_rate
        if hasattr(self.plant, "is_stuck"):
            o["hub_stuck"] = self.plant.is_stuck()
        self.samples += 0 if repeat else 1
        out: Publish = [("plant/truth", M.plant_truth_from_outputs(self.t_plant, o))]
        if self.lockstep:
            out.insert(0, ("/clock", M.clock(self.t_plant)))
        return out

    def kick(self, impulse: float) -> None:
        """A knock on the hub (fault injection, :mod:`hubbeam_ros.runtime.faults`): ``impulse`` N m s."""
        plant = getattr(self, "plant", None)
        if plant is None or not callable(getattr(plant, "kick", None)):
            what = "physics 'process'" if self.physics is not None else f"the plant {self.params['plant']}"
            raise PluginError(f"plant_sim: {what} cannot be knocked (the plant needs a kick(impulse) method)")
        plant.kick(float(impulse))
        self.kicks += 1

    # -- callbacks ----------------------------------------------------------------------
    def on_message(self, topic: str, msg: Any, now: int) -> Publish:
        c = M.motor_command_values(msg)
        v = c.voltage if math.isfinite(c.voltage) else 0.0
        if self.physics is not None:
            self.physics.write(v)  # acts at this instant, in the plant's process
            return []
        if self.lockstep:
            if self.t_plant is None or c.stamp_ns != self.t_plant:
                self.switches = [(0, v)]  # a stray command (e.g. the watchdog's 0 V): held from the next period
                return []
            self.switches = [(0, v)]
            self.commanded = True
            return self._lockstep_next(now)
        offset = 0 if self.t_plant is None else now - (self.anchor + self.k * self.period_ns)
        self.switches.append((int(round(offset / _QUANTUM_NS)) * _QUANTUM_NS, v))
        return []

    def _lockstep_next(self, now: int) -> Publish:
        self._advance(1)
        self.t_plant += self.period_ns
        self.waiting_since = now
        return self._truth() + self._diag(now)

    def on_timer(self, now: int) -> Publish:
        if self.first_now is None:
            self.first_now = now
        if self.t_plant is None and now - self.first_now < self.params["start_delay"] * 1e9:
            return []
        if self.physics is not None:
            return self._from_process(now)
        if self.lockstep:
            if self.t_plant is None:  # the first sample, one period after the start (as in hubbeam sim)
                self.t_plant = self.period_ns
                self.waiting_since = now
                return self._truth()
            if now - self.waiting_since >= self.params["lockstep_timeout"] * 1e9 - 1:
                if not self.commanded:
                    # nothing has answered yet (nodes still starting): offer the first sample again
                    self.waiting_since = now
                    return self._truth(repeat=True)
                self.lockstep_timeouts += 1
                return self._lockstep_next(now)
            return []
        P = self.period_ns
        if self.t_plant is None:
            self.t_plant, self.anchor, self.k = now, now, 0
            return self._truth() + self._diag(now)
        # the plant's k-th sample instant is anchor + k P on the node clock (a fixed grid: a tick's jitter,
        # under half a period, never accumulates); advance to the grid instant nearest to now
        n = (now - self.anchor + P // 2) // P - self.k
        if n < 0 or n > self.params["max_catch_up"]:
            # the clock stepped back (NTP) or far ahead (a stall): one period, and the grid starts again here
            self.clock_jumps += 1
            n = 1
            self.anchor = now - (self.k + 1) * P
        elif n > 1:
            self.overruns += n - 1
        n = max(1, n)
        self._advance(n)
        self.k += n
        self.t_plant += n * P
        return self._truth() + self._diag(now)

    def _from_process(self, now: int) -> Publish:
        """physics 'process': publish the plant process's newest sample (its instant, its stamp)."""
        s = self.physics.read(now)
        c = int(s["counter"])
        if self.last_counter is not None:
            if c == self.last_counter:
                return []  # no new sample within the wait: nothing new to say
            self.overruns += max(0, c - self.last_counter - 1)
        self.last_counter = c
        self.t_plant = int(s["stamp_ns"])
        self.samples += 1
        return [("plant/truth", M.plant_truth_from_outputs(self.t_plant, s["truth"]))] + self._diag(now)

    def _diag(self, now: int) -> Publish:
        per = self.params["diagnostics_period"]
        if per <= 0 or (self.last_diag is not None and now - self.last_diag < per * 1e9 - 1):
            return []
        self.last_diag = now
        vals = {"samples": self.samples, "overruns": self.overruns, "clock_jumps": self.clock_jumps,
                "lockstep_timeouts": self.lockstep_timeouts, "mode": "lockstep" if self.lockstep else "real time",
                "physics": self.params["physics"]}
        if self.physics is not None:
            vals["physics_stalls"] = int(getattr(self.physics, "stalls", 0))
            vals["physics_scheduling"] = str(getattr(self.physics, "scheduling", "?"))
        level = "warn" if (self.overruns or self.clock_jumps or self.lockstep_timeouts) else "ok"
        return [("/diagnostics", M.diagnostic_array(self.t_plant, [("hubbeam: plant_sim", level, "simulating", vals, "hubbeam")]))]


def main(args=None) -> int:
    from ..runtime.rclpy_binding import run_component

    return run_component(PlantSim, args)


if __name__ == "__main__":
    sys.exit(main())
