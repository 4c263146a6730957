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

from ..parameters import ParameterError
from .messages import (
    MOTOR_COMMAND, STAGE_COMMAND, STAGE_REQUEST, motor_command_values, stage_request_values,
)
from .base import NodeComponent, Port, Publish, QOS_RELIABLE, SampleSync

__all__ = ["StageNode", "STAGE_PORTS"]

STAGE_PORTS = (
    Port("pointing/stage_request", STAGE_REQUEST, QOS_RELIABLE),
    Port("motor/cmd", MOTOR_COMMAND, QOS_RELIABLE),
)


class StageNode(NodeComponent):
    """Base of ``coarse_controller`` and ``fine_controller``; subclasses set ``stage`` and ``sensors``."""

    stage = ""
    sensors: tuple[str, ...] = ()

    def __init__(self, overrides: Mapping[str, Any] | None = None) -> None:
        super().__init__(overrides)
        from .base import rig_for

        self.rig = rig_for({})
        self.ctrl = self.make_controller(self.params)
        self.sync = SampleSync(self.sensors, int(round(self.rig.dt * 1e9)))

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
        self.ctrl = self.make_controller(self.params)  # a new design, idle until the next start
        self.warm_up()

    def warm_up(self) -> None:
        warm = getattr(self.ctrl, "warm_up", None)
        if warm is not None:
            warm()

    def on_message(self, topic: str, msg: Any, now: int) -> Publish:
        if topic == "pointing/stage_request":
            rq = stage_request_values(msg)
            if rq.stage == self.stage:
                self.dispatch(rq)
            return []
        if topic == "motor/cmd":
            c = motor_command_values(msg)
            self.ctrl.track(c.voltage, c.stamp_ns * 1e-9)
            return []
        stamp, value = self.extract(topic, msg)
        from .messages import stage_command

        out: Publish = []
        for s in self.sync.offer(topic, stamp, value):
            # a reading lost in transport holds its last value for this sample (counted in sync.filled)
            u, mode = self.compute(s.stamp * 1e-9, s.values, s.missing)
            out.append((f"{self.stage}/cmd", stage_command(s.stamp, u, self.stage, mode)))
        return out

    def dispatch(self, rq: Any) -> None:  # pragma: no cover - abstract
        raise NotImplementedError
