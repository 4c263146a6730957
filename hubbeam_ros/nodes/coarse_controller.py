"""Node ``coarse_controller``: encoder and strain feedback that slews the spot into the PSD range.

Wraps :class:`hubbeam_ros.control.coarse.CoarseController`. Subscribes
``encoder``, ``strain`` (sensor QoS), ``pointing/stage_request`` and
``motor/cmd``; publishes its proposal on ``coarse/cmd`` (StageCommand; mode
``idle``, ``slew`` or ``done`` once the shaped reference has ended).
"""

from __future__ import annotations

import sys
from typing import Any, Mapping

from ..control.coarse import PARAMS, CoarseController
from .messages import JOINT_STATE, STAGE_COMMAND, STRAIN_GAUGES, joint_state_values, strain_gauges_values
from ._stage import STAGE_NODE_PARAMS, STAGE_PORTS, StageNode
from .base import Port, QOS_RELIABLE, QOS_SENSOR


class CoarseControllerNode(StageNode):
    node_name = "coarse_controller"
    stage = "coarse"
    sensors = ("encoder", "strain")
    subscribes = (Port("encoder", JOINT_STATE, QOS_SENSOR), Port("strain", STRAIN_GAUGES, QOS_SENSOR)) + STAGE_PORTS
    publishes = (Port("coarse/cmd", STAGE_COMMAND, QOS_RELIABLE),)
    parameters = PARAMS + STAGE_NODE_PARAMS

    def make_controller(self, params: Mapping[str, Any]) -> CoarseController:
        return CoarseController(self.rig, params)

    def extract(self, topic: str, msg: Any) -> tuple[int, Any]:
        if topic == "encoder":
            v = joint_state_values(msg)
            return v.stamp_ns, v.angle
        v = strain_gauges_values(msg)
        return v.stamp_ns, (v.strain_a, v.strain_b)

    def compute(self, t: float, values: Mapping[str, Any], missing: tuple = ()) -> tuple[float, str]:
        sa, sb = values["strain"]
        u = self.ctrl.step(t, values["encoder"], sa, sb)
        c = self.ctrl
        return u, ("done" if c.slew_done else "slew" if c.active else "idle")

    def dispatch(self, rq: Any) -> None:
        if rq.action == "start":
            self.ctrl.start(rq.stamp_ns * 1e-9, rq.hub_angle, rq.target_angle)
        else:
            self.ctrl.stop()


def main(args=None) -> int:
    from ..runtime.rclpy_binding import run_component

    return run_component(CoarseControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
