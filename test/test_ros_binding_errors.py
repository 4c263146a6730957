"""The rclpy binding on real ROS 2 Jazzy: start-up errors, clean stops, run-time parameters (issue 7, point 5).

* every start-up failure of a node process (a ``--params-file`` that is
  missing or not YAML, an integer for a double, a value out of range, a
  Python without rosbags) is one line naming the node, the parameter or
  file and what to do, a non-zero exit code and no traceback;
* every node of the simulated graph, running with the others (1 kHz traffic),
  exits 0 on SIGINT or SIGTERM, sent again every 0.1 s until it has exited
  (Ctrl-C of ``ros2 launch`` is the terminal's SIGINT and launch's own; a
  second one during the clean-up or the interpreter's exit killed nodes
  with -2); rig_tf_publisher, which ended in ``RCLError: failed to
  initialize wait set`` before, is restarted and stopped four times;
* a run-time change is checked in rclpy's on-set callback and applied in the
  post-set one: a set that another on-set callback refuses changes nothing;
* two recordings with the default ``bag`` get two directories.

The real-ROS tests skip with the reason where rclpy (or the workspace) is
not there; the others run everywhere.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import yaml

import ros_harness as rh
from hubbeam_ros.launch_support import record_command
from hubbeam_ros.nodes.graph import GRAPH, graph_nodes
from hubbeam_ros.parameters import config_dir

REASON = rh.skip_reason()
needs_ros = pytest.mark.skipif(REASON is not None, reason=REASON or "")

ROOT = Path(__file__).resolve().parents[1]
NODE = "rig_tf_publisher"
START_TIMEOUT = 120.0  # s: a node imports scipy and builds its model; 2 shared cores

#: Makes ``import rosbags`` fail, as in /usr/bin/python3 (the apt colcon's interpreter).
NO_ROSBAGS = textwrap.dedent('''
    import sys
    class _NoRosbags:
        def find_spec(self, name, path=None, target=None):
            if name == "rosbags" or name.startswith("rosbags."):
                raise ModuleNotFoundError(f"No module named {name!r}", name=name)
            return None
    sys.meta_path.insert(0, _NoRosbags())
''')


def _file_value(node: str, name: str):
    """A parameter's value in config/<node>.yaml, read here with PyYAML (not the package's reader)."""
    doc = yaml.safe_load((config_dir() / f"{node}.yaml").read_text())
    return doc[f"/**/{node}"]["ros__parameters"][name]


def _lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.strip()]


def _wait_running(p: rh.RosProcess, timeout: float = START_TIMEOUT) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if "running " in p.output():
            return
        if not p.alive():
            pytest.fail(f"{p.name} exited with {p.returncode} before running:\n{p.tail()}")
        time.sleep(0.2)
    pytest.fail(f"{p.name} not running after {timeout} s:\n{p.tail()}")


def _killpg(p: rh.RosProcess, sig: int) -> None:
    try:
        os.killpg(p.pid, sig)
    except ProcessLookupError:
        pass


def _stop_repeatedly(procs: list[tuple[rh.RosProcess, int]], timeout: float = 60.0) -> dict[str, int | None]:
    """Send each process its signal, then again every 0.1 s while it lives: Ctrl-C of ``ros2 launch``
    is the terminal's SIGINT and launch's own, and a user presses Ctrl-C more than once; none of them,
    whenever it comes (start-up, clean-up, interpreter exit), may make the node fail."""
    for p, sig in procs:
        _killpg(p, sig)
    end = time.monotonic() + timeout
    while time.monotonic() < end and any(p.alive() for p, _ in procs):
        time.sleep(0.1)
        for p, sig in procs:
            if p.alive():
                _killpg(p, sig)
    return {f"{p.name} ({signal.Signals(sig).name})": p.wait(1.0) for p, sig in procs}


# -- start-up failures -------------------------------------------------------------------


def _startup_cases(tmp: Path) -> list[tuple[str, list[str], int, list[str]]]:
    not_yaml = tmp / "not_yaml.yaml"
    not_yaml.write_text("/**/rig_tf_publisher:\n  ros__parameters: [\n")
    int_for_double = tmp / "int_for_double.yaml"
    int_for_double.write_text("/**/rig_tf_publisher:\n  ros__parameters:\n    magnification: 2\n")
    missing = tmp / "no_such_file.yaml"
    return [
        ("missing params file", ["--params-file", str(missing)], 1,
         [f"--params-file {missing}", "no such file"]),
        ("params file not YAML", ["--params-file", str(not_yaml)], 1,
         [f"--params-file {not_yaml}", "not valid YAML", "fix the file"]),
        ("int for a double in a file", ["--params-file", str(int_for_double)], 1,
         ["parameter 'magnification' of node 'rig_tf_publisher' is a double; write 2.0, not 2",
          f"--params-file {int_for_double}", "start the node again"]),
        ("int for a double with -p", ["-p", "magnification:=2"], 1,
         ["is a double; write 2.0, not 2", "-p magnification:=2"]),
        ("out of range with -p", ["-p", "publish_period:=5.0"], 1,
         ["parameter 'publish_period' of node 'rig_tf_publisher' = 5.0", "above its range", "-p publish_period:=5.0"]),
    ]


@needs_ros
def test_each_start_up_failure_is_one_line_and_a_nonzero_exit(ros_processes, tmp_path):
    cases = _startup_cases(tmp_path)
    procs = [(case, ros_processes.node(NODE, "/hb_err", ros_args=args)) for case in cases
             for args in [case[1]]]
    for (what, _args, code, says), p in procs:
        rc = p.wait(START_TIMEOUT)
        out = p.output()
        assert rc == code, f"{what}: exit {rc}, expected {code}:\n{out}"
        assert "Traceback" not in out, f"{what}:\n{out}"
        lines = _lines(out)
        assert len(lines) == 1, f"{what}: {len(lines)} lines:\n{out}"
        for s in says:
            assert s in lines[0], f"{what}: {s!r} not in {lines[0]!r}"
        assert NODE in lines[0]


@needs_ros
def test_a_python_without_rosbags_says_how_to_rebuild_and_exits_2(ros_processes, tmp_path):
    (tmp_path / "sitecustomize.py").write_text(NO_ROSBAGS)
    env = rh.child_env({"PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"})
    p = ros_processes.start(rh.node_command(NODE, "/hb_err"), name=NODE, env=env)
    rc = p.wait(START_TIMEOUT)
    out = p.output()
    assert rc == 2 and "Traceback" not in out, out
    (line,) = _lines(out)
    assert line.startswith(f"{NODE}: error: ") and "'rosbags'" in line
    assert "python3 -m colcon build" in line and "README" in line


def test_node_modules_import_without_rosbags(tmp_path):
    """rosbags is imported where the typestore is built: every node module imports without it."""
    (tmp_path / "sitecustomize.py").write_text(NO_ROSBAGS)
    code = "import importlib, sys\n" + "".join(
        f"importlib.import_module('hubbeam_ros.nodes.{n.name}')\n" for n in GRAPH
    ) + "assert not [m for m in sys.modules if m.startswith('rosbags')], 'rosbags imported'\n"
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{ROOT}")
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    # and the typestore, which needs it, says so as an ImportError naming rosbags
    r = subprocess.run([sys.executable, "-c", "from hubbeam_ros.nodes.messages import typestore; typestore()"],
                       env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode != 0 and "No module named 'rosbags" in r.stderr


# -- stops ---------------------------------------------------------------------------------


@needs_ros
def test_every_node_exits_0_on_ctrl_c_or_sigterm_while_the_graph_runs(ros_processes):
    ns = f"/hb_stop_{os.getpid()}"
    nodes = [n.name for n in graph_nodes(simulated=True)]
    procs = {name: ros_processes.node(name, ns) for name in nodes}
    for p in procs.values():
        _wait_running(p)
    time.sleep(2.0)  # plant_sim's 1 kHz samples flow through drivers, controllers, supervisor
    # rig_tf_publisher (1 kHz strain in, 50 Hz /tf out) restarted and stopped again and again
    bad = []
    for k in range(4):
        p = procs.pop(NODE) if NODE in procs else ros_processes.node(NODE, ns)
        _wait_running(p)
        time.sleep(0.1 * k)
        ((what, rc),) = _stop_repeatedly([(p, signal.SIGTERM if k % 2 else signal.SIGINT)]).items()
        if rc != 0 or "Traceback" in p.output():
            bad.append(f"{what}, stop {k + 1}: exit {rc}\n{p.tail(15)}")
    rest = [(p, signal.SIGTERM if i % 2 else signal.SIGINT) for i, p in enumerate(procs.values())]
    for (p, _), (what, rc) in zip(rest, _stop_repeatedly(rest).items()):
        if rc != 0 or "Traceback" in p.output():
            bad.append(f"{what}: exit {rc}\n{p.tail(15)}")
    assert not bad, "\n".join(bad)


# -- run-time parameters ------------------------------------------------------------------------


@needs_ros
def test_a_set_refused_after_the_component_check_changes_nothing():
    """The binding checks in on-set and applies in post-set: when another on-set callback (run after
    the binding's) refuses the set, the component and its timer keep their values."""
    import rclpy
    from rcl_interfaces.msg import SetParametersResult
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    from hubbeam_ros.nodes.messages import typestore
    from hubbeam_ros.nodes.rig_tf_publisher import RigTfPublisher
    from hubbeam_ros.parameters import ParameterError, node_defaults
    from hubbeam_ros.runtime import rclpy_binding as rb

    class Checked(RigTfPublisher):
        applied: list = []

        def validate(self, params):
            if params["magnification"] > 100.0:
                raise ParameterError("magnification above 100 hides the rig")

        def on_parameters(self, changed):
            self.applied.append(dict(changed))

    period0 = _file_value(NODE, "publish_period")
    ctx = Context()
    rclpy.init(context=ctx, args=[])
    try:
        node = Node(NODE, context=ctx, namespace="/hb_params")
        comp = Checked(rb.declare_parameters(node, Checked.parameters, node_defaults(NODE, Checked.parameters)))
        # registered first, so rclpy runs it after the binding's callback (callbacks are prepended)
        node.add_on_set_parameters_callback(lambda ps: SetParametersResult(
            successful=not any(p.name == "use_sim_time" for p in ps), reason="vetoed by another callback"))
        b = rb.ComponentBinding(node, comp, rb.MessageConverters(typestore()))

        r = node.set_parameters_atomically([Parameter("publish_period", value=0.1),
                                            Parameter("use_sim_time", value=False)])
        assert not r.successful and "vetoed" in r.reason
        assert comp.params["publish_period"] == period0 and comp.applied == []
        assert b.timer.timer_period_ns == round(period0 * 1e9)
        assert node.get_parameter("publish_period").value == period0

        r = node.set_parameters_atomically([Parameter("publish_period", value=0.1),
                                            Parameter("magnification", value=500.0)])
        assert not r.successful and "hides the rig" in r.reason  # the component's own check
        assert comp.params["publish_period"] == period0 and comp.applied == []

        r = node.set_parameters_atomically([Parameter("publish_period", value=0.1)])
        assert r.successful
        assert comp.params["publish_period"] == 0.1 and comp.applied == [{"publish_period": 0.1}]
        assert b.timer.timer_period_ns == 100_000_000

        (r,) = node.set_parameters([Parameter("magnification", value=3)])  # rclpy: an int for a double
        assert not r.successful and comp.params["magnification"] == _file_value(NODE, "magnification")
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


# -- recording --------------------------------------------------------------------------------


def test_record_command_gives_each_recording_its_own_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    t = time.mktime((2026, 12, 16, 17, 30, 5, 0, 0, -1))
    first = record_command("hubbeam", "", now=t)
    out = first[first.index("-o") + 1]
    assert out == "bags/rosbag2_2026_12_16-17_30_05"
    Path(out).mkdir(parents=True)  # that recording exists: the next one in the same second moves on
    second = record_command("hubbeam", "", now=t)
    assert second[second.index("-o") + 1] == out + "-2"
    named = record_command("hubbeam", "bags/mine")
    assert named[named.index("-o") + 1] == "bags/mine"
    with pytest.raises(FileExistsError, match="bag directory bags/rosbag2_2026_12_16-17_30_05 exists"):
        record_command("hubbeam", out)


@needs_ros
def test_two_recordings_with_the_default_bag_both_record(ros_processes, tmp_path):
    """ros2 bag record twice with the launch default (no bag named): two bags, the second not refused."""
    dirs = []
    for _ in range(2):
        cmd = record_command(f"hb_rec_{os.getpid()}", "")
        dirs.append(tmp_path / cmd[cmd.index("-o") + 1])
        p = ros_processes.start(cmd, name="ros2-bag-record", cwd=tmp_path)
        end = time.monotonic() + 60.0
        while "Recording..." not in p.output() and p.alive() and time.monotonic() < end:
            time.sleep(0.2)
        assert p.alive(), p.output()
        p.stop()
        time.sleep(1.1)  # the next recording starts in another second (a collision gets -2 anyway)
    assert dirs[0] != dirs[1]
    for d in dirs:
        assert (d / "metadata.yaml").is_file(), f"{d}: {sorted(os.listdir(d)) if d.exists() else 'missing'}"
