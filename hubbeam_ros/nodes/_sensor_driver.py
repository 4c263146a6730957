"""What the three sensor drivers share: where readings come from, and the seeded chain.

A driver publishes one sensor's readings, one message per sample, stamped
with the sample's acquisition time: every reading of one sample carries the
same stamp, whichever process publishes it. Its ``source`` parameter says
where the sample comes from:

* ``truth`` (simulation): the plant stand-in's noise-free values on
  ``plant/truth``; the driver applies the datasheet's sensor chain
  (:mod:`hubbeam_ros.rig.sensors`: counts, noise, A/D, range), seeded;
* ``daq`` (the bench): the ``daq`` node's acquisitions on ``daq/sample``,
  already digitised by the hardware; the driver publishes its sensor's part.
  The DAQ is read once per sample, by the ``daq`` node (see
  :mod:`hubbeam_ros.nodes._hardware` for the hardware seam).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..parameters import ParamSpec, ParameterError
from ..rig.sensors import sensor_rng
from .base import NodeComponent, Port, Publish, QOS_SENSOR, rig_for
from .messages import DAQ_SAMPLE, PLANT_TRUTH, daq_sample_values, plant_truth_values

__all__ = ["SensorDriver", "DRIVER_PARAMS"]

SOURCES = ("truth", "daq")

DRIVER_PARAMS = (
    ParamSpec("source", "str", "where samples come from: 'truth' (simulation: plant/truth through the datasheet "
              "sensor chain) or 'daq' (the bench: the daq node's acquisitions on daq/sample)", read_only=True),
    ParamSpec("seed", "int", "seed of the simulated sensor noise", low=0, read_only=True),
    ParamSpec("rig_file", "str", "rig YAML; empty for the package's config/rig.yaml", read_only=True),
)


class SensorDriver(NodeComponent):
    """Base of the encoder, strain and PSD drivers (see the module docstring)."""

    sensor = ""  # 'encoder', 'strain' or 'psd': names the noise stream (rig.sensors.SENSOR_SEED_TAGS)
    subscribes = (Port("plant/truth", PLANT_TRUTH, QOS_SENSOR), Port("daq/sample", DAQ_SAMPLE, QOS_SENSOR))
    parameters = DRIVER_PARAMS

    def __init__(self, overrides: Mapping[str, Any] | None = None) -> None:
        super().__init__(overrides)
        self.rig = rig_for(self.params)
        src = self.params["source"]
        if src not in SOURCES:
            raise ParameterError(
                f"{self.node_name}: source {src!r} is not one of {', '.join(SOURCES)} (a DAQ is named on the "
                "daq node's 'source' parameter; the drivers take its samples with source 'daq')")
        self.setup_chain(sensor_rng(int(self.params["seed"]), self.sensor))
        # subscribe only to the one source (fewer 1 kHz callbacks under rclpy)
        topic = "plant/truth" if src == "truth" else "daq/sample"
        self._last_stamp: int | None = None
        self._last_out: Publish = []
        self.subscribes = tuple(p for p in type(self).subscribes if p.topic == topic)

    def setup_chain(self, rng: np.random.Generator) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def reading(self, stamp_ns: int, truth: Any) -> Publish:  # pragma: no cover - abstract
        raise NotImplementedError

    def passthrough(self, stamp_ns: int, values: Any) -> Publish:  # pragma: no cover - abstract
        raise NotImplementedError

    def on_message(self, topic: str, msg: Any, now: int) -> Publish:
        if topic == "plant/truth":
            truth = plant_truth_values(msg)
            if truth.stamp_ns == self._last_stamp:  # the same acquisition offered again: the same reading
                return self._last_out
            out = self.reading(truth.stamp_ns, truth)
            self._last_stamp, self._last_out = truth.stamp_ns, out
            return out
        v = daq_sample_values(msg)
        return self.passthrough(v.stamp_ns, v)
