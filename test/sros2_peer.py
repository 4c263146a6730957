"""A peer process for test_sros2_real.py: one rclpy participant under the enclave its --ros-args give.

    python sros2_peer.py publish NAMESPACE SECONDS VOLTS --ros-args --enclave E -r __node:=NAME
    python sros2_peer.py listen NAMESPACE SECONDS --ros-args --enclave E -r __node:=NAME

``publish`` creates a publisher of NAMESPACE/motor/cmd and sends VOLTS at 200 Hz for SECONDS;
``listen`` records NAMESPACE/amplifier/applied for SECONDS. Each prints one JSON line (``RESULT {...}``):
what it could create, what it sent or saw. A publisher the DDS access control refuses is reported,
not raised.
"""

from __future__ import annotations

import json
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy

from hubbeam_msgs.msg import MotorCommand


def main() -> int:
    argv = rclpy.utilities.remove_ros_args(sys.argv)
    mode, ns, seconds = argv[1], argv[2].rstrip("/"), float(argv[3])
    rclpy.init(args=sys.argv)
    node = rclpy.create_node("peer")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    out: dict = {"mode": mode, "node": node.get_fully_qualified_name()}
    try:
        if mode == "publish":
            volts = float(argv[4])
            try:
                pub = node.create_publisher(MotorCommand, f"{ns}/motor/cmd", qos)
            except Exception as exc:  # the access control refuses the DDS writer: rclpy raises
                out.update(created=False, error=f"{type(exc).__name__}: {exc}")
                return 0
            out["created"] = True
            sent = 0
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                msg = MotorCommand(voltage=volts)
                msg.header.stamp = node.get_clock().now().to_msg()
                pub.publish(msg)
                sent += 1
                rclpy.spin_once(node, timeout_sec=0.005)
            out["sent"] = sent
        elif mode == "listen":
            seen: list[float] = []
            node.create_subscription(MotorCommand, f"{ns}/amplifier/applied", lambda m: seen.append(m.voltage), qos)
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                rclpy.spin_once(node, timeout_sec=0.05)
            out.update(n=len(seen), volts=sorted({round(v, 6) for v in seen}))
        else:
            raise SystemExit(f"mode must be publish or listen, not {mode!r}")
    finally:
        print("RESULT " + json.dumps(out), flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
