"""The embedded runtime: ordering, determinism, wiring errors, recording; the sensor/plant nodes."""

import math

import numpy as np
import pytest

from hubbeam_ros.nodes.amplifier_driver import AmplifierDriver
from hubbeam_ros.nodes.base import NodeComponent, Port
from hubbeam_ros.nodes.encoder_driver import EncoderDriver
from hubbeam_ros.nodes.plant_sim import PlantSim
from hubbeam_ros.nodes.psd_driver import PsdDriver
from hubbeam_ros.nodes.strain_driver import StrainDriver
from hubbeam_ros.parameters import ParameterError
from hubbeam_ros.plugins import PluginError
from hubbeam_ros.runtime.embedded import EmbeddedRuntime, GraphError
from hubbeam_ros.nodes.messages import MOTOR_COMMAND, motor_command

MS = 1_000_000


def sensors_graph(recorder=None, **plant):
    rt = EmbeddedRuntime(recorder=recorder)
    rt.add(PlantSim(plant))
    for cls in (EncoderDriver, StrainDriver, PsdDriver):
        rt.add(cls({"seed": 4}))
    rt.add(AmplifierDriver())  # motor/cmd -> the plant, as in the graph
    return rt


class Pulser(NodeComponent):
    """A test-only command source: one pulse, then nothing (the supervisor's role in the real graph,
    and its name: the amplifier applies only the supervisor's motor/cmd)."""

    node_name = "supervisor"
    publishes = (Port("motor/cmd", MOTOR_COMMAND),)

    @property
    def period(self):
        return 1e-3

    def on_timer(self, now):
        return [("motor/cmd", motor_command(now, 2.0 if now <= 100 * MS else 0.0))]


def collect(rt, topic, field):
    out = []
    rt.tap(topic, lambda m, t: out.append((t, getattr(m, field) if field != "position" else m.position[0])))
    return out


def test_readings_follow_the_plant_one_sample_after_the_command():
    rt = sensors_graph(initial_angle=0.0, plant="hubbeam_ros.rig.standin:make_standin", seed=1)
    rt.add(Pulser())
    enc = collect(rt, "encoder", "position")
    truth = collect(rt, "plant/truth", "hub_angle")
    rt.run_until(1500 * MS)
    # the first tick is at one period; every topic is sampled at the same instants
    assert [t for t, _ in enc][:3] == [1 * MS, 2 * MS, 3 * MS]
    assert len(enc) == len(truth) == 1500
    # a 2 V pulse for 0.1 s turns the hub: the encoder counts it, within one count of the truth
    res = 2 * math.pi / 86400
    assert truth[-1][1] > 10 * res
    assert all(abs(e - th) <= res / 2 + 1e-12 for (_, e), (_, th) in zip(enc, truth))


def test_runs_are_deterministic_for_a_seed():
    def run():
        rt = sensors_graph(initial_angle=2e-4, seed=3)
        rt.add(Pulser())
        psd = collect(rt, "psd", "x")
        rt.run_until(300 * MS)
        return psd

    a, b = run(), run()
    assert a == b
    assert any(not math.isnan(x) for _, x in a)


def test_undeclared_publication_and_type_clash_are_graph_errors():
    class Rogue(NodeComponent):
        node_name = "rogue"

        @property
        def period(self):
            return 1e-3

        def on_timer(self, now):
            return [("motor/cmd", motor_command(now, 1.0))]

    rt = EmbeddedRuntime()
    rt.add(Rogue())
    with pytest.raises(GraphError, match="did not declare"):
        rt.run_until(1 * MS)

    class Clash(NodeComponent):
        node_name = "clash"
        publishes = (Port("encoder", MOTOR_COMMAND),)

    rt = sensors_graph()
    with pytest.raises(GraphError, match="encoder"):
        rt.add(Clash())


def test_namespace_and_remap_resolve_topics():
    rt = EmbeddedRuntime(namespace="bench2/hubbeam", remap={"/bench2/hubbeam/psd": "/bench2/psd_raw"})
    rt.add(PlantSim())
    rt.add(PsdDriver())
    assert "/bench2/hubbeam/plant/truth" in rt.topics
    assert "/bench2/psd_raw" in rt.topics


def test_recorded_bag_has_every_topic_at_sample_times(tmp_path):
    from hubbeam_ros.runtime.bag import BagWriter, read_bag

    with BagWriter(tmp_path / "bag") as rec:
        rt = sensors_graph(recorder=rec, initial_angle=1e-4)
        rt.add(Pulser())
        rt.run_until(200 * MS)
    data = read_bag(tmp_path / "bag")
    for topic in ("encoder", "strain", "psd", "motor/cmd", "plant/truth"):
        tp = data[topic]
        assert len(tp) == 200, topic
        # record time equals the header stamp (the contract)
        assert np.array_equal(tp.stamp_ns, tp.record_ns), topic
    psd = data["psd"]
    # 1e-4 rad is ~1 mm of spot: in range at first; the pulse then carries the spot out of range,
    # where the reading is NaN exactly when in_range is false
    assert psd["in_range"][0] and not psd["in_range"][-1]
    assert np.array_equal(np.isfinite(psd["x"]), psd["in_range"].astype(bool))


def test_bad_parameters_and_plugins_are_refused_with_reasons():
    with pytest.raises(ParameterError, match="initial_angle"):
        PlantSim({"initial_angle": "far"})
    with pytest.raises(ParameterError, match="no parameter"):
        PlantSim({"inital_angle": 0.1})
    with pytest.raises(PluginError, match="MODULE:FACTORY"):
        PlantSim({"plant": "not-a-spec"})
    with pytest.raises(PluginError, match="cannot import"):
        PlantSim({"plant": "no_such_module_xyz:make"})
    rt = EmbeddedRuntime()
    rt.add(PlantSim())
    with pytest.raises(ParameterError, match="read-only"):
        rt.set_parameters("plant_sim", {"seed": 3})


class _TestDaq:
    """A test DAQ source (test-only; the package ships only the simulated one)."""

    def __init__(self, rig, options):
        self.k = 0
        self.options = options

    def read(self, now_ns):
        self.k += 1
        return {"hub_angle": 1e-3 * self.k, "strain_a": 1e-6, "strain_b": -1e-6, "x": 1e-3, "y": 0.0, "in_range": True,
                "counter": 10 + self.k, "stamp_ns": 5_000 + self.k * MS}


def make_test_daq(rig, options):
    return _TestDaq(rig, options)


def test_daq_seam_is_read_once_per_sample_and_every_driver_publishes_its_stamp():
    from hubbeam_ros.nodes.daq import DaqNode
    from hubbeam_ros.nodes._hardware import close_all, open_hardware

    close_all()
    spec = f"{__name__}:make_test_daq,gain=2"
    rt = EmbeddedRuntime()
    rt.add(DaqNode({"source": spec}))
    rt.add(EncoderDriver({"source": "daq"}))
    rt.add(PsdDriver({"source": "daq"}))
    enc = collect(rt, "encoder", "position")
    psd = collect(rt, "psd", "x")
    stamps = []
    rt.tap("encoder", lambda m, now: stamps.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)))
    rt.run_until(3 * MS)
    hw = open_hardware(spec, {}, "source")
    assert hw.k == 3 and hw.options == {"gain": 2}  # read once per sample, options parsed, one object per process
    assert [v for _, v in enc] == [1e-3, 2e-3, 3e-3]  # no quantisation or noise added to hardware readings
    assert [v for _, v in psd] == [1e-3] * 3
    assert stamps == [5_000 + k * MS for k in (1, 2, 3)]  # the DAQ's own clock, not the node's
    close_all()
