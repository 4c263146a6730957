"""The rclpy binding against the signature-faithful fake (test/fake_rclpy.py).

Every rclpy call the binding makes is bound against rclpy 7.1.3's recorded
signature (../shared/rclpy-jazzy/api.json) and raises TypeError otherwise, so
a passing run means the calls exist as written; the fake's behaviour follows
rclpy's source (parameter typing, descriptors, ranges, callbacks, naming). The
same behaviours are checked against real rclpy in test_rclpy_real.py.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from conftest_rclpy import (  # noqa: F401  (fake_rclpy, toy_config are fixtures)
    NS,
    TOY_DEFAULTS,
    TOY_YAML,
    TS,
    Float64,
    String,
    Time,
    Toy,
    assert_msg_equal,
    fake_rclpy,
    message_samples,
    toy_config,
)
from hubbeam_ros.runtime import rclpy_binding as rb

pytestmark = pytest.mark.usefixtures("toy_config")
TOY_YAML_GAIN_4 = TOY_YAML.replace("gain: 1.5", "gain: 4")  # an int: the file's own value coerces


def run(fake, script, *ros_args, component=Toy):
    """run_component(component) with ``script(fake, component)`` as the spin."""
    made = {}

    def factory(params):
        made["c"] = component(params)
        return made["c"]

    fake.script = lambda f: script(f, made["c"])
    rc = rb.run_component(component, ["toy", *ros_args], factory=factory, typestore=TS)
    return rc, made.get("c")


def stop(fake, component):
    fake.shutdown_externally()


def set_param(node, name, value):
    from rclpy.parameter import Parameter

    (result,) = node.set_parameters([Parameter(name, value=value)])
    return result


# -- the fake itself ---------------------------------------------------------------


def test_fake_raises_on_calls_rclpy_does_not_accept(fake_rclpy):
    import rclpy
    from rclpy.node import Node

    import fake_rclpy as fr

    with pytest.raises(TypeError, match="positional"):
        rclpy.init(["--ros-args"])  # args is keyword-only in rclpy.init
    rclpy.init(args=[])
    node = Node("n")
    with pytest.raises(TypeError, match="namespce"):
        Node("m", namespce="/x")
    with pytest.raises(TypeError, match="oneshot"):
        node.create_timer(0.1, lambda: None, oneshot=True)  # Rolling has it, Jazzy does not
    with pytest.raises(TypeError, match="qos_profile"):  # rclcpp style depth= is not rclpy
        node.create_publisher(fake_rclpy.message_class("std_msgs/msg/Float64"), "t", depth=10)
    with pytest.raises(AttributeError):
        node.create_wall_timer  # noqa: B018 - rclcpp's name, not rclpy's
    with pytest.raises(fr.NotModelled):
        node.count_publishers("t")  # real rclpy, not modelled: the fake says so
    assert [c.name for c in fake_rclpy.calls] == [
        "rclpy.init",
        "rclpy.node.Node.__init__",
        "rclpy.node.Node.count_publishers",
    ]


def test_fake_messages_check_fields_as_rosidl_does(fake_rclpy):
    from sensor_msgs.msg import JointState as RosJointState
    from std_msgs.msg import Float64 as RosFloat64

    with pytest.raises(AssertionError, match="Invalid arguments"):
        RosFloat64(dat=1.0)
    with pytest.raises(AssertionError):
        RosFloat64(data=np.float32(1.0))  # not a Python float
    js = RosJointState(position=np.array([1.0]))  # the constructor copies into array.array
    assert js.position.typecode == "d"
    with pytest.raises(AssertionError, match="sequence"):
        js.position = np.array([1.0])  # the setter does not take numpy for a sequence
    with pytest.raises(AssertionError):
        js.name = ["hub", 3]


# -- start-up: names, parameters, descriptors, QoS ----------------------------------


def test_names_params_file_and_overrides_reach_the_component(fake_rclpy, tmp_path):
    params = tmp_path / "toy.yaml"
    params.write_text(
        "/**:\n  ros__parameters:\n    count: 4\n"
        "/hubbeam/toy:\n  ros__parameters:\n    gain: 2.5\n    frame: beam\n"
    )
    seen = {}

    def script(fake, c):
        node = fake.node
        seen["fqn"] = node.get_fully_qualified_name()
        seen["pubs"] = sorted(p.topic_name for p in node.publishers)
        seen["subs"] = [s.topic_name for s in node.subscriptions]
        seen["srvs"] = [s.service_name for s in node.services]
        fake.shutdown_externally()

    rc, c = run(
        fake_rclpy, script, "--ros-args", "-r", "__ns:=/hubbeam", "--params-file", str(params),
        "-p", "weights:=[0.5, 0.25]",
    )
    assert rc == 0
    assert seen["fqn"] == "/hubbeam/toy"
    # relative port names resolve under the namespace; the absolute one stays
    assert seen["pubs"] == ["/hubbeam/echo", "/hubbeam/joint", "/toy_status"]
    assert seen["subs"] == ["/hubbeam/cmd"] and seen["srvs"] == ["/hubbeam/reset"]
    topics = [c.arguments["topic"] for c in fake_rclpy.calls_to("rclpy.node.Node.create_publisher")]
    assert topics == ["joint", "echo", "/toy_status"]  # handed to rclpy unchanged
    assert c.params == {**TOY_DEFAULTS, "gain": 2.5, "count": 4, "frame": "beam", "weights": [0.5, 0.25]}


def test_namespace_argument_is_a_default_that_a_remap_overrides(fake_rclpy):
    names = []
    fake_rclpy.script = lambda fake: (names.append(fake.node.get_fully_qualified_name()),
                                      fake.shutdown_externally())
    assert rb.run_component(Toy, ["toy"], typestore=TS, namespace="/hubbeam") == 0
    fake_rclpy.script = lambda fake: (names.append(fake.node.get_fully_qualified_name()),
                                      fake.shutdown_externally())
    args = ["toy", "--ros-args", "-r", "__ns:=/bench2"]
    assert rb.run_component(Toy, args, typestore=TS, namespace="/hubbeam") == 0
    assert names == ["/hubbeam/toy", "/bench2/toy"]


def test_descriptors_carry_description_unit_range_and_read_only(fake_rclpy):
    got = {}

    def script(fake, c):
        for name in ("gain", "count", "frame", "offset", "weights", "period"):
            got[name] = fake.node.describe_parameter(name)
        fake.shutdown_externally()

    assert run(fake_rclpy, script)[0] == 0
    gain = got["gain"]
    assert gain.description == "echo gain [V/rad]" and gain.type == 3  # PARAMETER_DOUBLE
    (fr,) = gain.floating_point_range
    assert (fr.from_value, fr.to_value, fr.step) == (0.0, 10.0, 0.0) and not gain.integer_range
    (ir,) = got["count"].integer_range
    assert (ir.from_value, ir.to_value, ir.step) == (1, 100, 1) and got["count"].type == 2
    assert got["frame"].read_only and not got["gain"].read_only and got["frame"].type == 4
    # one-sided bound: no rclpy range (it needs both ends), stated as a constraint
    assert not got["offset"].floating_point_range
    assert got["offset"].additional_constraints == ">= -1.0 rad"
    assert got["weights"].type == 8  # PARAMETER_DOUBLE_ARRAY
    assert got["weights"].additional_constraints == "each element >= 0.0"
    assert got["period"].floating_point_range[0].to_value == 1.0


def test_qos_profiles_per_port(fake_rclpy):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy, qos_profile_sensor_data

    assert run(fake_rclpy, stop)[0] == 0
    qos = {
        c.arguments["topic"]: c.arguments["qos_profile"]
        for name in ("rclpy.node.Node.create_publisher", "rclpy.node.Node.create_subscription")
        for c in fake_rclpy.calls_to(name)
    }
    assert qos["joint"] is qos_profile_sensor_data
    assert qos["joint"].reliability == ReliabilityPolicy.BEST_EFFORT and qos["joint"].depth == 5
    for topic in ("echo", "cmd"):
        q = qos[topic]
        assert (q.history, q.depth, q.reliability, q.durability) == (
            HistoryPolicy.KEEP_LAST, 10, ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)
    q = qos["/toy_status"]
    assert (q.history, q.depth, q.reliability, q.durability) == (
        HistoryPolicy.KEEP_LAST, 1, ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.mark.parametrize(
    ("ros_args", "says"),
    [
        (("-p", "gain:=2"), "gain"),  # an int for a float parameter: ROS typing is strict
        (("-p", "count:=500"), "count"),  # outside the descriptor's IntegerRange
        (("-p", "gain:=7.0", "-p", "count:=60"), "gain above 5 needs count <= 50"),  # component check
        (("-p", "offset:=-3.0"), "offset"),  # one-sided bound, enforced by the component
        (("-p", "weights:=[1.0, -1.0]"), "weights"),  # element bound, enforced by the component
    ],
)
def test_rejected_startup_parameter_exits_1_with_a_reason(fake_rclpy, ros_args, says):
    rc, c = run(fake_rclpy, stop, "--ros-args", *ros_args)
    assert rc == 1 and c is None
    errors = [m for _, level, m in fake_rclpy.logs if level == "error"]
    assert len(errors) == 1 and says in errors[0], errors
    assert fake_rclpy.node.fake_destroyed and not fake_rclpy.context_ok


def test_declared_values_come_from_the_nodes_parameter_file(fake_rclpy, toy_config):
    (toy_config / "toy.yaml").write_text(TOY_YAML_GAIN_4)
    rc, c = run(fake_rclpy, stop)
    assert rc == 0 and c.params["gain"] == 4.0
    assert fake_rclpy.node.get_parameter("gain").value == 4.0


def test_missing_parameter_file_exits_1(fake_rclpy, toy_config):
    (toy_config / "toy.yaml").unlink()
    rc, c = run(fake_rclpy, stop)
    assert rc == 1 and c is None
    assert any("toy.yaml" in m for _, level, m in fake_rclpy.logs if level == "error")


# -- running: timer, subscription, service, time -----------------------------------


def test_timer_publishes_converted_messages_stamped_by_the_node_clock(fake_rclpy):
    t0 = 1_234 * NS + 5_000
    out = {}

    def script(fake, c):
        node = fake.node
        (timer,) = node.fake_timers
        out["period_ns"], out["clock"] = timer.timer_period_ns, timer.clock is node.get_clock()
        fake.wall_time_ns = t0
        timer.fake_fire()
        fake.wall_time_ns = t0 + 10_000_000
        timer.fake_fire()
        out["joint"] = list(node.fake_publisher("/joint").fake_published)
        out["status"] = list(node.fake_publisher("/toy_status").fake_published)
        fake.shutdown_externally()

    rc, c = run(fake_rclpy, script)
    assert rc == 0 and c.ticks == [t0, t0 + 10_000_000]
    assert out["period_ns"] == 10_000_000 and out["clock"]
    first, second = out["joint"]
    assert type(first).__module__.startswith("sensor_msgs.msg")
    assert (first.header.stamp.sec, first.header.stamp.nanosec) == (1234, 5000)
    assert first.header.frame_id == "hub" and first.name == ["hub"]
    assert first.position.typecode == "d" and list(second.position) == [0.5]
    assert [m.data for m in out["status"]] == ["first tick"]


def test_use_sim_time_switches_now_to_ros_time(fake_rclpy):
    fake_rclpy.sim_time_ns = 42 * NS + 7

    def script(fake, c):
        node = fake.node
        (timer,) = node.fake_timers
        timer.fake_fire()  # wall time
        assert set_param(node, "use_sim_time", True).successful  # not the component's: passes
        timer.fake_fire()
        fake.shutdown_externally()

    rc, c = run(fake_rclpy, script)
    assert rc == 0 and c.ticks == [fake_rclpy.wall_time_ns, 42 * NS + 7]


def test_use_sim_time_from_the_command_line(fake_rclpy):
    fake_rclpy.sim_time_ns = 3 * NS

    def script(fake, c):
        fake.node.fake_timers[0].fake_fire()
        fake.shutdown_externally()

    rc, c = run(fake_rclpy, script, "--ros-args", "-p", "use_sim_time:=true")
    assert rc == 0 and c.ticks == [3 * NS]


def test_subscription_converts_in_and_publishes_the_answer(fake_rclpy):
    from std_msgs.msg import Float64 as RosFloat64

    echoed = []

    def script(fake, c):
        fake.node.fake_subscription("/hubbeam/cmd").fake_deliver(RosFloat64(data=2.0))
        echoed.extend(m.data for m in fake.node.fake_publisher("/hubbeam/echo").fake_published)
        fake.shutdown_externally()

    rc, c = run(fake_rclpy, script, "--ros-args", "-r", "__ns:=/hubbeam", "-p", "gain:=2.5")
    assert rc == 0
    assert c.received == [("cmd", 2.0, fake_rclpy.wall_time_ns)]
    assert echoed == [5.0]


def test_service_answers_with_the_components_response(fake_rclpy):
    from std_srvs.srv import Trigger

    answers = []

    def script(fake, c):
        srv = fake.node.fake_service("/reset")
        answers.append(srv.fake_call(Trigger.Request()))
        answers.append(srv.fake_call(Trigger.Request()))
        fake.shutdown_externally()

    rc, c = run(fake_rclpy, script)
    assert rc == 0 and c.resets == 2
    assert all(isinstance(a, Trigger.Response) for a in answers)
    assert [(a.success, a.message) for a in answers] == [(True, "reset 1"), (True, "reset 2")]
    (call,) = fake_rclpy.calls_to("rclpy.node.Node.create_service")
    assert call.arguments["srv_type"] is Trigger and call.arguments["srv_name"] == "reset"


def test_runtime_parameter_changes_are_validated_by_ros_and_the_component(fake_rclpy):
    from rclpy.parameter import Parameter

    results = {}

    def script(fake, c):
        node = fake.node
        results["range"] = set_param(node, "gain", 20.0)  # descriptor range (rclpy)
        results["type"] = set_param(node, "gain", 2)  # static typing (rclpy)
        results["read_only"] = set_param(node, "frame", "x")  # read-only (rclpy)
        results["one_sided"] = set_param(node, "offset", -2.0)  # component's bound
        results["count"] = set_param(node, "count", 60)
        results["cross"] = set_param(node, "gain", 7.0)  # component.validate
        results["good"] = set_param(node, "gain", 3.0)
        results["list"] = set_param(node, "weights", [3.0])
        results["period"] = set_param(node, "period", 0.02)
        results["atomic"] = node.set_parameters_atomically(
            [Parameter("count", value=20), Parameter("gain", value=4.0)]
        )
        results["gain_value"] = node.get_parameter("gain").value
        results["timer_ns"] = node.fake_timers[0].timer_period_ns
        fake.shutdown_externally()

    rc, c = run(fake_rclpy, script)
    assert rc == 0
    for key, fragment in [
        ("range", "out of range"), ("type", "Wrong parameter type"), ("read_only", "read-only"),
        ("one_sided", "below its range"), ("cross", "gain above 5 needs count <= 50"),
    ]:
        assert not results[key].successful and fragment in results[key].reason, (key, results[key])
    for key in ("count", "good", "list", "period", "atomic"):
        assert results[key].successful, (key, results[key])
    assert c.params["gain"] == 4.0 == results["gain_value"] and c.params["count"] == 20
    assert c.params["weights"] == [3.0] and c.params["frame"] == "hub"
    assert c.changed == [{"count": 60}, {"gain": 3.0}, {"weights": [3.0]}, {"period": 0.02},
                         {"count": 20, "gain": 4.0}]
    assert results["timer_ns"] == 20_000_000  # the timer follows its period parameter


# -- stopping ------------------------------------------------------------------------


def test_ctrl_c_stops_cleanly(fake_rclpy):
    def script(fake, c):
        raise KeyboardInterrupt

    rc, _ = run(fake_rclpy, script)
    assert rc == 0
    assert fake_rclpy.node.fake_destroyed and fake_rclpy.executors[0].fake_is_shutdown
    assert not fake_rclpy.context_ok and fake_rclpy.calls_to("rclpy.utilities.try_shutdown")


def test_publishing_after_shutdown_mid_callback_is_dropped(fake_rclpy):
    def script(fake, c):
        fake.shutdown_externally()  # the signal lands while a timer callback runs
        fake.node.fake_timers[0].fake_fire()

    rc, c = run(fake_rclpy, script)
    assert rc == 0 and len(c.ticks) == 1
    assert fake_rclpy.node.fake_publisher("/joint").fake_published == []


def test_external_shutdown_stops_cleanly(fake_rclpy):
    rc, _ = run(fake_rclpy, stop)
    assert rc == 0 and fake_rclpy.node.fake_destroyed and not fake_rclpy.context_ok


class _Stray(Toy):
    def on_timer(self, now):
        return [("nope", Float64(data=1.0))]


class _WrongType(Toy):
    def on_timer(self, now):
        return [("echo", String(data="x"))]


@pytest.mark.parametrize(
    ("component", "says"),
    [(_Stray, "published on 'nope'"), (_WrongType, "expected a std_msgs/msg/Float64")],
)
def test_publishing_outside_the_declaration_is_an_error(fake_rclpy, component, says):
    def script(fake, c):
        fake.node.fake_timers[0].fake_fire()

    with pytest.raises(rb.BindingError, match=says):
        run(fake_rclpy, script, component=component)
    assert fake_rclpy.node.fake_destroyed and not fake_rclpy.context_ok


def test_without_rclpy_prints_one_message_and_returns_2(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "rclpy", None)  # import rclpy -> ImportError
    assert rb.run_component(Toy, [], typestore=TS) == 2
    out, err = capsys.readouterr()
    assert out == "" and rb.RCLPY_MISSING in err and "hubbeam sim" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


# -- message conversion ----------------------------------------------------------------


@pytest.mark.parametrize("msgtype", sorted(message_samples()))
def test_converter_round_trip_is_exact(fake_rclpy, msgtype):
    msg = message_samples()[msgtype]
    conv = rb.MessageConverters(TS)[msgtype]
    ros = conv.to_ros(msg)  # the fake's rosidl setters check every field
    assert isinstance(ros, conv.ros_type)
    back = conv.from_ros(ros)
    # what a bag read gives: same dtypes, same values
    assert_msg_equal(back, TS.deserialize_cdr(TS.serialize_cdr(msg, msgtype), msgtype))
    assert TS.serialize_cdr(back, msgtype) == TS.serialize_cdr(msg, msgtype)


def test_converter_stores_fields_as_rosidl_does(fake_rclpy):
    s = message_samples()
    convs = rb.MessageConverters(TS)
    pv = convs["rcl_interfaces/msg/ParameterValue"].to_ros(s["rcl_interfaces/msg/ParameterValue"])
    assert pv.byte_array_value == [b"\x01", b"\xfe", b"\x7f"]
    assert pv.bool_array_value == [True, False] and type(pv.bool_array_value[0]) is bool
    assert pv.integer_array_value.typecode == "q" and pv.double_array_value.typecode == "d"
    imu = convs["sensor_msgs/msg/Imu"].to_ros(s["sensor_msgs/msg/Imu"])
    assert isinstance(imu.orientation_covariance, np.ndarray)
    assert imu.orientation_covariance.dtype == np.float64 and imu.orientation_covariance.shape == (9,)
    diag = convs["diagnostic_msgs/msg/DiagnosticArray"].to_ros(s["diagnostic_msgs/msg/DiagnosticArray"])
    assert diag.status[0].level == b"\x02" and diag.status[0].values[1].value == "12"
    assert convs["std_msgs/msg/Char"].to_ros(s["std_msgs/msg/Char"]).data == 65
    assert convs["sensor_msgs/msg/CompressedImage"].to_ros(
        s["sensor_msgs/msg/CompressedImage"]).data.typecode == "B"
    assert convs["std_srvs/srv/Trigger_Request"].ros_type.get_fields_and_field_types() == {}


def test_converter_turns_numpy_scalars_into_python_numbers(fake_rclpy):
    # components compute with numpy; rosidl wants float/int/bool proper
    convs = rb.MessageConverters(TS)
    f = convs["std_msgs/msg/Float64"].to_ros(Float64(data=np.float32(0.5)))
    assert type(f.data) is float and f.data == 0.5
    t = convs["builtin_interfaces/msg/Time"].to_ros(Time(sec=np.int64(3), nanosec=np.uint32(4)))
    assert (type(t.sec), type(t.nanosec), t.sec, t.nanosec) == (int, int, 3, 4)
    b = convs["std_msgs/msg/Bool"].to_ros(TS.types["std_msgs/msg/Bool"](data=np.bool_(True)))
    assert b.data is True


def test_one_converter_per_type_built_once(fake_rclpy, monkeypatch):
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


def test_rclpy_classes_resolve_through_msg_and_srv_modules(fake_rclpy):
    import std_srvs.srv
    from sensor_msgs.msg import JointState as RosJointState

    ros_class = rb.MessageConverters.ros_class
    assert ros_class("std_srvs/srv/Trigger_Request") is std_srvs.srv.Trigger.Request
    assert ros_class("std_srvs/srv/Trigger_Response") is std_srvs.srv.Trigger.Response
    assert ros_class("std_srvs/srv/Trigger") is std_srvs.srv.Trigger
    assert ros_class("sensor_msgs/msg/JointState") is RosJointState
    assert not hasattr(std_srvs.srv, "Trigger_Request")  # rosidl exports the service only
    with pytest.raises(rb.MessageTypeUnavailable, match="colcon build"):
        ros_class("nowhere_msgs/msg/Thing")
    with pytest.raises(rb.MessageTypeUnavailable, match="not in the typestore"):
        rb.MessageConverters(TS)["nowhere_msgs/msg/Thing"]
    with pytest.raises(rb.BindingError, match="expected a std_msgs/msg/Float64"):
        rb.MessageConverters(TS)["std_msgs/msg/Float64"].to_ros(String(data="x"))


def test_unknown_qos_name_is_an_error(fake_rclpy):
    with pytest.raises(rb.BindingError, match="unknown QoS profile name 'fast'"):
        rb.qos_profile("fast")


# -- with the package's own typestore -------------------------------------------------


def test_default_typestore_carries_the_hubbeam_messages(fake_rclpy, monkeypatch):
    messages = pytest.importorskip("hubbeam_ros.nodes.messages")
    from hubbeam_ros.nodes.base import NodeComponent, Port, ServicePort

    ts = messages.typestore()
    fake_rclpy.add_types(ts)
    fake_rclpy.install(monkeypatch)  # the new hubbeam_msgs modules
    convs = rb.MessageConverters(ts)
    samples = {
        messages.MOTOR_COMMAND: messages.motor_command(5 * NS, -1.25),
        messages.STRAIN_GAUGES: messages.strain_gauges(6 * NS, 1e-5, -2e-5),
        messages.PSD_SPOT: messages.psd_spot(7 * NS, 0.0, 0.0, False),  # NaN x, y
        messages.POINT_REQUEST: messages.point_request(1e-4),
        messages.POINT_RESPONSE: messages.point_response(True, "ok"),
    }
    for msgtype, msg in samples.items():
        back = convs[msgtype].from_ros(convs[msgtype].to_ros(msg))
        assert ts.serialize_cdr(back, msgtype) == ts.serialize_cdr(msg, msgtype), msgtype

    class Motor(NodeComponent):
        node_name = "motor"
        publishes = (Port("motor/cmd", messages.MOTOR_COMMAND),)
        services = (ServicePort("point", messages.POINT_SRV),)

    fake_rclpy.script = lambda fake: fake.shutdown_externally()
    assert rb.run_component(Motor, ["motor", "--ros-args", "-r", "__ns:=/hubbeam"]) == 0
    assert [p.topic_name for p in fake_rclpy.node.publishers] == ["/hubbeam/motor/cmd"]
