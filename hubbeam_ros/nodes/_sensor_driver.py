"""What the three sensor drivers share: where readings come from, and the seeded chain.

A driver publishes one sensor's readings at the sample rate. Its ``source``
parameter says where they come from:

* ``truth`` (simulation): the plant stand-in's noise-free values on
  ``plant/truth``; the driver applies the datasheet's sensor chain
  (:mod:`hubbeam_ros.rig.sensors`: counts, noise, A/D, range), seeded;
* ``MODULE:FACTORY`` (the bench): the seam where a DAQ plugs in.
  ``FACTORY(rig: dict, params: dict)`` returns an object with
  ``read() -> dict``, polled on the driver's own timer at the sample rate,
  that returns the *digitised* readings of the hardware (the real encoder
  counts times the resolution, the A/D values in SI units); the driver only
  publishes them. No DAQ is shipped: this package fakes no hardware.

  Keys of ``read()``: encoder ``hub_angle`` (rad); strain ``strain_a``,
  ``strain_b``; PSD ``x``, ``y`` (m) and ``in_range`` (bool).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..parameters import ParamSpec
from ..plugins import load_factory
from ..rig.sensors import sensor_rng
from .base import NodeComponent, Port, Publish, QOS_SENSOR, rig_for
from .messages import PLANT_TRUTH, plant_truth_values

__all__ = ["SensorDriver", "DRIVER_PARAMS"]

DRIVER_PARAMS = (
    ParamSpec("source", "str", "where readings come from: 'truth' (simulation: plant/truth through the "
              "datasheet sensor chain) or MODULE:FACTORY of a DAQ source (the bench)", read_only=True),
    ParamSpec("seed", "int", "seed of the simulated sensor noise", low=0, read_only=True),
    ParamSpec("rig_file", "str", "rig YAML; empty for the package's config/rig.yaml", read_only=True),
)


class SensorDriver(NodeComponent):
    """Base of the encoder, strain and PSD drivers (see the module docstring)."""

    sensor = ""  # 'encoder', 'strain' or 'psd': names the noise stream (rig.sensors.SENSOR_SEED_TAGS)
    subscribes = (Port("plant/truth", PLANT_TRUTH, QOS_SENSOR),)
    parameters = DRIVER_PARAMS

    def __init__(self, overrides: Mapping[str, Any] | None = None) -> None:
        super().__init__(overrides)
        self.rig = rig_for(self.params)
        rng = sensor_rng(int(self.params["seed"]), self.sensor)
        self.setup_chain(rng)
        self.daq = None
        if self.params["source"] != "truth":
            factory = load_factory(self.params["source"], "DAQ source")
            self.daq = factory(self.rig.to_dict(), dict(self.params))

    @property
    def period(self) -> float | None:
        return self.rig.dt if self.daq is not None else None

    def setup_chain(self, rng: np.random.Generator) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def reading(self, stamp_ns: int, truth: Any) -> Publish:  # pragma: no cover - abstract
        raise NotImplementedError

    def passthrough(self, stamp_ns: int, values: Mapping[str, Any]) -> Publish:  # pragma: no cover
        raise NotImplementedError

    def on_message(self, topic: str, msg: Any, now: int) -> Publish:
        if self.daq is not None:
            return []
        truth = plant_truth_values(msg)
        return self.reading(truth.stamp_ns, truth)

    def on_timer(self, now: int) -> Publish:
        return self.passthrough(now, self.daq.read()) if self.daq is not None else []
