"""Every node of the graph under the signature-faithful fake rclpy, through its entry point.

Each node of :data:`hubbeam_ros.nodes.graph.GRAPH` is started the way
``ros2 launch`` starts it: its module's ``main(args)`` (which calls
``run_component(<ComponentClass>, args)``) with ``--ros-args -r
__ns:=/hubbeam --params-file <share>/hubbeam_ros/config/<node>.yaml``, the
installed copy of ``config/`` (``HUBBEAM_CONFIG``), the package's own
typestore, and rclpy replaced by ``test/fake_rclpy.py`` (every call bound
against rclpy 7.1.3's recorded signature; a call Jazzy does not accept
raises). Each node runs once per module (the controllers take seconds to
design); the script inside ``spin()`` records what the node created, drives
a short exchange, tries run-time parameter changes and shuts down, and the
tests below check one aspect each.
"""

from __future__ import annotations

import importlib
import json
import math
import shutil
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import pytest

import fake_rclpy as fr
from hubbeam_ros import launch_support
from hubbeam_ros.nodes.base import QOS_LATCHED, QOS_RELIABLE, QOS_SENSOR
from hubbeam_ros.nodes.graph import GRAPH, component_class
from hubbeam_ros.parameters import load_param_file
from hubbeam_ros.nodes import messages as M
from hubbeam_ros.runtime import rclpy_binding as rb

if fr.FAKE is None:  # pragma: no cover - the record lives in ../shared
    pytest.skip(f"no rclpy signature record at {fr.API_PATH}", allow_module_level=True)

NS = 1_000_000_000
ROOT = Path(__file__).resolve().parents[1]
NAMESPACE = "/hubbeam"
API = json.loads(fr.API_PATH.read_text(encoding="utf-8"))
NODE_NAMES = [n.name for n in GRAPH]

# -- what each node must offer -----------------------------------------------------

S, R, L = QOS_SENSOR, QOS_RELIABLE, QOS_LATCHED
#: (history, depth, reliability, durability) of each QoS name under rclpy.
QOS = {
    S: ("KEEP_LAST", 5, "BEST_EFFORT", "VOLATILE"),  # rclpy.qos.qos_profile_sensor_data
    R: ("KEEP_LAST", 10, "RELIABLE", "VOLATILE"),
    L: ("KEEP_LAST", 1, "RELIABLE", "TRANSIENT_LOCAL"),
}
#: The topics whose ports must use the sensor-data QoS, wherever they appear.
SENSOR_TOPICS = {"/hubbeam/encoder", "/hubbeam/strain", "/hubbeam/psd", "/hubbeam/plant/truth"}

EXPECTED: dict[str, dict[str, Any]] = {
    "plant_sim": {
        "pubs": {"/hubbeam/plant/truth": (M.PLANT_TRUTH, S)},
        "subs": {"/hubbeam/motor/cmd": (M.MOTOR_COMMAND, R)},
        "timers": [1_000_000],  # rig.dt: 1 kHz
    },
    "encoder_driver": {
        "pubs": {"/hubbeam/encoder": (M.JOINT_STATE, S)},
        "subs": {"/hubbeam/plant/truth": (M.PLANT_TRUTH, S)},
    },
    "strain_driver": {
        "pubs": {"/hubbeam/strain": (M.STRAIN_GAUGES, S)},
        "subs": {"/hubbeam/plant/truth": (M.PLANT_TRUTH, S)},
    },
    "psd_driver": {
        "pubs": {"/hubbeam/psd": (M.PSD_SPOT, S)},
        "subs": {"/hubbeam/plant/truth": (M.PLANT_TRUTH, S)},
    },
    "coarse_controller": {
        "pubs": {"/hubbeam/coarse/cmd": (M.STAGE_COMMAND, R)},
        "subs": {
            "/hubbeam/encoder": (M.JOINT_STATE, S), "/hubbeam/strain": (M.STRAIN_GAUGES, S),
            "/hubbeam/pointing/stage_request": (M.STAGE_REQUEST, R), "/hubbeam/motor/cmd": (M.MOTOR_COMMAND, R),
        },
    },
    "fine_controller": {
        "pubs": {"/hubbeam/fine/cmd": (M.STAGE_COMMAND, R)},
        "subs": {
            "/hubbeam/psd": (M.PSD_SPOT, S), "/hubbeam/encoder": (M.JOINT_STATE, S),
            "/hubbeam/pointing/stage_request": (M.STAGE_REQUEST, R), "/hubbeam/motor/cmd": (M.MOTOR_COMMAND, R),
        },
    },
    "supervisor": {
        "pubs": {
            "/hubbeam/pointing/stage_request": (M.STAGE_REQUEST, R), "/hubbeam/motor/cmd": (M.MOTOR_COMMAND, R),
            "/hubbeam/pointing/status": (M.POINTING_STATUS, L), "/diagnostics": (M.DIAGNOSTIC_ARRAY, R),
        },
        "subs": {
            "/hubbeam/encoder": (M.JOINT_STATE, S), "/hubbeam/strain": (M.STRAIN_GAUGES, S),
            "/hubbeam/psd": (M.PSD_SPOT, S), "/hubbeam/coarse/cmd": (M.STAGE_COMMAND, R),
            "/hubbeam/fine/cmd": (M.STAGE_COMMAND, R),
        },
        "services": {
            "/hubbeam/point": "hubbeam_msgs/srv/Point",
            "/hubbeam/stop": "std_srvs/srv/Trigger",
            "/hubbeam/reset_fault": "std_srvs/srv/Trigger",
        },
    },
    "rig_tf_publisher": {
        "pubs": {"/tf": (M.TF_MESSAGE, R)},
        "subs": {"/hubbeam/strain": (M.STRAIN_GAUGES, S)},
        "timers": [20_000_000],  # publish_period 0.02 s in config/rig_tf_publisher.yaml
    },
}

