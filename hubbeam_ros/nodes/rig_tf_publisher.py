"""Node ``rig_tf_publisher``: TF frames of the beams' bending, for RViz.

The URDF (``hubbeam_ros.rig.urdf``, published by robot_state_publisher) holds
the rigid rig and the hub joint (from the encoder's JointState). This node
adds ``beam_a -> beam_a_tip``, ``beam_b -> beam_b_tip`` and
``beam_a -> laser_beam`` (the diode's bent position and direction),
estimated quasi-statically from the root strain gauges
(:meth:`hubbeam_ros.rig.model.HubBeamModel.deflection_from_strain`), with the
deflection magnified by ``magnification`` so that microns show.
"""

from __future__ import annotations

import sys
from typing import Any, Mapping

from ..parameters import ParamSpec
from ..rig import HubBeamModel
from .messages import STRAIN_GAUGES, TF_MESSAGE, strain_gauges_values, tf_message
from .base import NodeComponent, Port, Publish, QOS_RELIABLE, QOS_SENSOR, rig_for

PARAMS = (
    ParamSpec("publish_period", "float", "period of the TF broadcast", low=0.005, high=1.0, unit="s"),
    ParamSpec("magnification", "float", "scale applied to the beam deflection in the frames (display only)", low=1.0, high=1e6),
    ParamSpec("rig_file", "str", "rig YAML; empty for the package's config/rig.yaml", read_only=True),
)


class RigTfPublisher(NodeComponent):
    node_name = "rig_tf_publisher"
    subscribes = (Port("strain", STRAIN_GAUGES, QOS_SENSOR),)
    publishes = (Port("/tf", TF_MESSAGE, QOS_RELIABLE),)
    parameters = PARAMS
    period_param = "publish_period"

    def __init__(self, overrides: Mapping[str, Any] | None = None) -> None:
        super().__init__(overrides)
        self.rig = rig_for(self.params)
        model = HubBeamModel(self.rig, 2)
        # deflection and slope per unit root strain at the tip and at the diode (linear in strain)
        self.per_strain = {x: model.deflection_from_strain(1.0, x) for x in (self.rig.L, self.rig.x_d)}
        self.strain = (0.0, 0.0)

    def on_message(self, topic: str, msg: Any, now: int) -> Publish:
        v = strain_gauges_values(msg)
        self.strain = (v.strain_a, v.strain_b)
        return []

    def on_timer(self, now: int) -> Publish:
        r, mag = self.rig, self.params["magnification"]
        frames = []
        for side, s in (("a", self.strain[0]), ("b", self.strain[1])):
            w, dw = (c * s for c in self.per_strain[r.L])
            # beam B points along -x of its clamp frame in the URDF; its deflection is in the same
            # rotational sense (datasheet), i.e. along -y there
            sign = 1.0 if side == "a" else -1.0
            frames.append((f"beam_{side}", f"beam_{side}_tip", sign * r.L, sign * mag * w, mag * dw))
        wd, dwd = (c * self.strain[0] for c in self.per_strain[r.x_d])
        frames.append(("beam_a", "laser_beam", r.x_d, mag * wd, mag * dwd))
        return [("/tf", tf_message(now, frames))]


def main(args=None) -> int:
    from ..runtime.rclpy_binding import run_component

    return run_component(RigTfPublisher, args)


if __name__ == "__main__":
    sys.exit(main())
