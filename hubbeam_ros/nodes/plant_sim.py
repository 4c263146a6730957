"""Node ``plant_sim``: the plant stand-in, driven by ``motor/cmd``, publishing ``plant/truth``.

At each sample tick it applies the latest command received (zero-order hold
over the period just ended), then publishes the plant's noise-free physical
values stamped with the tick's time; the drivers turn them into readings.
The plant is built by ``FACTORY(rig: dict, seed: int)`` named by the
``plant`` parameter (``MODULE:FACTORY``, the contract's plug-in; default the
built-in stand-in :func:`hubbeam_ros.rig.standin.make_standin`).
"""

from __future__ import annotations

import math
import sys
from typing import Any, Mapping

from ..parameters import ParamSpec
from ..plugins import PluginError, load_factory
from .messages import MOTOR_COMMAND, PLANT_TRUTH, motor_command_values, plant_truth_from_outputs
from .base import NodeComponent, Port, Publish, QOS_RELIABLE, QOS_SENSOR, rig_for

PARAMS = (
    ParamSpec("plant", "str", "plant factory MODULE:FACTORY, called as FACTORY(rig: dict, seed: int)", read_only=True),
    ParamSpec("seed", "int", "seed passed to the plant factory", low=0, read_only=True),
    ParamSpec("initial_angle", "float", "hub angle at start, beams straight, at rest", low=-3.2, high=3.2, read_only=True, unit="rad"),
    ParamSpec("rig_file", "str", "rig YAML; empty for the package's config/rig.yaml", read_only=True),
)

_REQUIRED = ("reset", "advance", "outputs")


class PlantSim(NodeComponent):
    node_name = "plant_sim"
    subscribes = (Port("motor/cmd", MOTOR_COMMAND, QOS_RELIABLE),)
    publishes = (Port("plant/truth", PLANT_TRUTH, QOS_SENSOR),)
    parameters = PARAMS

    def __init__(self, overrides: Mapping[str, Any] | None = None) -> None:
        super().__init__(overrides)
        self.rig = rig_for(self.params)
        factory = load_factory(self.params["plant"], "plant")
        self.plant = factory(self.rig.to_dict(), int(self.params["seed"]))
        missing = [m for m in _REQUIRED if not callable(getattr(self.plant, m, None))]
        if missing:
            raise PluginError(f"plant {self.params['plant']} returned an object without {', '.join(missing)}() (see the plant plug-in contract)")
        self.plant.reset(float(self.params["initial_angle"]))
        self.voltage = 0.0
        self.last_ns: int | None = None

    @property
    def period(self) -> float:
        return self.rig.dt

    def on_message(self, topic: str, msg: Any, now: int) -> Publish:
        v = motor_command_values(msg).voltage
        self.voltage = v if math.isfinite(v) else 0.0
        return []

    def on_timer(self, now: int) -> Publish:
        if self.last_ns is not None:
            self.plant.advance(self.voltage, (now - self.last_ns) * 1e-9)
        self.last_ns = now
        o = dict(self.plant.outputs())
        if hasattr(self.plant, "hub_rate"):
            o["hub_rate"] = self.plant.hub_rate
        if hasattr(self.plant, "is_stuck"):
            o["hub_stuck"] = self.plant.is_stuck()
        msg = plant_truth_from_outputs(now, o)
        return [("plant/truth", msg)]


def main(args=None) -> int:
    from ..runtime.rclpy_binding import run_component

    return run_component(PlantSim, args)


if __name__ == "__main__":
    sys.exit(main())
