"""Every node as its own process on real ROS 2 Jazzy: parameters parsed by rcl, DDS endpoints.

Each node of :data:`hubbeam_ros.nodes.graph.GRAPH` is started from the
workspace (``make ros-ws``) as its own process, the way ``ros2 run`` starts
it: ``<prefix>/lib/hubbeam_ros/<node> --ros-args -r __ns:=/<ns> --params-file
<prefix>/share/hubbeam_ros/config/<node>.yaml``, one process per node shared
by that node's tests. rcl parses the parameter file; the test's own rclpy node
(test/ros_harness.py's Probe) checks over DDS what ``ros2 param`` / ``ros2
topic info -v`` would show: the node under the namespace, every declared
parameter with the file's value and type and its descriptor, refusals of bad
values with rclpy's reason, and the node's topic endpoints with their types
and QoS. The graph as a whole (ros2 run, services, /clock, ros2 launch):
test_ros_graph_real.py.
"""

from __future__ import annotations

import math
import os
import time

import pytest
import yaml

import ros_harness as rh

_reason = rh.skip_reason()
if _reason:
    pytest.skip(_reason, allow_module_level=True)

import rclpy.qos  # noqa: E402
from rcl_interfaces.srv import GetParameters  # noqa: E402
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy  # noqa: E402

from hubbeam_ros.nodes.base import QOS_LATCHED, QOS_RELIABLE, QOS_SENSOR  # noqa: E402
from hubbeam_ros.nodes.graph import GRAPH, component_class  # noqa: E402

NS = 1_000_000_000
NAMESPACE = f"/hb_real_{os.getpid()}"  # not /hubbeam: the remap must reach every name
NODE_NAMES = [n.name for n in GRAPH]
START_TIMEOUT = 90.0  # s: a controller designs its LQG at start; 2 shared cores

#: ParamSpec.type -> rcl_interfaces/msg/ParameterType
PARAM_TYPE = {"bool": 1, "int": 2, "float": 3, "str": 4, "float_array": 8}
#: QoS name -> (reliability, durability) as DDS discovery reports the endpoint
QOS = {
    QOS_SENSOR: (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE),
    QOS_RELIABLE: (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE),
    QOS_LATCHED: (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL),
}
#: Frozen names and types (shared/contract/INTERFACES.md), relative to the namespace.
CONTRACT_TOPICS = {
    "encoder": "sensor_msgs/msg/JointState",
    "strain": "hubbeam_msgs/msg/StrainGauges",
    "psd": "hubbeam_msgs/msg/PsdSpot",
    "motor/cmd": "hubbeam_msgs/msg/MotorCommand",
}


def _resolve(name: str, ns: str = NAMESPACE) -> str:
    return name if name.startswith("/") else f"{ns}/{name}"


def _yaml_params(node: str) -> dict:
    """The installed parameter file's values for ``node``, read with PyYAML (not the package's loader)."""
    doc = yaml.safe_load(rh.installed_config(node).read_text(encoding="utf-8"))
    out: dict = {}
    for key, body in doc.items():  # '/**/<node>' or '/**'
        if key in ("/**", f"/**/{node}", node, f"/{node}"):
            out.update(body["ros__parameters"])
    return out


# -- one process per node, shared by the tests of that node ---------------------------------


@pytest.fixture(scope="module")
def probe():
    with rh.Probe("graph_probe") as p:
        yield p


@pytest.fixture(scope="module", params=NODE_NAMES)
def running(request, probe):
    """(name, process) of one node started from its installed executable with its installed YAML."""
    name = request.param
    procs = rh.Processes()
    probe.processes = procs
    proc = procs.node(name, NAMESPACE)
    try:
        t0 = time.monotonic()
        probe.wait_for_nodes([f"{NAMESPACE}/{name}"], START_TIMEOUT)
        # parameters are declared before the node spins: its services answer once it is up
        probe.wait_for_service(GetParameters, f"{NAMESPACE}/{name}/get_parameters", START_TIMEOUT)
        print(f"\n{name}: up after {time.monotonic() - t0:.1f} s")
        yield name, proc
    finally:
        procs.stop_all()
        probe.processes = None


def test_node_comes_up_under_the_namespace_and_declares_its_parameters(running, probe):
    name, proc = running
    fqn = f"{NAMESPACE}/{name}"
    specs = component_class(next(n for n in GRAPH if n.name == name)).parameters
    assert proc.alive(), proc.tail()
    declared = set(probe.list_parameters(fqn))
    missing = {s.name for s in specs} - declared
    assert not missing, f"{fqn} did not declare {sorted(missing)}"
    assert "use_sim_time" in declared
    values = probe.get_parameters(fqn, [s.name for s in specs])
    types = probe.get_parameter_types(fqn, [s.name for s in specs])
    from_file = _yaml_params(name)
    for spec in specs:
        assert types[spec.name] == PARAM_TYPE[spec.type], (spec.name, types[spec.name])
        if spec.name in from_file:  # rcl parsed the file: the node holds the file's value
            want = from_file[spec.name]
            got = values[spec.name]
            if spec.type == "float_array":
                assert list(got) == [float(v) for v in want], spec.name
            elif spec.type == "float":
                assert got == float(want), (spec.name, got, want)
            else:
                assert got == want and type(got) is type(want), (spec.name, got, want)
    unset = [s.name for s in specs if s.name not in from_file]
    print(f"\n{fqn}: {len(specs)} parameters, {len(from_file)} from {rh.installed_config(name).name}"
          + (f"; defaults for {unset}" if unset else ""))


