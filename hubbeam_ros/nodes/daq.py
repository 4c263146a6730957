"""Node ``daq``: the one acquisition per sample, read from the rig's DAQ (the bench).

Each sample period it reads the DAQ named by ``source`` once
(:mod:`hubbeam_ros.nodes._hardware`: ``read(now_ns)``) and publishes the
digitised readings of that sample on ``daq/sample`` (``hubbeam_msgs/DaqSample``),
stamped with the DAQ's own acquisition time and counter where it gives them
(else the node clock and its own count); the three drivers (source ``daq``)
publish ``encoder``, ``strain`` and ``psd`` from it, so every reading of one
sample carries the same stamp. A DAQ that also returns ``truth`` (a simulated
one, :mod:`hubbeam_ros.rig.sim_daq`) has it published on ``plant/truth``, for
scoring only. A reading the timer comes too late for is a *missed sample*
(the counter jumps): counted and reported on ``/diagnostics``.
"""

from __future__ import annotations

import math
import sys
from typing import Any, Mapping

from ..parameters import ParamSpec
from . import messages as M
from ._hardware import open_hardware
from .base import NodeComponent, Port, Publish, QOS_RELIABLE, QOS_SENSOR, rig_for

PARAMS = (
    ParamSpec("source", "str", "the DAQ: MODULE:FACTORY[,key=value...], FACTORY(rig: dict, options: dict) "
              "(simulated: hubbeam_ros.rig.sim_daq:make_sim_daq)", read_only=True),
    ParamSpec("diagnostics_period", "float", "period of the DAQ's /diagnostics", 0.01, 60.0, unit="s"),
    ParamSpec("rig_file", "str", "rig YAML; empty for the package's config/rig.yaml", read_only=True),
)


class DaqNode(NodeComponent):
    node_name = "daq"
    publishes = (
        Port("daq/sample", M.DAQ_SAMPLE, QOS_SENSOR),
        Port("plant/truth", M.PLANT_TRUTH, QOS_SENSOR),
        Port("/diagnostics", M.DIAGNOSTIC_ARRAY, QOS_RELIABLE),
    )
    parameters = PARAMS

    def __init__(self, overrides: Mapping[str, Any] | None = None) -> None:
        super().__init__(overrides)
        self.rig = rig_for(self.params)
        self.hw = open_hardware(self.params["source"], self.rig.to_dict(), "source")
        self.count = 0
        self.last_counter: int | None = None
        self.missed = 0
        self.repeats = 0
        self.last_diag: int | None = None

    @property
    def period(self) -> float:
        return self.rig.dt

    def on_timer(self, now: int) -> Publish:
        s = self.hw.read(now)
        counter = int(s.get("counter", self.count))
        self.count += 1
        if self.last_counter is not None:
            if counter == self.last_counter:
                self.repeats += 1  # the timer came twice within one DAQ period
                return self._diag(now)
            self.missed += max(0, counter - self.last_counter - 1)
        self.last_counter = counter
        stamp = int(s.get("stamp_ns", now))
        ok = bool(s["in_range"])
        x, y = (float(s["x"]), float(s["y"])) if ok else (math.nan, math.nan)
        out: Publish = [("daq/sample", M.daq_sample(stamp, counter, s["hub_angle"], s["strain_a"], s["strain_b"],
                                                     x, y, ok))]
        if "truth" in s:
            out.append(("plant/truth", M.plant_truth_from_outputs(stamp, s["truth"])))
        return out + self._diag(now)

    def _diag(self, now: int) -> Publish:
        if self.last_diag is not None and now - self.last_diag < self.params["diagnostics_period"] * 1e9 - 1:
            return []
        self.last_diag = now
        level = "warn" if self.missed else "ok"
        vals = {"samples": self.count, "missed_samples": self.missed, "repeated_reads": self.repeats,
                "source": self.params["source"]}
        for key in ("missed", "stalls", "writes"):
            if hasattr(self.hw, key):
                vals[f"hardware_{key}"] = getattr(self.hw, key)
        msg = f"{self.missed} samples missed" if self.missed else "acquiring"
        return [("/diagnostics", M.diagnostic_array(now, [("hubbeam: daq", level, msg, vals, "hubbeam")]))]


def main(args=None) -> int:
    from ..runtime.rclpy_binding import run_component

    return run_component(DaqNode, args)


if __name__ == "__main__":
    sys.exit(main())
