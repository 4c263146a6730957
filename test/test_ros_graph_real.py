"""The nodes as separate processes on real ROS 2 Jazzy: rcl, Cyclone DDS, ros2cli, launch_ros.

Nodes started from the workspace (``make ros-ws``) as their own processes,
as ``ros2 run`` starts them (one test through ``ros2 run`` itself), and the
test's own rclpy node (test/ros_harness.py's Probe): ``ros2 run``, the
supervisor's services across processes, a parameter change that takes
effect, ``use_sim_time`` following ``/clock`` published by the test, and
``ros2 launch`` of the sim graph: every node up, topics flowing, QoS that
match, and SIGINT of the launch leaving no node process behind. The nodes one
by one (parameters, descriptors, endpoints): test_ros_nodes_real.py.

Control performance is not asserted here (see the lead's tests); the rates
seen are printed (``-s`` shows them).
"""

from __future__ import annotations

import os
import signal
import statistics
import time

import pytest

import ros_harness as rh

_reason = rh.skip_reason()
if _reason:
    pytest.skip(_reason, allow_module_level=True)

import rclpy.qos  # noqa: E402
from rclpy.qos import ReliabilityPolicy  # noqa: E402

from hubbeam_ros.nodes.graph import graph_nodes  # noqa: E402

NS = 1_000_000_000
NAMESPACE = f"/hb_real_{os.getpid()}"  # not /hubbeam: the remap must reach every name
#: The frozen topics (shared/contract/INTERFACES.md), relative to the namespace.
CONTRACT_TOPICS = ("encoder", "strain", "psd", "motor/cmd")
START_TIMEOUT = 90.0  # s: a controller designs its LQG at start; 2 shared cores


# -- ros2 run, services, parameters that take effect, /clock ------------------------------