#: ParamSpec.type -> rcl_interfaces/msg/ParameterType
PARAM_TYPE = {"bool": 1, "int": 2, "float": 3, "str": 4, "float_array": 8}


# -- running one node ----------------------------------------------------------------


@dataclass
class NodeRun:
    """What one node did under the fake, recorded inside its spin."""

    name: str
    rc: int | None = None
    entry: list[tuple[type, list[str]]] = field(default_factory=list)  # run_component(cls, args) calls
    args: list[str] = field(default_factory=list)
    params_file: str = ""
    calls: list[fr.Call] = field(default_factory=list)
    startup: list[str] = field(default_factory=list)  # names of the calls made before spin ran the script
    logs: list[tuple[str, str, str]] = field(default_factory=list)
    fqn: str = ""
    destroyed: bool = False
    context_ok: bool = True
    pubs: dict[str, tuple[str, tuple]] = field(default_factory=dict)  # resolved -> (msgtype, qos)
    subs: dict[str, tuple[str, tuple]] = field(default_factory=dict)
    services: dict[str, str] = field(default_factory=dict)  # resolved -> srvtype
    timers: list[tuple[int, bool]] = field(default_factory=list)  # (period ns, on the node clock)
    sensor_data_qos: tuple = ()
    descriptors: dict[str, Any] = field(default_factory=dict)
    values: dict[str, Any] = field(default_factory=dict)
    exchange: dict[str, Any] = field(default_factory=dict)
    changes: dict[str, Any] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)  # phase -> formatted exception
    crash: BaseException | None = None


def _type_name(cls: type, kind: str) -> str:
    """'pkg/msg/Name' of a (fake) rosidl class, from its module (pkg.msg._name) and name."""
    pkg, mkind, _ = cls.__module__.split(".")
    assert mkind == kind, cls
    return f"{pkg}/{kind}/{cls.__qualname__}"


def _qos_tuple(q: Any) -> tuple:
    return (q.history.name, q.depth, q.reliability.name, q.durability.name)


def _ros_stamp(ns: int) -> Any:
    from builtin_interfaces.msg import Time

    sec, nanosec = divmod(ns, NS)
    return Time(sec=sec, nanosec=nanosec)


def _header(ns: int, frame_id: str = "") -> Any:
    from std_msgs.msg import Header

    return Header(stamp=_ros_stamp(ns), frame_id=frame_id)


def _stamp_ns(msg: Any) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def _published(node: Any, topic: str) -> list[Any]:
    return list(node.fake_publisher(topic).fake_published)


def _set(node: Any, name: str, value: Any) -> Any:
    from rclpy.parameter import Parameter

    (result,) = node.set_parameters([Parameter(name, value=value)])
    return result