def test_descriptors_state_ranges_and_read_only(running, probe):
    name, _ = running
    fqn = f"{NAMESPACE}/{name}"
    specs = component_class(next(n for n in GRAPH if n.name == name)).parameters
    descs = probe.describe_parameters(fqn, [s.name for s in specs])
    for spec in specs:
        d = descs[spec.name]
        assert d.name == spec.name and d.type == PARAM_TYPE[spec.type], spec.name
        assert d.description.startswith(spec.description), (spec.name, d.description)
        assert d.read_only is spec.read_only, spec.name
        if spec.type == "float" and spec.low is not None and spec.high is not None:
            (r,) = d.floating_point_range
            assert (r.from_value, r.to_value) == (spec.low, spec.high), spec.name
        if spec.type == "int" and spec.low is not None and spec.high is not None:
            (r,) = d.integer_range
            assert (r.from_value, r.to_value) == (math.ceil(spec.low), math.floor(spec.high)), spec.name


def test_bad_parameter_values_are_refused_with_the_reason(running, probe):
    """Out of range, read-only and wrong type are refused across processes; the value stays."""
    name, _ = running
    fqn = f"{NAMESPACE}/{name}"
    specs = component_class(next(n for n in GRAPH if n.name == name)).parameters
    tries = {}
    ranged = [s for s in specs if not s.read_only and s.type in ("int", "float")
              and s.low is not None and s.high is not None]
    if ranged:
        s = ranged[0]
        tries["out of range"] = (s, int(s.high) + 1 if s.type == "int" else s.high + max(abs(s.high), 1.0))
    ro = [s for s in specs if s.read_only]
    if ro:
        s = ro[0]
        tries["read-only"] = (s, {"str": "changed", "int": 1, "float": 0.5, "bool": True}.get(s.type, "x"))
    floats = [s for s in specs if not s.read_only and s.type == "float"]
    if floats:
        tries["Wrong parameter type"] = (floats[0], 1)  # an int for a double: rcl typing is strict
    assert tries, f"{name} has no parameter to refuse a value for"
    before = probe.get_parameters(fqn, [s.name for s, _ in tries.values()])
    for fragment, (spec, value) in tries.items():
        (result,) = probe.set_parameters(fqn, {spec.name: value}).values()
        assert not result.successful, (fragment, spec.name, value)
        assert fragment in result.reason, (fragment, result.reason)
        print(f"\n{fqn} {spec.name} := {value!r}: refused: {result.reason}")
    after = probe.get_parameters(fqn, [s.name for s, _ in tries.values()])
    assert after == before


def test_topic_endpoints_carry_the_ports_types_and_qos(running, probe):
    """The node's DDS endpoints are its component's ports: resolved names, types and QoS."""
    name, _ = running
    fqn = f"{NAMESPACE}/{name}"
    # the ports of a component made from the same parameter file (some depend on parameters)
    component = component_class(next(n for n in GRAPH if n.name == name))()
    for kind, ports in (("pub", component.publishes), ("sub", component.subscribes)):
        for port in ports:
            topic = _resolve(port.topic)
            probe.spin_until(lambda: probe.endpoints(topic, fqn)[kind], 20.0, f"{kind} of {fqn} on {topic}")
            (ep,) = probe.endpoints(topic, fqn)[kind]
            assert ep.topic_type == port.msgtype, (topic, ep.topic_type)
            want = QOS[port.qos]
            assert (ep.qos_profile.reliability, ep.qos_profile.durability) == want, (kind, topic)
            rel = port.topic.lstrip("/")
            if not port.topic.startswith("/") and rel in CONTRACT_TOPICS:
                assert ep.topic_type == CONTRACT_TOPICS[rel], topic
    declared = {(k, _resolve(p.topic)) for k, ps in (("pub", component.publishes), ("sub", component.subscribes))
                for p in ps}
    extra = []
    for topic, _ in probe.node.get_topic_names_and_types():
        if topic.startswith(("/rosout", "/parameter_events")):
            continue
        for kind, eps in probe.endpoints(topic, fqn).items():
            if eps and (kind, topic) not in declared:
                extra.append((kind, topic))
    assert not extra, f"{fqn} has endpoints its component does not declare: {extra}"
