"""A node started where rclpy does not import: one line saying what to do, exit code 2.

Runs everywhere (rclpy is hidden from the import system), unlike the
real-rclpy tests, which skip without ROS.
"""

from __future__ import annotations

import sys

from conftest_rclpy import TS, Toy
from hubbeam_ros.runtime import rclpy_binding as rb


def test_without_rclpy_prints_one_message_and_returns_2(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "rclpy", None)  # import rclpy -> ImportError
    assert rb.run_component(Toy, [], typestore=TS) == 2
    out, err = capsys.readouterr()
    assert out == "" and rb.RCLPY_MISSING in err and "hubbeam sim" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