def _record(fake: fr.FakeRclpy, run: NodeRun) -> None:
    node = fake.node
    run.fqn = node.get_fully_qualified_name()
    for p in node.publishers:
        run.pubs[p.topic_name] = (_type_name(p.msg_type, "msg"), _qos_tuple(p.qos_profile))
    for s in node.subscriptions:
        run.subs[s.topic_name] = (_type_name(s.msg_type, "msg"), _qos_tuple(s.qos_profile))
    for s in node.services:
        run.services[s.service_name] = _type_name(s.srv_type, "srv")
    run.timers = [(t.timer_period_ns, t.clock is node.get_clock()) for t in node.fake_timers]
    import rclpy.qos

    run.sensor_data_qos = _qos_tuple(rclpy.qos.qos_profile_sensor_data)
    for spec in component_class(_graph_node(run.name)).parameters:
        run.descriptors[spec.name] = node.describe_parameter(spec.name)
        run.values[spec.name] = node.get_parameter(spec.name).value


def _graph_node(name: str) -> Any:
    return next(n for n in GRAPH if n.name == name)


def _phase(run: NodeRun, phase: str, fn: Callable[[], None]) -> None:
    """Run one part of the script; keep its failure for the test that checks that part."""
    try:
        fn()
    except Exception:  # noqa: BLE001 - reported by the test of this phase
        run.errors[phase] = traceback.format_exc()


def _run_node(name: str, config: Path) -> NodeRun:
    run = NodeRun(name)
    gnode = _graph_node(name)
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("HUBBEAM_CONFIG", str(config))
        fake = fr.FakeRclpy()
        fake.add_types(M.typestore())
        fake.install(mp)
        (launch,) = [n for n in launch_support.graph_nodes(simulated=True) if n.name == name]
        (run.params_file,) = launch.parameters  # what the launch files hand to --params-file
        run.args = [launch.executable, "--ros-args", "-r", f"__ns:={NAMESPACE}", "--params-file", run.params_file]

        real_run_component = rb.run_component

        def spy(component_cls, args=None, **kwargs):
            run.entry.append((component_cls, list(args or ())))
            return real_run_component(component_cls, args, **kwargs)

        mp.setattr(rb, "run_component", spy)

        def script(f: fr.FakeRclpy) -> None:
            run.startup = [c.name for c in f.calls]
            _phase(run, "record", lambda: _record(f, run))
            exchange = EXCHANGES.get(name)
            if exchange is not None:
                _phase(run, "exchange", lambda: exchange(f, f.node, run.exchange))
            _phase(run, "changes", lambda: _parameter_changes(f, f.node, run))
            f.shutdown_externally()

        fake.script = script
        try:
            run.rc = importlib.import_module(gnode.module).main(run.args)
        except BaseException as exc:  # noqa: BLE001 - every test of this node reports it
            run.crash = exc
        run.calls = list(fake.calls)
        run.logs = list(fake.logs)
        run.destroyed = bool(fake.nodes) and fake.node.fake_destroyed
        run.context_ok = fake.context_ok
    return run


@pytest.fixture(scope="module")
def installed_config(tmp_path_factory):
    """config/*.yaml copied to <prefix>/share/hubbeam_ros/config, as colcon installs them."""
    share = tmp_path_factory.mktemp("install") / "share" / "hubbeam_ros" / "config"
    share.mkdir(parents=True)
    for f in sorted((ROOT / "config").glob("*.yaml")):
        shutil.copy(f, share / f.name)
    return share


@pytest.fixture(scope="module")
def node_run(installed_config):
    """``node_run(name)``: the node's one run (made on first use)."""
    cache: dict[str, NodeRun] = {}

    def get(name: str, phase: str | None = None) -> NodeRun:
        if name not in cache:
            cache[name] = _run_node(name, installed_config)
        run = cache[name]
        if run.crash is not None:
            raise AssertionError(f"{name} did not run to a clean stop") from run.crash
        for p in ("record", phase):
            if p in run.errors:
                pytest.fail(f"{name}, script phase '{p}':\n{run.errors[p]}")
        return run

    return get


# -- per-node exchanges (run inside spin) -------------------------------------------

T0 = 1_000 * NS + 250_000  # a wall time with a non-zero nanosecond part
ENCODER_COUNT = 2 * math.pi / 86400  # rad per count (config/rig.yaml)


def _plant_truth(ns: int, **values: Any) -> Any:
    from hubbeam_msgs.msg import PlantTruth

    base = dict(hub_angle=0.3, hub_rate=0.0, strain_a=0.0, strain_b=0.0, spot_x=0.0, spot_y=0.0, hub_stuck=True)
    base.update(values)
    return PlantTruth(header=_header(ns), **base)


