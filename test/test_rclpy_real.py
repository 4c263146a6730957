"""The rclpy binding against real rclpy (ROS 2 Jazzy), in this process.

Skipped where rclpy does not import. On the bench (``source
/opt/ros/jazzy/setup.bash``) it checks, with the real middleware: message
conversion down to the CDR bytes rmw writes, parameter descriptors and
run-time checks as rclpy applies them, publish/subscribe/service between the
toy node and a probe node in one process, ``use_sim_time`` following
``/clock``, and :func:`run_component` start to clean stop.

The wiring tests run in their own context on this session's ROS domain
(``ROS_DOMAIN_ID``, which conftest.py picks free for each pytest session),
under a per-process namespace, so that they neither see nor disturb a graph
running on the bench. The nodes as separate processes: test_ros_*_real.py.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from conftest_rclpy import REAL_RCLPY_REASON

if os.environ.get("HUBBEAM_ROS_TESTS_REASON"):
    pytest.skip(os.environ["HUBBEAM_ROS_TESTS_REASON"], allow_module_level=True)
try:
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from rclpy.serialization import deserialize_message, serialize_message

    import builtin_interfaces.msg
    import rosgraph_msgs.msg
    import sensor_msgs.msg
    import std_msgs.msg
    import std_srvs.srv
except ImportError:
    pytest.skip(REAL_RCLPY_REASON, allow_module_level=True)

from conftest_rclpy import (  # noqa: E402, F401  (toy_config is a fixture)
    TOY_YAML,
    NS,
    TOY_DEFAULTS,
    TS,
    Toy,
    assert_msg_equal,
    message_samples,
    toy_config,
)
from hubbeam_ros.runtime import rclpy_binding as rb  # noqa: E402

std_msgs_Float64 = TS.types["std_msgs/msg/Float64"]  # the rosbags classes components return
std_msgs_String = TS.types["std_msgs/msg/String"]

pytestmark = pytest.mark.usefixtures("toy_config")
NAMESPACE = f"/hubbeam_test_{os.getpid()}"
DOMAIN_ID = int(os.environ["ROS_DOMAIN_ID"])  # this session's (conftest.py)


@pytest.mark.parametrize("msgtype", sorted(message_samples()))
def test_converted_messages_serialize_as_rosbags_does(msgtype):
    msg = message_samples()[msgtype]
    normal = TS.deserialize_cdr(TS.serialize_cdr(msg, msgtype), msgtype)  # as a bag read gives it
    conv = rb.MessageConverters(TS)[msgtype]
    # rosbags -> rclpy -> rmw's CDR -> rosbags
    assert_msg_equal(TS.deserialize_cdr(serialize_message(conv.to_ros(msg)), msgtype), normal)
    # rosbags' CDR -> rclpy -> rosbags
    # rclpy's deserialize_message takes bytes only (rosbags hands out a memoryview)
    ros = deserialize_message(bytes(TS.serialize_cdr(msg, msgtype)), conv.ros_type)
    assert_msg_equal(conv.from_ros(ros), normal)


@pytest.fixture
def context():
    ctx = Context()
    rclpy.init(args=[], context=ctx, domain_id=DOMAIN_ID)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture
def toy(context, toy_config):
    """(node, component, binding) of the toy in ``context``, gain overridden to 2.5."""
    node = Node("toy", context=context, namespace=NAMESPACE,
                parameter_overrides=[Parameter("gain", value=2.5)])
    values = rb.declare_parameters(node, Toy.parameters, TOY_DEFAULTS)
    component = Toy(values)
    binding = rb.ComponentBinding(node, component, rb.MessageConverters(TS))
    yield node, component, binding
    node.destroy_node()


def test_descriptors_and_runtime_parameter_checks(toy):
    node, c, _ = toy
    assert c.params["gain"] == 2.5  # the override, not the file's 1.5
    gain = node.describe_parameter("gain")
    assert gain.description == "echo gain [V/rad]"
    assert (gain.floating_point_range[0].from_value, gain.floating_point_range[0].to_value) == (0.0, 10.0)
    assert node.describe_parameter("count").integer_range[0].to_value == 100
    assert node.describe_parameter("frame").read_only

    def set_(name, value):
        return node.set_parameters([Parameter(name, value=value)])[0]

    r = set_("gain", 20.0)
    assert not r.successful and "out of range" in r.reason
    r = set_("frame", "x")
    assert not r.successful and "read-only" in r.reason
    r = set_("gain", 2)
    assert not r.successful and "Wrong parameter type" in r.reason
    assert set_("count", 60).successful
    r = set_("gain", 7.0)
    assert not r.successful and r.reason == "gain above 5 needs count <= 50"
    assert set_("gain", 3.0).successful and c.params["gain"] == 3.0
    assert set_("use_sim_time", False).successful  # not the component's: passes through
    assert c.changed == [{"count": 60}, {"gain": 3.0}]


def _spin_until(executor, condition, timeout=10.0, each=None):
    end = time.monotonic() + timeout
    while not condition() and time.monotonic() < end:
        if each is not None:
            each()
        executor.spin_once(timeout_sec=0.02)
    return condition()


def test_topics_and_service_over_the_middleware(context, toy):
    node, c, _ = toy
    probe = Node("probe", context=context, namespace=NAMESPACE)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(probe)
    joints, echoes, status = [], [], []
    probe.create_subscription(sensor_msgs.msg.JointState, "joint", joints.append, qos_profile_sensor_data)
    probe.create_subscription(std_msgs.msg.Float64, "echo", echoes.append, 10)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    probe.create_subscription(std_msgs.msg.String, "/toy_status", status.append, latched)
    cmd = probe.create_publisher(std_msgs.msg.Float64, "cmd", 10)
    client = probe.create_client(std_srvs.srv.Trigger, "reset")
    try:
        assert _spin_until(executor, lambda: len(joints) >= 3), "no joint states from the toy's timer"
        assert joints[0].name == ["hub"] and joints[0].header.frame_id == "hub"
        assert _spin_until(executor, lambda: bool(status)) and status[0].data == "first tick"
        assert _spin_until(executor, lambda: bool(echoes), each=lambda: cmd.publish(std_msgs.msg.Float64(data=2.0)))
        assert echoes[0].data == 5.0 and c.received[0][:2] == ("cmd", 2.0)
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(std_srvs.srv.Trigger.Request())
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done() and (future.result().success, future.result().message) == (True, "reset 1")
    finally:
        executor.shutdown()
        probe.destroy_node()


def test_now_follows_clock_under_use_sim_time(context, toy):
    node, _, binding = toy
    probe = Node("clock_probe", context=context, namespace=NAMESPACE)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(probe)
    clock = probe.create_publisher(rosgraph_msgs.msg.Clock, "/clock", 10)
    tick = rosgraph_msgs.msg.Clock(clock=builtin_interfaces.msg.Time(sec=42, nanosec=7))
    try:
        assert node.set_parameters([Parameter("use_sim_time", value=True)])[0].successful
        assert _spin_until(executor, lambda: binding.now() == 42 * NS + 7, each=lambda: clock.publish(tick))
    finally:
        executor.shutdown()
        probe.destroy_node()


class _StopsAfterThreeTicks(Toy):
    def on_timer(self, now):
        out = super().on_timer(now)
        if len(self.ticks) == 3:
            rclpy.try_shutdown()  # as Ctrl-C would, in the middle of a callback
        return out


def test_run_component_starts_runs_and_stops_cleanly():
    made = {}

    def factory(params):
        made["c"] = _StopsAfterThreeTicks(params)
        return made["c"]

    args = ["toy", "--ros-args", "-r", f"__ns:={NAMESPACE}", "-p", "period:=0.005", "-p", "gain:=2.5"]
    assert rb.run_component(_StopsAfterThreeTicks, args, factory=factory, typestore=TS) == 0
    c = made["c"]
    assert c.params["gain"] == 2.5 and c.params["period"] == 0.005
    assert len(c.ticks) == 3 and c.ticks == sorted(c.ticks)
    assert not rclpy.ok()


def test_run_component_rejects_an_int_for_a_float_parameter():
    args = ["toy", "--ros-args", "-r", f"__ns:={NAMESPACE}", "-p", "gain:=2"]
    assert rb.run_component(Toy, args, typestore=TS) == 1
    assert not rclpy.ok()


# -- ported from the fake-rclpy tests (test_rclpy_binding.py): what real rclpy now checks ----


class _RecordsAndStops(Toy):
    """Stops at its second tick (as Ctrl-C would), having recorded what rclpy made of the node."""

    binding = None  # the ComponentBinding of the running node (set by the spy below)
    seen: dict = {}

    def on_timer(self, now):
        out = super().on_timer(now)
        if len(self.ticks) == 2:
            node = type(self).binding.node
            type(self).seen.update(
                fqn=node.get_fully_qualified_name(),
                # without rclpy's own (/rosout, /parameter_events, the parameter services)
                pubs={p.topic_name: p.qos_profile for p in node.publishers
                      if p.topic_name not in ("/rosout", "/parameter_events")},
                subs={s.topic_name: s.qos_profile for s in node.subscriptions},
                srvs=sorted(s.service_name for s in node.services
                            if not s.service_name.startswith(node.get_fully_qualified_name() + "/")),
                timer_ns=[t.timer_period_ns for t in node.timers],
            )
            rclpy.try_shutdown()
        return out


@pytest.fixture
def recorded(monkeypatch):
    """run(*args, **kw) -> (rc, component, what rclpy made): run_component of the recording toy."""
    real_init = rb.ComponentBinding.__init__

    def spy(self, node, component, *a, **kw):
        real_init(self, node, component, *a, **kw)
        _RecordsAndStops.binding = self

    monkeypatch.setattr(rb.ComponentBinding, "__init__", spy)

    def run(*ros_args, namespace=None):
        _RecordsAndStops.seen = {}
        made = {}

        def factory(params):
            made["c"] = _RecordsAndStops(params)
            return made["c"]

        args = ["toy", "--ros-args", "-p", "period:=0.005", *ros_args]
        rc = rb.run_component(_RecordsAndStops, args, factory=factory, typestore=TS, namespace=namespace)
        return rc, made.get("c"), dict(_RecordsAndStops.seen)

    return run


def test_names_params_file_overrides_and_qos_reach_rclpy(recorded, tmp_path):
    params = tmp_path / "toy.yaml"
    params.write_text(  # a wildcard section and one for the node's full name, as rcl merges them
        "/**:\n  ros__parameters:\n    count: 4\n"
        f"{NAMESPACE}/toy:\n  ros__parameters:\n    gain: 2.5\n    frame: beam\n"
    )
    rc, c, seen = recorded("-r", f"__ns:={NAMESPACE}", "--params-file", str(params), "-p", "weights:=[0.5, 0.25]")
    assert rc == 0
    assert seen["fqn"] == f"{NAMESPACE}/toy"
    # relative ports resolve under the namespace; the absolute one stays
    assert sorted(seen["pubs"]) == [f"{NAMESPACE}/echo", f"{NAMESPACE}/joint", "/toy_status"]
    assert list(seen["subs"]) == [f"{NAMESPACE}/cmd"] and seen["srvs"] == [f"{NAMESPACE}/reset"]
    assert c.params == {**TOY_DEFAULTS, "period": 0.005, "gain": 2.5, "count": 4, "frame": "beam",
                        "weights": [0.5, 0.25]}
    assert seen["timer_ns"] == [5_000_000]  # the period parameter
    joint, echo, status = (seen["pubs"][t] for t in (f"{NAMESPACE}/joint", f"{NAMESPACE}/echo", "/toy_status"))
    assert joint == qos_profile_sensor_data
    assert (echo.depth, echo.reliability, echo.durability) == (
        10, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
    assert (status.depth, status.reliability, status.durability) == (
        1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)


def test_namespace_argument_is_a_default_that_a_remap_overrides(recorded):
    assert recorded(namespace="/hubbeam_default")[2]["fqn"] == "/hubbeam_default/toy"
    assert recorded("-r", f"__ns:={NAMESPACE}", namespace="/hubbeam_default")[2]["fqn"] == f"{NAMESPACE}/toy"


def test_one_sided_and_element_bounds_are_stated_and_enforced(toy):
    node, c, _ = toy
    offset, weights = node.describe_parameter("offset"), node.describe_parameter("weights")
    assert not offset.floating_point_range and offset.additional_constraints == ">= -1.0 rad"
    assert weights.type == 8 and weights.additional_constraints == "each element >= 0.0"
    r = node.set_parameters([Parameter("offset", value=-2.0)])[0]
    assert not r.successful and "below its range" in r.reason
    r = node.set_parameters([Parameter("weights", value=[1.0, -1.0])])[0]
    assert not r.successful and "weights" in r.reason
    assert node.set_parameters([Parameter("weights", value=[3.0])])[0].successful
    r = node.set_parameters_atomically([Parameter("count", value=20), Parameter("gain", value=4.0)])
    assert r.successful
    assert c.params["weights"] == [3.0] and (c.params["count"], c.params["gain"]) == (20, 4.0)
    assert c.changed == [{"weights": [3.0]}, {"count": 20, "gain": 4.0}]


def test_the_timer_follows_its_period_parameter(toy):
    node, c, _ = toy
    assert [t.timer_period_ns for t in node.timers] == [10_000_000]  # period 0.01 from the toy's file
    assert node.set_parameters([Parameter("period", value=0.02)])[0].successful
    assert [t.timer_period_ns for t in node.timers] == [20_000_000]


class _Stray(Toy):
    def on_timer(self, now):
        return [("nope", std_msgs_Float64(data=1.0))]


class _WrongType(Toy):
    def on_timer(self, now):
        return [("echo", std_msgs_String(data="x"))]


@pytest.mark.parametrize(("component", "says"),
                         [(_Stray, "published on 'nope'"), (_WrongType, "expected a std_msgs/msg/Float64")])
def test_publishing_outside_the_declaration_is_an_error(component, says):
    args = ["toy", "--ros-args", "-r", f"__ns:={NAMESPACE}", "-p", "period:=0.005"]
    with pytest.raises(rb.BindingError, match=says):
        rb.run_component(component, args, typestore=TS)
    assert not rclpy.ok()


# -- message conversion against the real rosidl classes -------------------------------------


@pytest.mark.parametrize("msgtype", sorted(message_samples()))
def test_converter_round_trip_is_exact(msgtype):
    msg = message_samples()[msgtype]
    conv = rb.MessageConverters(TS)[msgtype]
    ros = conv.to_ros(msg)  # rosidl's setters check every field (ROS_PYTHON_CHECK_FIELDS aside)
    assert isinstance(ros, conv.ros_type)
    back = conv.from_ros(ros)
    assert_msg_equal(back, TS.deserialize_cdr(TS.serialize_cdr(msg, msgtype), msgtype))
    assert TS.serialize_cdr(back, msgtype) == TS.serialize_cdr(msg, msgtype)


def test_converter_stores_fields_as_rosidl_does():
    s = message_samples()
    convs = rb.MessageConverters(TS)
    pv = convs["rcl_interfaces/msg/ParameterValue"].to_ros(s["rcl_interfaces/msg/ParameterValue"])
    assert list(pv.byte_array_value) == [b"\x01", b"\xfe", b"\x7f"]
    assert list(pv.bool_array_value) == [True, False] and type(pv.bool_array_value[0]) is bool
    assert pv.integer_array_value.typecode == "q" and pv.double_array_value.typecode == "d"
    imu = convs["sensor_msgs/msg/Imu"].to_ros(s["sensor_msgs/msg/Imu"])
    assert isinstance(imu.orientation_covariance, np.ndarray)
    assert imu.orientation_covariance.dtype == np.float64 and imu.orientation_covariance.shape == (9,)
    diag = convs["diagnostic_msgs/msg/DiagnosticArray"].to_ros(s["diagnostic_msgs/msg/DiagnosticArray"])
    assert diag.status[0].level == b"\x02" and diag.status[0].values[1].value == "12"
    assert convs["std_msgs/msg/Char"].to_ros(s["std_msgs/msg/Char"]).data == 65
    assert convs["sensor_msgs/msg/CompressedImage"].to_ros(s["sensor_msgs/msg/CompressedImage"]).data.typecode == "B"


def test_converter_turns_numpy_scalars_into_python_numbers():
    convs = rb.MessageConverters(TS)  # components compute with numpy; rosidl wants float/int/bool
    f = convs["std_msgs/msg/Float64"].to_ros(TS.types["std_msgs/msg/Float64"](data=np.float32(0.5)))
    assert type(f.data) is float and f.data == 0.5
    t = convs["builtin_interfaces/msg/Time"].to_ros(TS.types["builtin_interfaces/msg/Time"](
        sec=np.int64(3), nanosec=np.uint32(4)))
    assert (type(t.sec), type(t.nanosec), t.sec, t.nanosec) == (int, int, 3, 4)
    b = convs["std_msgs/msg/Bool"].to_ros(TS.types["std_msgs/msg/Bool"](data=np.bool_(True)))
    assert b.data is True


def test_one_converter_per_type_built_once(monkeypatch):
    builds = []
    real_build = rb.MessageConverters._build

    def counting(self, msgtype):
        builds.append(msgtype)
        return real_build(self, msgtype)

    monkeypatch.setattr(rb.MessageConverters, "_build", counting)
    convs = rb.MessageConverters(TS)
    msg = message_samples()["diagnostic_msgs/msg/DiagnosticArray"]
    conv = convs["diagnostic_msgs/msg/DiagnosticArray"]
    for _ in range(50):
        convs["diagnostic_msgs/msg/DiagnosticArray"].from_ros(conv.to_ros(msg))
    assert convs["diagnostic_msgs/msg/DiagnosticArray"] is conv
    assert sorted(builds) == sorted({
        "diagnostic_msgs/msg/DiagnosticArray", "diagnostic_msgs/msg/DiagnosticStatus",
        "diagnostic_msgs/msg/KeyValue", "std_msgs/msg/Header", "builtin_interfaces/msg/Time",
    })


def test_rclpy_classes_resolve_through_msg_and_srv_modules():
    ros_class = rb.MessageConverters.ros_class
    assert ros_class("std_srvs/srv/Trigger_Request") is std_srvs.srv.Trigger.Request
    assert ros_class("std_srvs/srv/Trigger_Response") is std_srvs.srv.Trigger.Response
    assert ros_class("std_srvs/srv/Trigger") is std_srvs.srv.Trigger
    assert ros_class("sensor_msgs/msg/JointState") is sensor_msgs.msg.JointState
    with pytest.raises(rb.MessageTypeUnavailable, match="colcon build"):
        ros_class("nowhere_msgs/msg/Thing")
    with pytest.raises(rb.MessageTypeUnavailable, match="not in the typestore"):
        rb.MessageConverters(TS)["nowhere_msgs/msg/Thing"]
    with pytest.raises(rb.BindingError, match="expected a std_msgs/msg/Float64"):
        rb.MessageConverters(TS)["std_msgs/msg/Float64"].to_ros(std_msgs_String(data="x"))


def test_unknown_qos_name_is_an_error():
    with pytest.raises(rb.BindingError, match="unknown QoS profile name 'fast'"):
        rb.qos_profile("fast")


def test_default_typestore_carries_the_hubbeam_messages():
    """The package's typestore against the real hubbeam_msgs (built from msg_defs/ by colcon)."""
    pytest.importorskip("hubbeam_msgs.msg", reason="hubbeam_msgs not built: make ros-ws")
    from hubbeam_ros.nodes import messages

    ts = messages.typestore()
    convs = rb.MessageConverters(ts)
    samples = {
        messages.MOTOR_COMMAND: messages.motor_command(5 * NS, -1.25),
        messages.STRAIN_GAUGES: messages.strain_gauges(6 * NS, 1e-5, -2e-5),
        messages.PSD_SPOT: messages.psd_spot(7 * NS, 0.0, 0.0, False),  # NaN x, y
        messages.POINT_REQUEST: messages.point_request(1e-4),
        messages.POINT_RESPONSE: messages.point_response(True, "ok"),
    }
    for msgtype, msg in samples.items():
        ros = convs[msgtype].to_ros(msg)
        # rosbags' CDR and rmw's CDR of the same message are the same bytes
        assert bytes(ts.serialize_cdr(msg, msgtype)) == serialize_message(ros), msgtype
        back = convs[msgtype].from_ros(ros)
        assert ts.serialize_cdr(back, msgtype) == ts.serialize_cdr(msg, msgtype), msgtype


def test_declared_values_come_from_the_nodes_parameter_file(toy_config):
    """The component's defaults are its config/<node>.yaml (HUBBEAM_CONFIG), declared through rclpy."""
    (toy_config / "toy.yaml").write_text(TOY_YAML.replace("gain: 1.5", "gain: 4.0"))
    made = {}

    def factory(params):
        made["c"] = _StopsAfterThreeTicks(params)
        return made["c"]

    args = ["toy", "--ros-args", "-r", f"__ns:={NAMESPACE}", "-p", "period:=0.005"]
    assert rb.run_component(_StopsAfterThreeTicks, args, factory=factory, typestore=TS) == 0
    assert made["c"].params["gain"] == 4.0


def test_an_int_for_a_double_in_the_nodes_parameter_file_is_refused_as_rcl_does(toy_config, capfd):
    (toy_config / "toy.yaml").write_text(TOY_YAML.replace("gain: 1.5", "gain: 4"))
    args = ["toy", "--ros-args", "-r", f"__ns:={NAMESPACE}"]
    assert rb.run_component(Toy, args, typestore=TS) == 1
    err = capfd.readouterr().err
    assert "parameter 'gain' of node 'toy' is a double; write 4.0, not 4" in err, err
    assert "Traceback" not in err
