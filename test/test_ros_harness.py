"""The test harness's process handling (test/ros_harness.py), without ROS: no child survives a stop.

A test that fails must still leave no process behind; these check
:meth:`ros_harness.RosProcess.stop` on children that make it hard: one that
ignores SIGINT, one that ignores SIGINT and SIGTERM, and a grandchild that
left the process group for a session of its own.
"""

from __future__ import annotations

import signal
import sys
import time

import pytest

psutil = pytest.importorskip("psutil", reason="psutil (requirements-ros-dev.txt) not installed")

import ros_harness as rh  # noqa: E402

PY = sys.executable


def _wait_for_descendants(proc: rh.RosProcess, n: int, timeout: float = 10.0) -> list:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        kids = proc.descendants()
        if len(kids) >= n:
            return kids
        time.sleep(0.05)
    raise AssertionError(f"{proc} started {len(proc.descendants())} children, expected {n}:\n{proc.output()}")


def test_sigint_is_enough_for_a_well_behaved_child():
    proc = rh.RosProcess([PY, "-c", "import time; print('up', flush=True); time.sleep(600)"], "sleeper")
    end = time.monotonic() + 10
    while "up" not in proc.output() and time.monotonic() < end:
        time.sleep(0.05)
    proc.stop(sigint_timeout=10.0)
    assert proc.stop_signals == ["SIGINT"]
    assert proc.returncode != 0 and not proc.alive()  # KeyboardInterrupt
    assert "KeyboardInterrupt" in proc.output()


def test_stop_escalates_and_reaps_the_whole_group_and_escaped_descendants():
    # a child that ignores SIGINT and SIGTERM; its child of the same group; a grandchild in its own session
    script = (
        "import os, signal, subprocess, sys, time\n"
        "signal.signal(signal.SIGINT, signal.SIG_IGN); signal.signal(signal.SIGTERM, signal.SIG_IGN)\n"
        "same = subprocess.Popen([sys.executable, '-c', 'import signal, time; "
        "signal.signal(signal.SIGINT, signal.SIG_IGN); time.sleep(600)'])\n"
        "away = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(600)'], start_new_session=True)\n"
        "print('children', same.pid, away.pid, flush=True)\n"
        "time.sleep(600)\n"
    )
    proc = rh.RosProcess([PY, "-c", script], "stubborn")
    kids = _wait_for_descendants(proc, 2)
    everyone = [psutil.Process(proc.pid), *kids]
    t0 = time.monotonic()
    proc.stop(sigint_timeout=1.0, sigterm_timeout=1.0)
    took = time.monotonic() - t0
    assert proc.stop_signals == ["SIGINT", "SIGTERM", "SIGKILL"]
    assert proc.returncode == -signal.SIGKILL
    gone, alive = psutil.wait_procs(everyone, timeout=5.0)
    assert not alive, [p.cmdline() for p in alive]
    assert took < 10.0


def test_processes_fixture_stops_everything_it_started(ros_processes):
    a = ros_processes.start([PY, "-c", "import time; time.sleep(600)"], "a")
    b = ros_processes.start([PY, "-c", "import time; time.sleep(600)"], "b")
    ros_processes.stop_all()
    assert not a.alive() and not b.alive()
    assert "--- a (pid" in ros_processes.outputs()