def _joint_state(ns: int, angle: float) -> Any:
    from sensor_msgs.msg import JointState

    return JointState(header=_header(ns, "hub"), name=["hub"], position=[angle])


def _strain(ns: int, a: float, b: float) -> Any:
    from hubbeam_msgs.msg import StrainGauges

    return StrainGauges(header=_header(ns, "hub"), strain_a=a, strain_b=b)


def _psd(ns: int, x: float, in_range: bool) -> Any:
    from hubbeam_msgs.msg import PsdSpot

    y = 0.0 if in_range else math.nan
    return PsdSpot(header=_header(ns, "psd"), x=x if in_range else math.nan, y=y, in_range=in_range)


def _stage_cmd(ns: int, u: float, stage: str, mode: str) -> Any:
    from hubbeam_msgs.msg import StageCommand

    return StageCommand(header=_header(ns), voltage=u, stage=stage, mode=mode)


def _exchange_plant_sim(fake, node, ex):
    from hubbeam_msgs.msg import MotorCommand, PlantTruth

    (timer,) = node.fake_timers
    fake.wall_time_ns = T0
    timer.fake_fire()
    node.fake_subscription("/hubbeam/motor/cmd").fake_deliver(
        MotorCommand(header=_header(T0), voltage=2.0))
    fake.wall_time_ns = T0 + 1_000_000
    timer.fake_fire()
    out = _published(node, "/hubbeam/plant/truth")
    assert len(out) == 2 and all(isinstance(m, PlantTruth) for m in out), out
    first, second = out
    assert [_stamp_ns(m) for m in out] == [T0, T0 + 1_000_000]  # stamped by the node clock
    assert first.hub_angle == 0.3 and first.hub_rate == 0.0  # initial_angle of plant_sim.yaml, at rest
    assert all(math.isfinite(getattr(m, f)) for m in out for f in ("hub_angle", "strain_a", "spot_x"))
    assert isinstance(first.hub_stuck, bool)


def _exchange_encoder_driver(fake, node, ex):
    from sensor_msgs.msg import JointState

    node.fake_subscription("/hubbeam/plant/truth").fake_deliver(_plant_truth(T0, hub_angle=0.3))
    (js,) = _published(node, "/hubbeam/encoder")
    assert isinstance(js, JointState)
    assert js.name == ["hub"] and js.header.frame_id == "hub" and _stamp_ns(js) == T0  # the truth's stamp
    assert js.position.typecode == "d" and len(js.position) == 1
    assert abs(js.position[0] - 0.3) <= ENCODER_COUNT and js.position[0] != 0.3  # counted: 15 arcsec steps
    assert len(js.velocity) == 0 and len(js.effort) == 0


def _exchange_strain_driver(fake, node, ex):
    from hubbeam_msgs.msg import StrainGauges

    node.fake_subscription("/hubbeam/plant/truth").fake_deliver(_plant_truth(T0, strain_a=1e-5, strain_b=-2e-5))
    (sg,) = _published(node, "/hubbeam/strain")
    assert isinstance(sg, StrainGauges) and _stamp_ns(sg) == T0
    lsb = 400e-6 / 4096  # 12 bits over +/-200 microstrain
    assert abs(sg.strain_a - 1e-5) < 6 * lsb and abs(sg.strain_b + 2e-5) < 6 * lsb


def _exchange_psd_driver(fake, node, ex):
    from hubbeam_msgs.msg import PsdSpot

    sub = node.fake_subscription("/hubbeam/plant/truth")
    sub.fake_deliver(_plant_truth(T0, spot_x=1e-3, spot_y=0.0))
    sub.fake_deliver(_plant_truth(T0 + 1_000_000, spot_x=0.05, spot_y=0.0))  # outside the 10 mm radius
    inside, outside = _published(node, "/hubbeam/psd")
    assert isinstance(inside, PsdSpot) and inside.header.frame_id == "psd"
    assert inside.in_range is True and abs(inside.x - 1e-3) < 5e-5 and abs(inside.y) < 5e-5
    assert outside.in_range is False and math.isnan(outside.x) and math.isnan(outside.y)


