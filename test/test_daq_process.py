"""The simulated DAQ in a process of its own (hubbeam_ros.rig.daq_process), checked against physics.

The child runs the stand-in on its own real-time clock; these tests check it
from outside, as the graph sees it: samples come on the DAQ's period whatever
the reader does, a written voltage moves the hub the way the motor's torque
must, and closing (or the reader's death) leaves no process and no file.
"""

from __future__ import annotations

import glob
import os
import subprocess
import sys
import textwrap
import time

import pytest

from hubbeam_ros.rig import load_rig
from hubbeam_ros.rig.daq_process import SimDaqProcess
from hubbeam_ros.rig.sim_daq import make_sim_daq


def _files() -> set[str]:
    return set(glob.glob("/dev/shm/hubbeam-simdaq-*")) | set(glob.glob("/tmp/hubbeam-simdaq-*"))


def test_the_process_keeps_its_own_clock_and_the_motor_moves_the_hub():
    rig = load_rig()
    before = _files()
    daq = make_sim_daq(rig, {"seed": 0, "initial_angle": 0.1, "realtime_priority": 0})
    assert isinstance(daq, SimDaqProcess)
    try:
        s0 = daq.read(5_000_000_000)
        P_ns = round(rig.dt * 1e9)
        # the first read starts the DAQ, its sample instants lie lead_fraction (0.75) of a period before the
        # reads; the newest sample whose instant has passed when the read returns is sample 0, or a later one
        # when the child was slow to see the start (their instants passed meanwhile: 4 ms late on a loaded
        # 2-core CI run); the stamp below must match whichever it is
        assert 0 <= s0["counter"] <= 50
        assert s0["stamp_ns"] == 5_000_000_000 - round(0.75 * P_ns) + s0["counter"] * P_ns
        assert s0["truth"]["hub_angle"] == pytest.approx(0.1, abs=1e-12)  # reset at rest where asked
        assert abs(s0["truth"]["hub_rate"]) < 1e-12
        # the reader sleeps 0.3 s without reading: the rig does not wait for it
        time.sleep(0.3)
        s1 = daq.read()
        P = rig.dt
        assert s1["counter"] == pytest.approx(0.3 / P, rel=0.15)
        assert s1["stamp_ns"] - s0["stamp_ns"] == (s1["counter"] - s0["counter"]) * P_ns  # the DAQ's own clock
        assert daq.missed == s1["counter"] - s0["counter"] - 1
        # full positive voltage for 0.4 s: the hub must turn positive, and no faster than the motor's
        # stall torque over the hub's own inertia allows: friction and back EMF only slow it, and the
        # beams add inertia (their elastic swing cannot give the hub more than the rigid share of
        # the torque times ~J_total/J_h, far above what is seen)
        daq.write(rig.v_max)
        t0 = daq.read()
        time.sleep(0.4)
        t1 = daq.read()
        dt = (t1["stamp_ns"] - t0["stamp_ns"]) * 1e-9
        dth = t1["truth"]["hub_angle"] - t0["truth"]["hub_angle"]
        assert t1["truth"]["hub_rate"] > 0 and dth > 0
        rate_bound = rig.motor_gain * rig.v_max / rig.J_h * dt
        assert t1["truth"]["hub_rate"] <= rate_bound * 1.05
        assert t1["voltage"] == pytest.approx(rig.v_max)
    finally:
        daq.close()
    assert daq._proc.poll() is not None  # the child is gone
    assert _files() == before  # and its shared file too


def test_a_reader_that_dies_leaves_no_child_and_no_file():
    before = _files()
    code = textwrap.dedent("""
        import os, sys
        from hubbeam_ros.rig import load_rig
        from hubbeam_ros.rig.sim_daq import make_sim_daq
        d = make_sim_daq(load_rig(), {"seed": 1, "realtime_priority": 0})
        d.read(0)
        print(d._proc.pid, flush=True)
        os._exit(0)  # no close(): as a killed graph
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    child = int(out.stdout.split()[-1])
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            break
        # a zombie of an exited parent is reaped by init; a live child still runs its loop
        time.sleep(0.05)
    else:
        pytest.fail(f"the plant's process {child} outlived its reader by 5 s")
    assert _files() == before


def test_a_plant_that_fails_to_build_is_reported_by_the_reader():
    with pytest.raises(RuntimeError, match="failed to start"):
        make_sim_daq(load_rig(), {"plant": "hubbeam_ros.no_such_module:make", "realtime_priority": 0})
