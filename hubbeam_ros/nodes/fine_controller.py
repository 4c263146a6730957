"""Node ``fine_controller``: the PSD-only fine stage (LQG on the presliding-spring model).

Wraps :class:`hubbeam_ros.control.fine.FineController`. Subscribes ``psd``
and ``encoder`` (sensor QoS; the encoder only detects slips and runaways),
``pointing/stage_request`` and ``motor/cmd``; publishes its proposal on
``fine/cmd`` (StageCommand; mode = the fine stage's mode).
"""

from __future__ import annotations

import math
import sys
from typing import Any, Mapping

from ..control.fine import PARAMS, FineController
from .messages import JOINT_STATE, PSD_SPOT, STAGE_COMMAND, joint_state_values, psd_spot_values
from ._stage import STAGE_NODE_PARAMS, STAGE_PORTS, StageNode
from .base import Port, QOS_RELIABLE, QOS_SENSOR


class FineControllerNode(StageNode):
    node_name = "fine_controller"
    stage = "fine"
    sensors = ("psd", "encoder")
    subscribes = (Port("psd", PSD_SPOT, QOS_SENSOR), Port("encoder", JOINT_STATE, QOS_SENSOR)) + STAGE_PORTS
    publishes = (Port("fine/cmd", STAGE_COMMAND, QOS_RELIABLE),)
    parameters = PARAMS + STAGE_NODE_PARAMS

    def make_controller(self, params: Mapping[str, Any]) -> FineController:
        return FineController(self.rig, params)

    def extract(self, topic: str, msg: Any) -> tuple[int, Any]:
        if topic == "psd":
            v = psd_spot_values(msg)
            return v.stamp_ns, (v.x, v.in_range)
        v = joint_state_values(msg)
        return v.stamp_ns, v.angle

    def compute(self, t: float, values: Mapping[str, Any], missing: tuple = ()) -> tuple[float, str]:
        x, ok = values["psd"]
        # a PSD reading lost in transport is no measurement (not the held one), as in the supervisor
        u = self.ctrl.step(t, x if ok else math.nan, ok, values["encoder"], psd_lost="psd" in missing)
        return u, str(self.ctrl.mode)

    def dispatch(self, rq: Any) -> None:
        if rq.action == "start":
            self.ctrl.target_x = rq.target_x
            self.ctrl.start(rq.stamp_ns * 1e-9, rq.u_applied, rq.hub_angle)
        else:
            self.ctrl.stop()


def main(args=None) -> int:
    from ..runtime.rclpy_binding import run_component

    return run_component(FineControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
