"""The rclpy binding against real rclpy (ROS 2 Jazzy): the bench side of test_rclpy_binding.py.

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
    NS,
    TOY_DEFAULTS,
    TS,
    Toy,
    assert_msg_equal,
    message_samples,
    toy_config,
)
from hubbeam_ros.runtime import rclpy_binding as rb  # noqa: E402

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
