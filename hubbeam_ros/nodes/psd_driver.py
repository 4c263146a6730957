"""Node ``psd_driver``: the PSD's spot readings on ``psd`` (hubbeam_msgs/PsdSpot).

20 mm diameter range (outside it: ``in_range`` false, x and y NaN), 12-bit A/D
over +/-10 mm per axis, noise about 1 LSB RMS (datasheet).
Source and seam: :mod:`hubbeam_ros.nodes._sensor_driver`.
"""

from __future__ import annotations

import math
import sys
from typing import Any, Mapping

from ..rig.sensors import Psd
from .messages import PSD_SPOT, psd_spot
from ._sensor_driver import SensorDriver
from .base import Port, Publish, QOS_SENSOR


class PsdDriver(SensorDriver):
    node_name = "psd_driver"
    sensor = "psd"
    publishes = (Port("psd", PSD_SPOT, QOS_SENSOR),)

    def setup_chain(self, rng) -> None:
        self.psd = Psd.from_rig(self.rig, rng)

    def reading(self, stamp_ns: int, truth: Any) -> Publish:
        x, y, ok = self.psd.read(truth.spot_x, truth.spot_y)
        return [("psd", psd_spot(stamp_ns, x, y, ok))]

    def passthrough(self, stamp_ns: int, values: Any) -> Publish:
        ok = bool(values.psd_in_range)
        x, y = (float(values.psd_x), float(values.psd_y)) if ok else (math.nan, math.nan)
        return [("psd", psd_spot(stamp_ns, x, y, ok))]


def main(args=None) -> int:
    from ..runtime.rclpy_binding import run_component

    return run_component(PsdDriver, args)


if __name__ == "__main__":
    sys.exit(main())
