"""Who may move the motor, under SROS2 on the real ROS 2 core (Cyclone DDS with DDS security).

The graph's policy (hubbeam_ros/security.py, ``hubbeam security-policy``) turned into a keystore by
``ros2 security generate_artifacts``; every process below runs with ``ROS_SECURITY_ENABLE=true`` and
``ROS_SECURITY_STRATEGY=Enforce`` under its own enclave, as a lab would start the graph:

- the amplifier driver (enclave /hubbeam/amplifier_driver) applies the commands of a process in
  the supervisor's enclave;
- a process of another enclave (plant_sim's, the tools') cannot create a ``motor/cmd`` publisher at
  all, not even under the supervisor's node name;
- a process without security publishes into the void: the amplifier never applies its command.

What the amplifier applied is read back from ``amplifier/applied`` by a process in the tools enclave.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

import ros_harness as rh

_reason = rh.skip_reason()
if _reason:
    pytest.skip(_reason, allow_module_level=True)

from hubbeam_ros.security import enclave, policy_xml  # noqa: E402

NS = f"/hb_sros_{os.getpid()}"
PEER = str(Path(__file__).with_name("sros2_peer.py"))
START_TIMEOUT = 60.0


def _result(text: str) -> dict:
    lines = [ln for ln in text.splitlines() if ln.startswith("RESULT ")]
    assert lines, text[-3000:]
    return json.loads(lines[-1][len("RESULT "):])


def _peer(args: list[str], proc_enclave: str | None, env: dict, node: str = "supervisor") -> dict:
    ros = ["--ros-args", "-r", f"__node:={node}"] + (["--enclave", proc_enclave] if proc_enclave else [])
    r = subprocess.run([sys.executable, PEER, *args, *ros], env=env, capture_output=True, text=True, timeout=60)
    return _result(r.stdout + r.stderr)


def test_only_the_supervisors_enclave_can_command_the_amplifier(tmp_path, ros_processes):
    policy = tmp_path / "policy.xml"
    policy.write_text(policy_xml(NS))
    keystore = tmp_path / "keystore"
    gen = subprocess.run(["ros2", "security", "generate_artifacts", "-k", str(keystore), "-p", str(policy)],
                         env=rh.child_env(), capture_output=True, text=True, timeout=120)
    assert gen.returncode == 0, gen.stdout + gen.stderr
    secure = rh.child_env({"ROS_SECURITY_KEYSTORE": str(keystore), "ROS_SECURITY_ENABLE": "true",
                           "ROS_SECURITY_STRATEGY": "Enforce"})
    plain = {k: v for k, v in rh.child_env().items() if not k.startswith("ROS_SECURITY")}

    amp = ros_processes.start(rh.node_command("amplifier_driver", NS, ros_args=["--enclave", enclave("amplifier_driver")]),
                              name="amplifier_driver", env=secure)
    t0 = time.monotonic()
    while "running AmplifierDriver" not in amp.output():
        assert amp.alive and time.monotonic() - t0 < START_TIMEOUT, ros_processes.outputs()
        time.sleep(0.2)
    listen = ros_processes.start([sys.executable, PEER, "listen", NS, "12", "--ros-args", "-r", "__node:=listener",
                                  "--enclave", enclave("tools")], name="listener", env=secure)
    time.sleep(2.0)  # the listener's discovery (secure handshakes) before the first command
    good = _peer(["publish", NS, "2", "0.5"], enclave("supervisor"), secure)
    spoof = _peer(["publish", NS, "2", "-0.7"], enclave("plant_sim"), secure)
    tools = _peer(["publish", NS, "2", "-0.8"], enclave("tools"), secure)
    outsider = _peer(["publish", NS, "2", "-0.9"], None, plain)
    assert listen.wait(30.0) == 0, listen.output()
    seen = _result(listen.output())
    print(f"\nsupervisor: {good}\nplant_sim enclave as 'supervisor': {spoof}\ntools enclave: {tools}\n"
          f"no security: {outsider}\namplifier applied: {seen}")
    assert good["created"] is True and good["sent"] > 100
    for refused in (spoof, tools):
        assert refused["created"] is False and "create" in refused["error"]
    assert outsider["created"] is True and outsider["sent"] > 100  # it can write locally: no one hears it
    assert seen["n"] > 50 and 0.5 in seen["volts"]
    assert set(seen["volts"]) <= {0.0, 0.5}, seen  # never -0.7, -0.8 or -0.9
