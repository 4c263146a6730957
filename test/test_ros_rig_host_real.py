"""The rig host on real ROS 2: the graph's 1 kHz path in one rclpy process, seen from outside.

``ros2 run hubbeam_ros rig_host`` hosts the simulated graph's nodes in one
process. From another process (the test's probe) it must look like the graph
of separate nodes: every node under the namespace with its parameters parsed
by rcl from the parameter file given on the command line, run-time changes
validated by the component (a bad value refused with the reason, a good one
taking effect), the supervisor's services, the contract's topics flowing
over DDS with the types and stamps the contract gives, and a clean exit on
SIGINT. Control performance in real time is measured by ``make ros-demo`` /
``bench/ros_graph.py``, not asserted here (it depends on the machine's load).
"""

from __future__ import annotations

import os

import pytest

import ros_harness as rh

_reason = rh.skip_reason()
if _reason:
    pytest.skip(_reason, allow_module_level=True)

import rclpy.qos  # noqa: E402

from hubbeam_ros.runtime.rig_host import SIM_NODES  # noqa: E402

NAMESPACE = f"/hb_host_{os.getpid()}"
MS = 1_000_000


def test_rig_host_looks_like_the_graph_of_separate_nodes(ros_processes, tmp_path):
    from hubbeam_msgs.msg import MotorCommand, PsdSpot, StrainGauges
    from hubbeam_msgs.srv import Point
    from sensor_msgs.msg import JointState

    params = tmp_path / "run.yaml"
    params.write_text("/**/plant_sim:\n  ros__parameters:\n    initial_angle: -0.2\n    seed: 3\n"
                      "/**/supervisor:\n  ros__parameters:\n    hold_settle_time: 1.5\n")
    cmd = ["ros2", "run", "hubbeam_ros", "rig_host", "--ros-args", "-r", f"__ns:={NAMESPACE}",
           "--params-file", str(params), "-r", f"/tf:={NAMESPACE}/tf", "-r", f"/diagnostics:={NAMESPACE}/diagnostics"]
    proc = ros_processes.start(cmd, name="rig_host")
    be = rclpy.qos.QoSProfile(depth=2000, reliability=rclpy.qos.ReliabilityPolicy.BEST_EFFORT)
    with rh.Probe("host_probe", ros_processes) as probe:
        probe.wait_for_nodes([f"{NAMESPACE}/{n}" for n in SIM_NODES] + [f"{NAMESPACE}/rig_host"], 180.0)
        # parameters from the file, parsed by rcl, reached their hosted node only
        assert probe.get_parameters(f"{NAMESPACE}/plant_sim", ["initial_angle", "seed"]) == {"initial_angle": -0.2, "seed": 3}
        assert probe.get_parameters(f"{NAMESPACE}/supervisor", ["hold_settle_time"]) == {"hold_settle_time": 1.5}
        # a bad run-time value is refused by the component with its reason; a good one is taken
        (bad,) = probe.set_parameters(f"{NAMESPACE}/supervisor", {"lost_samples": 0}).values()
        assert not bad.successful and bad.reason
        (good,) = probe.set_parameters(f"{NAMESPACE}/supervisor", {"hold_settle_time": 2.0}).values()
        assert good.successful, good.reason
        assert probe.get_parameters(f"{NAMESPACE}/supervisor", ["hold_settle_time"]) == {"hold_settle_time": 2.0}
        # the contract's topics over DDS, one acquisition stamp for the three readings of a sample
        enc = probe.subscribe(f"{NAMESPACE}/encoder", JointState, be)
        strain = probe.subscribe(f"{NAMESPACE}/strain", StrainGauges, be)
        psd = probe.subscribe(f"{NAMESPACE}/psd", PsdSpot, be)
        cmd_box = probe.subscribe(f"{NAMESPACE}/motor/cmd", MotorCommand,
                                  rclpy.qos.QoSProfile(depth=2000, reliability=rclpy.qos.ReliabilityPolicy.RELIABLE))
        probe.spin_until(lambda: min(len(enc), len(strain), len(psd), len(cmd_box)) >= 200, 60.0, "the contract topics")
        far = probe.call(Point, f"{NAMESPACE}/point", Point.Request(target_x=1.0))
    assert not far.accepted and far.message  # the supervisor's service, hosted, answers with the reason
    s_enc = {rh.stamp_ns(m) for m in enc.messages}
    s_psd = {rh.stamp_ns(m) for m in psd.messages}
    s_str = {rh.stamp_ns(m) for m in strain.messages}
    common = s_enc & s_psd & s_str
    assert len(common) >= 0.5 * min(len(s_enc), len(s_psd), len(s_str))  # the same acquisition instants
    assert all(st % MS == s_enc.__iter__().__next__() % MS for st in common)  # on one grid of whole periods
    assert all(list(m.name) == ["hub"] for m in enc.messages[:50])
    print(f"\nrig_host: encoder {enc.rate():.0f} Hz, psd {psd.rate():.0f} Hz, motor/cmd {cmd_box.rate():.0f} Hz seen "
          "by another process")
    rc = proc.stop(sigint_timeout=30.0)  # Ctrl-C: SIGINT to the group, as a terminal sends it
    assert rc == 0 and proc.stop_signals == ["SIGINT"], proc.tail()
    assert "Traceback" not in proc.output()