def _exchange_coarse_controller(fake, node, ex):
    from hubbeam_msgs.msg import StageCommand, StageRequest

    enc, strain = node.fake_subscription("/hubbeam/encoder"), node.fake_subscription("/hubbeam/strain")
    enc.fake_deliver(_joint_state(T0, 0.3))
    assert _published(node, "/hubbeam/coarse/cmd") == []  # waits for the strain of the same sample
    strain.fake_deliver(_strain(T0, 0.0, 0.0))
    node.fake_subscription("/hubbeam/pointing/stage_request").fake_deliver(StageRequest(
        header=_header(T0), action="start", stage="coarse", reason="test", hub_angle=0.3,
        u_applied=0.0, target_x=0.0, target_angle=0.0))
    node.fake_subscription("/hubbeam/motor/cmd").fake_deliver(_motor(T0, 0.0))
    t1 = T0 + 1_000_000
    enc.fake_deliver(_joint_state(t1, 0.3))
    strain.fake_deliver(_strain(t1, 0.0, 0.0))
    idle, slew = _published(node, "/hubbeam/coarse/cmd")
    assert isinstance(idle, StageCommand) and idle.stage == "coarse"
    assert (idle.mode, idle.voltage, _stamp_ns(idle)) == ("idle", 0.0, T0)
    assert slew.mode == "slew" and _stamp_ns(slew) == t1 and math.isfinite(slew.voltage)


def _motor(ns: int, u: float) -> Any:
    from hubbeam_msgs.msg import MotorCommand

    return MotorCommand(header=_header(ns), voltage=u)


def _exchange_fine_controller(fake, node, ex):
    from hubbeam_msgs.msg import StageCommand

    node.fake_subscription("/hubbeam/psd").fake_deliver(_psd(T0, 1e-3, True))
    node.fake_subscription("/hubbeam/encoder").fake_deliver(_joint_state(T0, 0.3))
    (cmd,) = _published(node, "/hubbeam/fine/cmd")
    assert isinstance(cmd, StageCommand) and cmd.stage == "fine" and _stamp_ns(cmd) == T0
    assert cmd.mode and math.isfinite(cmd.voltage)


def _supervisor_sample(node, ns: int) -> None:
    node.fake_subscription("/hubbeam/encoder").fake_deliver(_joint_state(ns, 0.3))
    node.fake_subscription("/hubbeam/strain").fake_deliver(_strain(ns, 0.0, 0.0))
    node.fake_subscription("/hubbeam/psd").fake_deliver(_psd(ns, 0.0, False))
    node.fake_subscription("/hubbeam/coarse/cmd").fake_deliver(_stage_cmd(ns, 0.5, "coarse", "idle"))
    node.fake_subscription("/hubbeam/fine/cmd").fake_deliver(_stage_cmd(ns, 0.0, "fine", "idle"))


def _exchange_supervisor(fake, node, ex):
    from hubbeam_msgs.msg import MotorCommand, PointingStatus, StageRequest
    from hubbeam_msgs.srv import Point
    from std_srvs.srv import Trigger

    # one sample of each input: the first sample starts the coarse stage (autostart: true)
    _supervisor_sample(node, T0)
    (cmd,) = _published(node, "/hubbeam/motor/cmd")
    assert isinstance(cmd, MotorCommand) and _stamp_ns(cmd) == T0 and cmd.voltage == 0.0
    (rq,) = _published(node, "/hubbeam/pointing/stage_request")
    assert isinstance(rq, StageRequest) and _stamp_ns(rq) == T0
    assert (rq.action, rq.stage, rq.reason, rq.hub_angle) == ("start", "coarse", "autostart", 0.3)
    (status,) = _published(node, "/hubbeam/pointing/status")  # at the phase change
    assert isinstance(status, PointingStatus) and status.phase == "coarse" and status.active_stage == "coarse"
    assert len(_published(node, "/diagnostics")) == 1  # the first sample reports health

    # the services, through the fake's executor path (callback(request, Response()))
    point = node.fake_service("/hubbeam/point")
    good = point.fake_call(Point.Request(target_x=1e-3))
    bad = point.fake_call(Point.Request(target_x=1.0))
    reset = node.fake_service("/hubbeam/reset_fault").fake_call(Trigger.Request())
    stop = node.fake_service("/hubbeam/stop").fake_call(Trigger.Request())
    assert isinstance(good, Point.Response) and isinstance(stop, Trigger.Response)
    assert (good.accepted, good.message) == (True, "pointing at x = 0.001 m")
    assert bad.accepted is False and "within" in bad.message
    assert reset.success is False and "not in fault" in reset.message
    assert stop.success is True and "IDLE" in stop.message

    # the stop takes effect at the next sample: stop request, 0 V, status idle
    t1 = T0 + 1_000_000
    _supervisor_sample(node, t1)
    cmds = _published(node, "/hubbeam/motor/cmd")
    assert len(cmds) == 2 and _stamp_ns(cmds[1]) == t1 and cmds[1].voltage == 0.0
    rqs = _published(node, "/hubbeam/pointing/stage_request")
    assert [(r.action, r.stage) for r in rqs[1:]] == [("stop", "coarse")]
    assert _published(node, "/hubbeam/pointing/status")[-1].phase == "idle"


