"""Node ``strain_driver``: the root strain gauges' readings on ``strain`` (hubbeam_msgs/StrainGauges).

Full scale +/-200 microstrain, 12-bit A/D, noise about 0.5 LSB RMS (datasheet).
Source and seam: :mod:`hubbeam_ros.nodes._sensor_driver`.
"""

from __future__ import annotations

import sys
from typing import Any, Mapping

from ..rig.sensors import StrainGauges
from .messages import STRAIN_GAUGES, strain_gauges
from ._sensor_driver import SensorDriver
from .base import Port, Publish, QOS_SENSOR


class StrainDriver(SensorDriver):
    node_name = "strain_driver"
    sensor = "strain"
    publishes = (Port("strain", STRAIN_GAUGES, QOS_SENSOR),)

    def setup_chain(self, rng) -> None:
        self.gauges = StrainGauges.from_rig(self.rig, rng)

    def reading(self, stamp_ns: int, truth: Any) -> Publish:
        a, b = self.gauges.read((truth.strain_a, truth.strain_b)).tolist()
        return [("strain", strain_gauges(stamp_ns, a, b))]

    def passthrough(self, stamp_ns: int, values: Mapping[str, Any]) -> Publish:
        return [("strain", strain_gauges(stamp_ns, float(values.strain_a), float(values.strain_b)))]


def main(args=None) -> int:
    from ..runtime.rclpy_binding import run_component

    return run_component(StrainDriver, args)


if __name__ == "__main__":
    sys.exit(main())
