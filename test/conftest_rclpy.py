"""Shared support of the rclpy binding tests (test_rclpy_real.py, test_ros_without_rclpy.py).

Not a ``conftest.py`` (the project's own is elsewhere): test modules import
what they need from here, the ``toy_config`` fixture included::

    from conftest_rclpy import Toy, toy_config  # noqa: F401  (fixture)

Holds: a typestore (ROS 2 Jazzy + std_srvs/Trigger, independent of the
package's own, so these tests exercise the binding alone), the toy component
the tests run (a timer publisher, a subscriber that echoes, a service,
parameters with ranges, a one-sided bound and a read-only one), and a
field-by-field equality for rosbags messages (numpy fields included).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from hubbeam_ros.nodes.base import (
    QOS_LATCHED,
    QOS_RELIABLE,
    QOS_SENSOR,
    NodeComponent,
    ParameterError,
    ParamSpec,
    Port,
    ServicePort,
)

REAL_RCLPY_REASON = ("rclpy (ROS 2 Jazzy) not importable here: `make test` sources the ROS 2 core "
                     "(../shared/ros2-jazzy or /opt/ros/jazzy) where one exists")
NS = 1_000_000_000


def make_typestore():
    """ROS 2 Jazzy types plus std_srvs/srv/Trigger's halves (as messages.py registers them)."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    req = get_types_from_msg("", "std_srvs/msg/Trigger_Request")["std_srvs/msg/Trigger_Request"]
    if not req[1]:  # rosidl's placeholder member of an empty structure
        req = (req[0], [("structure_needs_at_least_one_member", (1, ("uint8", 0)))])
    types["std_srvs/srv/Trigger_Request"] = req
    res = get_types_from_msg("bool success\nstring message", "std_srvs/msg/Trigger_Response")
    types["std_srvs/srv/Trigger_Response"] = res["std_srvs/msg/Trigger_Response"]
    ts.register(types)
    return ts


TS = make_typestore()
T = TS.types
JointState = T["sensor_msgs/msg/JointState"]
Header = T["std_msgs/msg/Header"]
Time = T["builtin_interfaces/msg/Time"]
Float64 = T["std_msgs/msg/Float64"]
String = T["std_msgs/msg/String"]
TriggerResponse = T["std_srvs/srv/Trigger_Response"]
TriggerRequest = T["std_srvs/srv/Trigger_Request"]