def _exchange_rig_tf_publisher(fake, node, ex):
    from tf2_msgs.msg import TFMessage

    (timer,) = node.fake_timers
    fake.wall_time_ns = T0
    timer.fake_fire()
    node.fake_subscription("/hubbeam/strain").fake_deliver(_strain(T0, 1e-5, 1e-5))
    fake.wall_time_ns = T0 + 20_000_000
    timer.fake_fire()
    rest, bent = _published(node, "/tf")
    assert isinstance(bent, TFMessage)
    frames = [(t.header.frame_id, t.child_frame_id) for t in bent.transforms]
    assert frames == [("beam_a", "beam_a_tip"), ("beam_b", "beam_b_tip"), ("beam_a", "laser_beam")]
    assert [_stamp_ns(t) for t in bent.transforms] == [T0 + 20_000_000] * 3
    assert all(t.transform.translation.y == 0.0 for t in rest.transforms)  # no strain yet: straight
    ya, yb = (t.transform.translation.y for t in bent.transforms[:2])
    assert ya != 0.0 and yb == -ya  # beam B's clamp frame points the other way (see the node)


EXCHANGES: dict[str, Callable[[Any, Any, dict], None]] = {
    "plant_sim": _exchange_plant_sim,
    "encoder_driver": _exchange_encoder_driver,
    "strain_driver": _exchange_strain_driver,
    "psd_driver": _exchange_psd_driver,
    "coarse_controller": _exchange_coarse_controller,
    "fine_controller": _exchange_fine_controller,
    "supervisor": _exchange_supervisor,
    "rig_tf_publisher": _exchange_rig_tf_publisher,
}


# -- run-time parameter changes (run inside spin, after the exchange) -----------------


def _parameter_changes(fake, node, run: NodeRun) -> None:
    """Refused changes of every kind the node has; a few accepted ones where cheap.

    The controllers' accepted changes rebuild the design (seconds): not tried here.
    """
    specs = component_class(_graph_node(run.name)).parameters
    tried: dict[str, tuple[str, Any, Any, Any]] = {}  # label -> (name, value, result, value after)

    def attempt(label: str, name: str, value: Any) -> None:
        result = _set(node, name, value)
        tried[label] = (name, value, result, node.get_parameter(name).value)

    read_only = [s for s in specs if s.read_only]
    if read_only:
        s = read_only[0]
        cur = node.get_parameter(s.name).value
        new = {"str": lambda v: v + "_x", "int": lambda v: v + 1, "float": lambda v: v + 0.01,
               "bool": lambda v: not v}[s.type](cur)
        attempt("read_only", s.name, new)
    ranged = [s for s in specs if not s.read_only and s.low is not None and s.high is not None
              and s.type in ("int", "float")]
    if ranged:
        s = ranged[0]
        attempt("out_of_range", s.name, int(s.high) + 1 if s.type == "int" else s.high + max(abs(s.high), 1.0))
    floats = [s for s in specs if not s.read_only and s.type == "float"]
    if floats:
        attempt("wrong_type", floats[0].name, 1)  # an int for a float: ROS typing is strict
    if run.name == "fine_controller":  # an element bound rclpy cannot state: the component refuses it
        attempt("component", "stiffness_limits", [0.001, 4.0])
    if run.name == "supervisor":
        attempt("accepted", "status_decimation", 5)
    if run.name == "rig_tf_publisher":
        attempt("accepted", "publish_period", 0.05)
        run.changes["timer_ns"] = node.fake_timers[0].timer_period_ns
    run.changes["tried"] = tried


# -- the tests ---------------------------------------------------------------------------


def test_the_table_covers_the_graph():
    assert set(EXPECTED) == set(NODE_NAMES) == set(EXCHANGES)


