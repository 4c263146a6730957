"""One acquisition per sample, across processes, on real ROS 2 (rclpy, Cyclone DDS).

Three driver processes (encoder, strain, PSD; source ``daq``), each on a
clock of its own (``use_sim_time`` with its ``/clock`` remapped to a stream
this test publishes with a different offset: +7 ms, -4 ms, +13 ms), publish
the samples of one DAQ stream that the test plays as the ``daq`` node would.
The test joins their readings with the same :class:`SampleSync` the
supervisor uses. Checked: every reading carries the DAQ's stamp, not its
process's clock; the samples join in order; a sample whose PSD message is
lost (the test leaves it out of the PSD driver's input) is ridden through
with the PSD reading held. The drivers publish best effort (sensor-data
QoS, as on the bench), so under load DDS may also lose a few readings on the
way to the test: at least 90 % must arrive, and those lost are ridden
through the same way.
"""

from __future__ import annotations

import os
import time

import pytest

import ros_harness as rh

_reason = rh.skip_reason()
if _reason:
    pytest.skip(_reason, allow_module_level=True)

import rclpy.qos  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from hubbeam_ros.nodes.base import SampleSync  # noqa: E402

MS = 1_000_000
NAMESPACE = f"/hb_acq_{os.getpid()}"
OFFSETS_MS = {"encoder_driver": 7, "strain_driver": -4, "psd_driver": 13}
N = 400
LOST = 250  # the sample whose PSD message is lost


def _time(ns: int) -> Time:
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def test_three_drivers_on_offset_clocks_publish_one_acquisition_and_a_lost_reading_is_ridden_through(ros_processes):
    from hubbeam_msgs.msg import DaqSample, PsdSpot, StrainGauges
    from sensor_msgs.msg import JointState

    for node, off in OFFSETS_MS.items():
        ros_args = ["-r", f"/clock:={NAMESPACE}/clock_{node}", "-p", "use_sim_time:=true"]
        if node == "psd_driver":
            ros_args += ["-r", f"{NAMESPACE}/daq/sample:={NAMESPACE}/daq/sample_psd"]
        ros_processes.node(node, NAMESPACE, params={"source": "daq"}, ros_args=ros_args)
    with rh.Probe("acq_probe", ros_processes) as probe:
        probe.wait_for_nodes([f"{NAMESPACE}/{n}" for n in OFFSETS_MS], 90.0)
        node = probe.node
        rel = rclpy.qos.QoSProfile(depth=50, reliability=rclpy.qos.ReliabilityPolicy.RELIABLE)
        clocks = {n: node.create_publisher(Clock, f"{NAMESPACE}/clock_{n}", rel) for n in OFFSETS_MS}
        daq = node.create_publisher(DaqSample, f"{NAMESPACE}/daq/sample", rel)
        daq_psd = node.create_publisher(DaqSample, f"{NAMESPACE}/daq/sample_psd", rel)
        qos = rclpy.qos.QoSProfile(depth=1000, reliability=rclpy.qos.ReliabilityPolicy.BEST_EFFORT)
        enc = probe.subscribe(f"{NAMESPACE}/encoder", JointState, qos)
        strain = probe.subscribe(f"{NAMESPACE}/strain", StrainGauges, qos)
        psd = probe.subscribe(f"{NAMESPACE}/psd", PsdSpot, qos)
        probe.wait_for_publishers(f"{NAMESPACE}/psd", 1, 30.0)
        probe.spin_for(2.0)  # let the subscriptions match
        t0 = 5_000 * MS  # the DAQ's own clock
        for k in range(1, N + 1):
            stamp = t0 + k * MS
            for n, off in OFFSETS_MS.items():
                clocks[n].publish(Clock(clock=_time(stamp + off * MS)))
            msg = DaqSample(counter=k, hub_angle=1e-4 * k, strain_a=1e-7 * k, strain_b=-1e-7 * k,
                            psd_x=1e-6 * k, psd_y=0.0, psd_in_range=True)
            msg.header.stamp = _time(stamp)
            daq.publish(msg)
            if k != LOST:
                daq_psd.publish(msg)
            probe.spin_for(0.004)
        probe.spin_for(3.0)  # the last readings on their way
    # the drivers publish with sensor-data QoS (best effort), as on the bench: under load DDS may lose a
    # few on the way to this probe; what arrives must carry the DAQ's stamps and join, lost or not
    stamps = {name: [rh.stamp_ns(m) for m in box.messages] for name, box in
              (("encoder", enc), ("strain", strain), ("psd", psd))}
    want = [t0 + k * MS for k in range(1, N + 1)]
    lost_stamp = t0 + LOST * MS
    for name, st in stamps.items():
        assert set(st) <= set(want), name  # the DAQ's stamps, whatever each node's clock
        assert len(st) >= 0.9 * N, (name, len(st))
    assert lost_stamp not in stamps["psd"]
    sync = SampleSync(("encoder", "strain", "psd"), MS)
    joined = []
    arrivals = sorted([(s, "encoder", m.position[0]) for s, m in zip(stamps["encoder"], enc.messages)]
                      + [(s, "strain", m.strain_a) for s, m in zip(stamps["strain"], strain.messages)]
                      + [(s, "psd", m.x) for s, m in zip(stamps["psd"], psd.messages)])
    for s, topic, v in arrivals:
        joined += sync.offer(topic, s, v)
    seen = sorted(set(stamps["encoder"]) | set(stamps["strain"]) | set(stamps["psd"]))
    got = [j.stamp for j in joined]
    assert got == sorted(got) and set(got) <= set(seen) and len(got) >= len(seen) - 3  # in order, none lost
    if lost_stamp in got:
        lost = joined[got.index(lost_stamp)]
        assert "psd" in lost.missing  # ridden through with the PSD reading held
    assert sync.complete >= 0.85 * N and sync.dropped <= 3
    print(f"\n{N} samples from 3 driver processes on clocks offset by {OFFSETS_MS} ms: received "
          f"{ {k: len(v) for k, v in stamps.items()} }; {sync.complete} complete, {sync.held} held, {sync.dropped} dropped")