def stamp(ns: int) -> Any:
    sec, nanosec = divmod(int(ns), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


class Toy(NodeComponent):
    """A node with one of everything the binding wires."""

    node_name = "toy"
    publishes = (
        Port("joint", "sensor_msgs/msg/JointState", QOS_SENSOR),
        Port("echo", "std_msgs/msg/Float64", QOS_RELIABLE),
        Port("/toy_status", "std_msgs/msg/String", QOS_LATCHED),
    )
    subscribes = (Port("cmd", "std_msgs/msg/Float64", QOS_RELIABLE),)
    services = (ServicePort("reset", "std_srvs/srv/Trigger"),)
    parameters = (
        ParamSpec("period", "float", "timer period", low=0.001, high=1.0, unit="s"),
        ParamSpec("gain", "float", "echo gain", low=0.0, high=10.0, unit="V/rad"),
        ParamSpec("count", "int", "samples per tick", low=1, high=100),
        ParamSpec("frame", "str", "frame id of the joint state", read_only=True),
        ParamSpec("enabled", "bool", "publish joint states"),
        ParamSpec("weights", "float_array", "per-channel weights", low=0.0),
        ParamSpec("offset", "float", "angle offset", low=-1.0, unit="rad"),
    )
    period_param = "period"

    def __init__(self, overrides=None):
        super().__init__(overrides)
        self.ticks: list[int] = []
        self.received: list[tuple[str, float, int]] = []
        self.changed: list[dict[str, Any]] = []
        self.resets = 0

    def validate(self, params):
        if params["gain"] > 5.0 and params["count"] > 50:
            raise ParameterError("gain above 5 needs count <= 50")

    def on_timer(self, now):
        self.ticks.append(now)
        if not self.params["enabled"]:
            return []
        js = JointState(
            header=Header(stamp=stamp(now), frame_id=self.params["frame"]),
            name=["hub"],
            position=np.array([0.25 * len(self.ticks)]),
            velocity=np.array([], dtype=np.float64),
            effort=np.array([], dtype=np.float64),
        )
        out = [("joint", js)]
        if len(self.ticks) == 1:
            out.append(("/toy_status", String(data="first tick")))
        return out

    def on_message(self, topic, msg, now):
        self.received.append((topic, msg.data, now))
        return [("echo", Float64(data=self.params["gain"] * msg.data))]

    def on_service(self, name, request, now):
        self.resets += 1
        return TriggerResponse(success=True, message=f"{name} {self.resets}")

    def on_parameters(self, changed):
        self.changed.append(dict(changed))


def message_samples() -> dict[str, Any]:
    """One message per field kind the converter handles (by msgtype), all in :data:`TS`."""
    KeyValue = TS.types["diagnostic_msgs/msg/KeyValue"]
    DiagnosticStatus = TS.types["diagnostic_msgs/msg/DiagnosticStatus"]
    Quaternion = TS.types["geometry_msgs/msg/Quaternion"]
    Vector3 = TS.types["geometry_msgs/msg/Vector3"]
    cov = np.arange(9, dtype=np.float64)
    return {
        "sensor_msgs/msg/JointState": JointState(
            Header(stamp(3 * NS + 9), "hub"), ["hub", "b"], np.array([0.1, -0.2]),
            np.array([], dtype=np.float64), np.array([1e-9, math.inf]),
        ),
        "sensor_msgs/msg/Imu": TS.types["sensor_msgs/msg/Imu"](
            Header(stamp(1), "imu"), Quaternion(0.0, 0.0, 0.0, 1.0), cov, Vector3(1.0, 2.0, 3.0),
            -cov, Vector3(0.0, 0.0, -9.81), cov * 2,
        ),
        "rcl_interfaces/msg/ParameterValue": TS.types["rcl_interfaces/msg/ParameterValue"](
            8, True, -(2**62), 0.5, "s", np.array([1, -2, 127], dtype=np.int8),
            np.array([True, False]), np.array([2**40, -1], dtype=np.int64),
            np.array([1.5, math.nan]), ["a", "β"],
        ),
        "diagnostic_msgs/msg/DiagnosticArray": TS.types["diagnostic_msgs/msg/DiagnosticArray"](
            Header(stamp(2), ""),
            [DiagnosticStatus(2, "motor", "hot", "amp0", [KeyValue("t", "80"), KeyValue("v", "12")]),
             DiagnosticStatus(0, "psd", "ok", "", [])],
        ),
        "sensor_msgs/msg/CompressedImage": TS.types["sensor_msgs/msg/CompressedImage"](
            Header(stamp(4), "cam"), "png", np.array([0, 255, 7], dtype=np.uint8)
        ),
        "std_msgs/msg/Char": TS.types["std_msgs/msg/Char"](65),
        "std_msgs/msg/Byte": TS.types["std_msgs/msg/Byte"](7),
        "std_srvs/srv/Trigger_Request": TriggerRequest(0),
        "std_srvs/srv/Trigger_Response": TriggerResponse(True, "done"),
        "builtin_interfaces/msg/Time": stamp(5 * NS + 1),
    }


#: The toy's parameter file, config/toy.yaml in the directory of ``toy_config``.
TOY_YAML = """\
/**/toy:
  ros__parameters:
    period: 0.01
    gain: 1.5
    count: 3
    frame: hub
    enabled: true
    weights: [1.0, 2.0]
    offset: 0.0
"""
TOY_DEFAULTS = {
    "period": 0.01, "gain": 1.5, "count": 3, "frame": "hub", "enabled": True,
    "weights": [1.0, 2.0], "offset": 0.0,
}


@pytest.fixture
def toy_config(tmp_path, monkeypatch):
    """A config directory (``HUBBEAM_CONFIG``) holding the toy's parameter file."""
    cfg = tmp_path / "config"
    cfg.mkdir()
    (cfg / "toy.yaml").write_text(TOY_YAML)
    monkeypatch.setenv("HUBBEAM_CONFIG", str(cfg))
    return cfg


def assert_msg_equal(a: Any, b: Any, path: str = "msg") -> None:
    """Field-by-field equality of two rosbags messages (numpy arrays by value and dtype)."""
    assert type(a).__name__ == type(b).__name__, f"{path}: {type(a).__name__} != {type(b).__name__}"
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            assert_msg_equal(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype, f"{path}: dtype {a.dtype} != {b.dtype}"
        np.testing.assert_array_equal(a, b, err_msg=path)
    elif isinstance(a, list):
        assert len(a) == len(b), f"{path}: length {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b)):
            assert_msg_equal(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), f"{path}: {a!r} != {b!r}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"

