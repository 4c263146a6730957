"""Node ``encoder_driver``: the hub encoder's readings on ``encoder`` (sensor_msgs/JointState).

``name: ['hub']``, ``position: [hub angle, rad]`` as counted by the encoder
(15 arcsec per count). Source and seam: :mod:`hubbeam_ros.nodes._sensor_driver`.
"""

from __future__ import annotations

import sys
from typing import Any, Mapping

from ..rig.sensors import Encoder
from .messages import JOINT_STATE, joint_state
from ._sensor_driver import SensorDriver
from .base import Port, Publish, QOS_SENSOR


class EncoderDriver(SensorDriver):
    node_name = "encoder_driver"
    sensor = "encoder"
    publishes = (Port("encoder", JOINT_STATE, QOS_SENSOR),)

    def setup_chain(self, rng) -> None:
        self.encoder = Encoder.from_rig(self.rig)

    def reading(self, stamp_ns: int, truth: Any) -> Publish:
        return [("encoder", joint_state(stamp_ns, self.encoder.read(truth.hub_angle)))]

    def passthrough(self, stamp_ns: int, values: Any) -> Publish:
        return [("encoder", joint_state(stamp_ns, float(values.hub_angle)))]


def main(args=None) -> int:
    from ..runtime.rclpy_binding import run_component

    return run_component(EncoderDriver, args)


if __name__ == "__main__":
    sys.exit(main())