def test_ros2_run_starts_the_node_and_it_publishes(ros_processes):
    """``ros2 run hubbeam_ros rig_tf_publisher`` (as the README says) comes up and publishes /tf."""
    from tf2_msgs.msg import TFMessage

    ns = NAMESPACE + "_run"
    proc = ros_processes.node("rig_tf_publisher", ns, via_ros2_run=True, ros_args=["-r", f"/tf:={ns}/tf"])
    with rh.Probe("run_probe", ros_processes) as probe:
        probe.wait_for_nodes([f"{ns}/rig_tf_publisher"], START_TIMEOUT)
        tf = probe.collect(f"{ns}/tf", TFMessage, count=20, timeout=30.0,
                           qos=rclpy.qos.QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    frames = {(t.header.frame_id, t.child_frame_id) for m in tf.messages for t in m.transforms}
    assert ("beam_a", "beam_a_tip") in frames
    assert proc.cmd[:4] == ["ros2", "run", "hubbeam_ros", "rig_tf_publisher"]
    print(f"\nros2 run rig_tf_publisher: /tf at {tf.rate():.1f} Hz (publish_period 0.02 s)")


def test_supervisor_services_answer_across_processes(ros_processes):
    from hubbeam_msgs.srv import Point
    from std_srvs.srv import Trigger

    ns = NAMESPACE + "_srv"
    ros_processes.node("supervisor", ns, params={"autostart": False})
    with rh.Probe("srv_probe", ros_processes) as probe:
        probe.wait_for_nodes([f"{ns}/supervisor"], START_TIMEOUT)
        good = probe.call(Point, f"{ns}/point", Point.Request(target_x=1e-3))
        far = probe.call(Point, f"{ns}/point", Point.Request(target_x=1.0))  # 1 m: off the PSD
        reset = probe.call(Trigger, f"{ns}/reset_fault", Trigger.Request())
        stop = probe.call(Trigger, f"{ns}/stop", Trigger.Request())
        idle_excite = probe.call(Trigger, f"{ns}/excite", Trigger.Request())  # IDLE after stop: refused
    print(f"\npoint(1e-3): {good}\npoint(1.0): {far}\nreset_fault: {reset}\nstop: {stop}\nexcite: {idle_excite}")
    assert good.accepted is True and good.message
    assert far.accepted is False and far.message  # the reason is said
    assert reset.success is False and "not in fault" in reset.message
    assert stop.success is True and stop.message
    assert idle_excite.success is False and "point() first" in idle_excite.message


def test_an_accepted_parameter_change_takes_effect(ros_processes):
    """publish_period 0.02 -> 0.05 s: rig_tf_publisher's timer follows (stamps 50 ms apart)."""
    from tf2_msgs.msg import TFMessage

    ns = NAMESPACE + "_param"
    fqn = f"{ns}/rig_tf_publisher"
    ros_processes.node("rig_tf_publisher", ns, ros_args=["-r", f"/tf:={ns}/tf"])
    reliable = rclpy.qos.QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    with rh.Probe("param_probe", ros_processes) as probe:
        probe.wait_for_nodes([fqn], START_TIMEOUT)
        before = probe.collect(f"{ns}/tf", TFMessage, count=15, timeout=30.0, qos=reliable)
        (result,) = probe.set_parameters(fqn, {"publish_period": 0.05}).values()
        assert result.successful, result.reason
        assert probe.get_parameters(fqn, ["publish_period"]) == {"publish_period": 0.05}
        probe.spin_for(0.2)
        after = probe.collect(f"{ns}/tf", TFMessage, count=15, timeout=30.0, qos=reliable)

    def step(box):
        stamps = sorted({rh.stamp_ns(m.transforms[0]) for m in box.messages})
        return statistics.median(b - a for a, b in zip(stamps, stamps[1:])) / NS

    print(f"\nrig_tf_publisher stamp step: {step(before) * 1e3:.1f} ms, then {step(after) * 1e3:.1f} ms")
    assert step(before) == pytest.approx(0.02, abs=0.005)
    assert step(after) == pytest.approx(0.05, abs=0.01)


def test_use_sim_time_follows_clock_published_by_the_test(ros_processes):
    """Under use_sim_time:=true the node's clock is /clock: its /tf stamps are the test's times."""
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock
    from tf2_msgs.msg import TFMessage

    ns = NAMESPACE + "_clock"
    fqn = f"{ns}/rig_tf_publisher"
    ros_processes.node("rig_tf_publisher", ns, params={"use_sim_time": True}, ros_args=["-r", f"/tf:={ns}/tf"])
    t0 = 1_000 * NS  # far from the wall clock (~1.8e18 ns)
    step = 10_000_000  # 10 ms of sim time per /clock message
    sent: list[int] = []
    with rh.Probe("clock_probe", ros_processes) as probe:
        probe.wait_for_nodes([fqn], START_TIMEOUT)
        assert probe.get_parameters(fqn, ["use_sim_time"]) == {"use_sim_time": True}
        clock = probe.node.create_publisher(Clock, "/clock", 10)
        tf = probe.subscribe(f"{ns}/tf", TFMessage, rclpy.qos.QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))

        def tick():
            t = t0 + len(sent) * step
            sent.append(t)
            clock.publish(Clock(clock=Time(sec=t // NS, nanosec=t % NS)))

        probe.spin_until(lambda: len(tf) >= 10, 60.0, "10 /tf messages under /clock", each=tick, period=0.01)
    stamps = [rh.stamp_ns(m.transforms[0]) for m in tf.messages]
    print(f"\n/clock {len(sent)} ticks to {sent[-1] / NS:.2f} s; /tf stamps {stamps[0] / NS:.3f}..{stamps[-1] / NS:.3f} s")
    assert all(t0 <= s <= sent[-1] for s in stamps), stamps  # the test's time, not the wall clock's
    assert stamps == sorted(stamps)
    assert all(s in set(sent) for s in stamps)  # the timer runs on /clock: it fires at a /clock time


# -- ros2 launch ----------------------------------------------------------------------------


#: The simulated DAQ that lets bench.launch.py run off the bench (see the launch file).
SIM_DAQ = "hubbeam_ros.rig.sim_daq:make_sim_daq,seed=0,initial_angle=0.3"
LAUNCHES = {
    "sim.launch.py": ({}, True),
    "bench.launch.py": ({"daq": SIM_DAQ, "autostart": True}, False),
}


@pytest.mark.parametrize("launch_file", sorted(LAUNCHES))
def test_launch_starts_every_node_and_sigint_leaves_no_process(ros_processes, launch_file):
    """``ros2 launch hubbeam_ros <file>``: all nodes up, contract topics published, SIGINT ends them all."""
    from hubbeam_msgs.msg import MotorCommand, PsdSpot, StrainGauges
    from sensor_msgs.msg import JointState

    arguments, simulated = LAUNCHES[launch_file]
    ns_name = f"hb_launch_{os.getpid()}_{launch_file.split('.')[0]}"
    ns = "/" + ns_name
    launch = ros_processes.launch(launch_file, namespace=ns_name, **arguments)
    # the graph's nodes (whichever processes host them) and the URDF's publisher
    want = [f"{ns}/{n.name}" for n in graph_nodes(simulated=simulated)] + [f"{ns}/robot_state_publisher"]
    with rh.Probe("launch_probe", ros_processes) as probe:
        probe.wait_for_nodes(want, 120.0)
        boxes = {t: probe.subscribe(f"{ns}/{t}", mt, rclpy.qos.qos_profile_sensor_data)
                 for t, mt in (("encoder", JointState), ("strain", StrainGauges), ("psd", PsdSpot))}
        boxes["motor/cmd"] = probe.subscribe(f"{ns}/motor/cmd", MotorCommand,
                                             rclpy.qos.QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        # the nodes are in the graph before their loop runs (the controllers design first)
        probe.spin_until(lambda: all(len(b) for b in boxes.values()), 120.0,
                         "a first message on each of " + ", ".join(boxes))
        for b in boxes.values():
            b.messages.clear()
            b.arrived.clear()
        probe.spin_for(5.0)
        rates = {t: b.rate() for t, b in boxes.items()}
        publishers = {t: probe.node.count_publishers(f"{ns}/{t}") for t in CONTRACT_TOPICS}
        qos_problems = _graph_qos_problems(probe, ns)
        motor_pubs = [i.node_name for i in probe.endpoints(f"{ns}/motor/cmd")["pub"]]
    print(f"\n{launch_file}, rates over 5 s wall time: "
          + ", ".join(f"{t} {r:.0f} Hz" for t, r in rates.items()))
    nodes = launch.descendants()
    node_cmds = {p.pid: " ".join(p.cmdline()[:2]) for p in nodes}
    for p in nodes:
        p.cpu_percent(None)  # starts each process's CPU count
    time.sleep(2.0)
    print("processes (CPU % of one core over 2 s): " + ", ".join(
        f"{_proc_name(p)} {p.cpu_percent(None):.0f}" for p in nodes if p.is_running()))
    assert nodes, "ros2 launch started no process"
    assert all(publishers.values()), f"contract topics without a publisher: {publishers}"
    assert motor_pubs == ["supervisor"], motor_pubs  # the contract: its only publisher
    assert not qos_problems, qos_problems

    # SIGINT to the launch process alone: launch must bring its nodes down itself
    t0 = time.monotonic()
    launch.signal(signal.SIGINT)
    rc = launch.wait(60.0)
    import psutil

    gone, alive = psutil.wait_procs(nodes, timeout=max(1.0, 60.0 - (time.monotonic() - t0)))
    took = time.monotonic() - t0
    print(f"launch exit code {rc} after SIGINT, {len(gone)} node processes gone in {took:.1f} s")
    assert not alive, f"left running after SIGINT of the launch: {[node_cmds.get(p.pid) for p in alive]}"
    assert rc is not None, "ros2 launch did not exit within 60 s of SIGINT"


def _proc_name(p) -> str:
    """The executable's name (a Python node's script, not 'python')."""
    cmd = p.cmdline()
    exe = cmd[1] if len(cmd) > 1 and os.path.basename(cmd[0]).startswith("python") else cmd[0]
    return os.path.basename(exe)


def _graph_qos_problems(probe, ns: str) -> list[str]:
    """Every subscription under ``ns`` has a publisher of its type with a QoS it can match."""
    problems = []
    for topic, _types in probe.node.get_topic_names_and_types():
        if not (topic.startswith(ns + "/") or topic in ("/tf", "/diagnostics")):
            continue
        ep = probe.endpoints(topic)
        subs = [s for s in ep["sub"] if s.node_namespace == ns]
        pubs = [p for p in ep["pub"] if p.node_namespace == ns]
        for s in subs:
            if not pubs:
                problems.append(f"{topic}: {s.node_name} subscribes, nobody publishes")
            for p in pubs:
                if p.topic_type != s.topic_type:
                    problems.append(f"{topic}: {p.node_name} publishes {p.topic_type}, "
                                    f"{s.node_name} wants {s.topic_type}")
                ok, reason = rclpy.qos.qos_check_compatible(p.qos_profile, s.qos_profile)
                if ok == rclpy.qos.QoSCompatibility.ERROR:
                    problems.append(f"{topic}: {p.node_name} -> {s.node_name}: {reason}")
    return problems


def test_lockstep_across_processes_repeats_the_embedded_run_bit_for_bit(ros_processes):
    """Issue 7: the graph in lock-step over real DDS (every node its own process, ``plant_sim`` the
    clock) is the same run as ``hubbeam sim`` with the same seed: every ``motor/cmd`` of the first
    3.4 s (the slew, the capture, the hand-over at 3.2 s and the fine stage's probe) equal to the last
    bit, compared with the embedded runtime's. (Measured once over 12 s with ``ros_demo --layout
    lockstep --record``: all 12 000 samples of every topic equal; README.)"""
    from hubbeam_msgs.msg import MotorCommand

    from hubbeam_ros.nodes.messages import motor_command_values
    from hubbeam_ros.runtime.embedded import EmbeddedRuntime
    from hubbeam_ros.runtime.sim import build_graph, run_overrides

    span_ns = 3_400_000_000
    ref: dict[int, float] = {}
    rt = EmbeddedRuntime()
    build_graph(rt, run_overrides(0, 0.3, None))
    rt.tap("motor/cmd", lambda m, now: ref.setdefault(motor_command_values(m).stamp_ns, motor_command_values(m).voltage))
    rt.run_until(span_ns)

    ns_name = f"hb_lockstep_{os.getpid()}"
    ros_processes.launch("sim.launch.py", namespace=ns_name, layout="lockstep", seed=0, initial_angle=0.3)
    with rh.Probe("lockstep_probe", ros_processes) as probe:
        box = probe.subscribe(f"/{ns_name}/motor/cmd", MotorCommand,
                              rclpy.qos.QoSProfile(depth=10000, reliability=ReliabilityPolicy.RELIABLE))
        probe.spin_until(lambda: box.messages and rh.stamp_ns(box.messages[-1]) >= span_ns, 400.0,
                         "lock-step motor/cmd up to 3.4 s of rig time")
    got = {rh.stamp_ns(m): m.voltage for m in box.messages}
    common = sorted(set(got) & set(ref))
    assert len(common) >= 3300, f"only {len(common)} samples in common"
    differ = [s for s in common if got[s] != ref[s]]
    print(f"\nlock-step vs embedded: {len(common)} motor/cmd samples compared, {len(differ)} differ")
    assert not differ, f"first difference at {differ[0] * 1e-9:.3f} s: {got[differ[0]]!r} vs {ref[differ[0]]!r}"