@pytest.mark.parametrize("name", NODE_NAMES)
def test_entry_point_runs_the_component_and_stops_cleanly(node_run, name):
    run = node_run(name)
    assert run.entry == [(component_class(_graph_node(name)), run.args)]  # main(args) -> run_component
    assert Path(run.params_file).parent.parts[-3:] == ("share", "hubbeam_ros", "config")
    assert Path(run.params_file).name == f"{name}.yaml"
    assert run.rc == 0 and run.destroyed and not run.context_ok
    assert run.fqn == f"{NAMESPACE}/{name}"
    assert not [m for _, level, m in run.logs if level in ("error", "fatal", "warning")], run.logs
    assert any(level == "info" and run.fqn in m for _, level, m in run.logs)


def _api_params(qualname: str) -> list[dict[str, Any]]:
    mods = API["modules"]
    mod = max((m for m in mods if qualname.startswith(m + ".")), key=len)
    rest = qualname[len(mod) + 1:].split(".")
    if len(rest) == 1:
        return mods[mod]["functions"][rest[0]]["params"]
    cls, meth = rest
    return mods[mod]["classes"][cls]["methods"][meth]["params"]


@pytest.mark.parametrize("name", NODE_NAMES)
def test_every_rclpy_call_is_one_jazzy_accepts(node_run, name):
    run = node_run(name)
    assert run.calls
    for call in run.calls:  # the fake already bound each one; checked again from api.json here
        params = _api_params(call.name)
        names = {p["name"] for p in params}
        required = {p["name"] for p in params if "default" not in p and p["name"] not in ("self", "cls")
                    and p["kind"] not in ("var_positional", "var_keyword")}
        assert set(call.arguments) <= names, call
        assert required <= set(call.arguments), call
    used = set(run.startup)
    for needed in ("rclpy.init", "rclpy.node.Node.__init__", "rclpy.node.Node.declare_parameter",
                   "rclpy.node.Node.create_publisher", "rclpy.node.Node.create_subscription",
                   "rclpy.node.Node.add_on_set_parameters_callback"):
        assert needed in used, (needed, sorted(used))
    assert [c.name for c in run.calls if c.name.endswith("try_shutdown")] == ["rclpy.utilities.try_shutdown"]
    assert any(c.name == "rclpy.node.Node.destroy_node" for c in run.calls)


@pytest.mark.parametrize("name", NODE_NAMES)
def test_every_paramspec_is_declared_with_its_descriptor(node_run, name, installed_config):
    run = node_run(name)
    specs = component_class(_graph_node(name)).parameters
    declared = [c for c in run.calls if c.name == "rclpy.node.Node.declare_parameter"]
    assert [c.arguments["name"] for c in declared] == [s.name for s in specs]
    from_file = load_param_file(installed_config / f"{name}.yaml", name)
    for spec in specs:
        d = run.descriptors[spec.name]
        assert d.name == spec.name
        assert d.description.startswith(spec.description), (spec.name, d.description)
        if spec.unit:
            assert d.description.endswith(f"[{spec.unit}]"), (spec.name, d.description)
        assert d.read_only is spec.read_only, spec.name
        assert d.type == PARAM_TYPE[spec.type] and not d.dynamic_typing, spec.name
        both = spec.low is not None and spec.high is not None
        if spec.type == "float" and both:
            (r,) = d.floating_point_range
            assert (r.from_value, r.to_value, r.step) == (spec.low, spec.high, 0.0), spec.name
            assert not d.integer_range and d.additional_constraints == ""
        elif spec.type == "int" and both:
            (r,) = d.integer_range
            assert (r.from_value, r.to_value, r.step) == (math.ceil(spec.low), math.floor(spec.high), 1)
            assert not d.floating_point_range and d.additional_constraints == ""
        elif spec.low is not None or spec.high is not None:  # one-sided, or a bound on elements
            assert not d.floating_point_range and not d.integer_range
            bound = spec.low if spec.low is not None else spec.high
            assert str(bound) in d.additional_constraints, (spec.name, d.additional_constraints)
        else:
            assert not d.floating_point_range and not d.integer_range and d.additional_constraints == ""
        value = run.values[spec.name]  # the --params-file value, strictly typed
        want = spec.check(from_file[spec.name])
        assert (list(value) if spec.type == "float_array" else value) == want, spec.name
        if spec.type in ("int", "float", "bool", "str"):
            assert type(value) is type(want), (spec.name, value)


