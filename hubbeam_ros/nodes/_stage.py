"""What the two pointing-stage nodes share: sample sync, stage requests, command tracking.

A stage node steps its controller once per sample, when its sensor topics of
that sample have all arrived, or with a lost reading held at its last value
once the next sample shows it will not come (:class:`~hubbeam_ros.nodes.base.SampleSync`),
and publishes the proposed command as a ``StageCommand``. It carries out
the supervisor's ``pointing/stage_request`` messages addressed to it
(start/stop) and keeps its controller bumpless by tracking the command
actually applied (``motor/cmd``), in that order within a sample, exactly as
:func:`hubbeam_ros.control.closed_loop.run_closed_loop` does.
"""

from __future__ import annotations

from typing import Any, Mapping

from ..parameters import ParameterError, ParamSpec
from .messages import (
    MOTOR_COMMAND, STAGE_COMMAND, STAGE_REQUEST, motor_command_values, stage_request_values,
)
from .base import MOTOR_CMD_SOURCES, NodeComponent, Port, Publish, QOS_RELIABLE, SampleSync

__all__ = ["StageNode", "STAGE_PORTS"]

#: The stage nodes' own parameters (beside their controller's)
STAGE_NODE_PARAMS = (
    ParamSpec("wait_for_applied", "bool", "lock-step: compute sample k+1 only once the applied command of sample k "
              "(motor/cmd) has come, so that the order of arrival across processes cannot change the run",
              read_only=True),
)

STAGE_PORTS = (
    Port("pointing/stage_request", STAGE_REQUEST, QOS_RELIABLE),
    Port("motor/cmd", MOTOR_COMMAND, QOS_RELIABLE),
)


class StageNode(NodeComponent):
    """Base of ``coarse_controller`` and ``fine_controller``; subclasses set ``stage`` and ``sensors``."""

    stage = ""
    sensors: tuple[str, ...] = ()
    publisher_aware = ("motor/cmd",)

    def __init__(self, overrides: Mapping[str, Any] | None = None) -> None:
        super().__init__(overrides)
        from .base import rig_for

        self.rig = rig_for({})
        self.ctrl = self.make_controller(self._ctrl_params())
        self.period_ns = int(round(self.rig.dt * 1e9))
        self.sync = SampleSync(self.sensors, self.period_ns)
        self.ignored_motor_cmd = 0
        self.applied_upto: int | None = None  # stamp of the newest applied command tracked
        self.waiting: list[Any] = []  # lock-step: joined samples waiting for the previous sample's command

    def _ctrl_params(self) -> dict[str, Any]:
        own = {sp.name for sp in STAGE_NODE_PARAMS}
        return {k: v for k, v in self.params.items() if k not in own}

    def make_controller(self, params: Mapping[str, Any]) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def compute(self, t: float, values: Mapping[str, Any], missing: tuple = ()) -> tuple[float, str]:  # pragma: no cover
        """The stage's command for sample ``t``; ``missing`` names the readings lost in transport (held in ``values``)."""
        raise NotImplementedError

    def extract(self, topic: str, msg: Any) -> tuple[int, Any]:  # pragma: no cover
        raise NotImplementedError

    def validate(self, params: Mapping[str, Any]) -> None:
        ctrl = getattr(self, "ctrl", None)
        if ctrl is not None and getattr(ctrl, "active", False) and params != self.params:
            raise ParameterError(f"the {self.stage} stage is driving the motor; stop it (supervisor stop) before retuning")

    def on_parameters(self, changed: Mapping[str, Any]) -> None:
        self.ctrl = self.make_controller(self._ctrl_params())  # a new design, idle until the next start
        self.warm_up()

    def warm_up(self) -> None:
        warm = getattr(self.ctrl, "warm_up", None)
        if warm is not None:
            warm()

    def on_message_from(self, topic: str, msg: Any, now: int, publisher: str) -> Publish:
        if publisher not in MOTOR_CMD_SOURCES:
            self.ignored_motor_cmd += 1  # not the supervisor's: not what the amplifier applied
            return []
        return self.on_message(topic, msg, now)

    def on_message(self, topic: str, msg: Any, now: int) -> Publish:
        if topic == "pointing/stage_request":
            rq = stage_request_values(msg)
            if rq.stage == self.stage:
                self.dispatch(rq)
            return []
        if topic == "motor/cmd":
            c = motor_command_values(msg)
            self.ctrl.track(c.voltage, c.stamp_ns * 1e-9)
            self.applied_upto = c.stamp_ns if self.applied_upto is None else max(self.applied_upto, c.stamp_ns)
            return self._run(self._ready_waiting()) if self.waiting else []
        stamp, value = self.extract(topic, msg)
        joined = self.sync.offer(topic, stamp, value)
        if self.params["wait_for_applied"] and self.applied_upto is not None and joined:
            # lock-step: sample k+1 waits for the applied command of sample k (the stage's estimator takes it
            # first, as in the embedded runtime); a newer sample releases an older one that waited in vain
            if self.waiting:
                joined = self.waiting + joined
            self.waiting = [s for s in joined if s.stamp - self.period_ns > self.applied_upto]
            held = {id(s) for s in self.waiting}
            ready = [s for s in joined if id(s) not in held]
            if len(self.waiting) > 1:
                ready += self.waiting[:-1]
                self.waiting = self.waiting[-1:]
            return self._run(ready)
        return self._run(joined)

    def _ready_waiting(self) -> list[Any]:
        ready = [s for s in self.waiting if s.stamp - self.period_ns <= self.applied_upto]
        self.waiting = [s for s in self.waiting if s.stamp - self.period_ns > self.applied_upto]
        return ready

    def _run(self, samples: list[Any]) -> Publish:
        from .messages import stage_command

        out: Publish = []
        for s in sorted(samples, key=lambda j: j.stamp):
            # a reading lost in transport holds its last value for this sample (counted in sync.filled)
            u, mode = self.compute(s.stamp * 1e-9, s.values, s.missing)
            out.append((f"{self.stage}/cmd", stage_command(s.stamp, u, self.stage, mode)))
        return out

    def dispatch(self, rq: Any) -> None:  # pragma: no cover - abstract
        raise NotImplementedError