@pytest.mark.parametrize("name", NODE_NAMES)
def test_topics_resolve_under_the_namespace_with_their_qos(node_run, name):
    run = node_run(name)
    cls = component_class(_graph_node(name))
    want = EXPECTED[name]
    for kind, ports, got in (("pubs", cls.publishes, run.pubs), ("subs", cls.subscribes, run.subs)):
        assert {t: (mt, QOS[q]) for t, (mt, q) in want[kind].items()} == got, kind
        for port in ports:  # relative ports under /hubbeam, absolute ones where they are
            resolved = port.topic if port.topic.startswith("/") else f"{NAMESPACE}/{port.topic}"
            assert resolved in got and got[resolved][1] == QOS[port.qos], (kind, port)
    for what, ports in (("create_publisher", cls.publishes), ("create_subscription", cls.subscribes)):
        handed = [c.arguments["topic"] for c in run.calls if c.name == f"rclpy.node.Node.{what}"]
        assert handed == [p.topic for p in ports], what  # handed to rclpy unchanged
    assert run.sensor_data_qos == QOS[S]
    for topic, (_, qos) in {**run.pubs, **run.subs}.items():
        assert (qos == run.sensor_data_qos) is (topic in SENSOR_TOPICS), topic
    if "/hubbeam/pointing/status" in run.pubs:
        assert run.pubs["/hubbeam/pointing/status"][1] == QOS[L]  # latched: late subscribers get the last


@pytest.mark.parametrize("name", NODE_NAMES)
def test_services(node_run, name):
    run = node_run(name)
    assert run.services == EXPECTED[name].get("services", {})
    calls = [c for c in run.calls if c.name == "rclpy.node.Node.create_service"]
    assert [c.arguments["srv_name"] for c in calls] == [s.name for s in component_class(_graph_node(name)).services]


@pytest.mark.parametrize("name", NODE_NAMES)
def test_timers(node_run, name):
    run = node_run(name)
    want = EXPECTED[name].get("timers", [])
    assert [ns for ns, _ in run.timers] == want
    assert all(on_node_clock for _, on_node_clock in run.timers)  # use_sim_time applies
    calls = [c for c in run.calls if c.name == "rclpy.node.Node.create_timer"]
    assert len(calls) == len(want)


@pytest.mark.parametrize("name", NODE_NAMES)
def test_scripted_exchange(node_run, name):
    node_run(name, "exchange")


@pytest.mark.parametrize("name", NODE_NAMES)
def test_run_time_parameter_changes(node_run, name):
    run = node_run(name, "changes")
    tried = run.changes["tried"]
    refused = {"read_only": "read-only", "out_of_range": "out of range", "wrong_type": "Wrong parameter type",
               "component": "below its range"}
    assert "read_only" in tried or "out_of_range" in tried, tried  # every node has something to refuse
    for label, (pname, value, result, after) in tried.items():
        if label == "accepted":
            assert result.successful, (pname, value, result)
            assert after == value
            continue
        assert result.successful is False, (label, pname, value, result)
        assert refused[label] in result.reason and result.reason, (label, result.reason)
        assert after == run.values[pname] or list(after) == list(run.values[pname]), (label, pname, after)
    if name == "rig_tf_publisher":
        assert run.changes["timer_ns"] == 50_000_000  # the timer follows publish_period


def test_the_graph_wires_up_with_compatible_qos(node_run):
    """Every subscribed topic has a publisher in the graph, of the same type, with QoS it can match."""
    runs = [node_run(n) for n in NODE_NAMES]
    pubs: dict[str, list[tuple[str, tuple, str]]] = {}
    for run in runs:
        for topic, (msgtype, qos) in run.pubs.items():
            pubs.setdefault(topic, []).append((msgtype, qos, run.name))
    assert [who for _, _, who in pubs["/hubbeam/motor/cmd"]] == ["supervisor"]  # the only one
    for run in runs:
        for topic, (msgtype, (_, _, reliability, durability)) in run.subs.items():
            assert topic in pubs, (run.name, topic)
            for pub_type, (_, _, pub_rel, pub_dur), who in pubs[topic]:
                assert pub_type == msgtype, (run.name, topic, who)
                # rmw: a reliable reader needs a reliable writer; transient-local likewise
                assert reliability != "RELIABLE" or pub_rel == "RELIABLE", (run.name, topic, who)
                assert durability != "TRANSIENT_LOCAL" or pub_dur == "TRANSIENT_LOCAL", (run.name, topic, who)
