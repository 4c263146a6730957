"""Real ROS 2 in the tests: node processes, ``ros2 launch``, and an in-test rclpy probe.

Used by the ``test_ros_*_real.py`` modules (and whoever adds tests for new
nodes). What it offers:

* :func:`skip_reason` -- why the real-ROS tests cannot run here, or None.
  ``make test`` sources the ROS 2 core (``.ros2-jazzy/activate.sh`` from
  ``../shared/ros2-jazzy``, or ``/opt/ros/jazzy``) and the workspace
  ``.ros-ws/install/setup.bash`` (``make ros-ws``); without them the tests
  skip with the reason.
* :func:`node_command` -- the command line ``ros2 run hubbeam_ros <node>
  --ros-args -r __ns:=/<ns> --params-file <installed config/<node>.yaml>``,
  or the same arguments on the installed executable itself (what ``ros2
  run`` execs); :func:`launch_command` -- ``ros2 launch hubbeam_ros <file>``.
* :class:`RosProcess` -- one child process in its own process group, output
  to a log file; :meth:`RosProcess.stop` sends SIGINT to the group (as Ctrl-C
  does), then SIGTERM, then SIGKILL after timeouts, and kills any descendant
  left behind, so that no process outlives the test. :class:`Processes`
  (the ``ros_processes`` fixture of ``conftest.py``) stops every process of a
  test at teardown, also when the test fails; the outputs of the processes a
  failed test ran are added to its report (conftest's makereport hook).
* :class:`Probe` -- an rclpy node of the test in its own context: wait for a
  node / topic / service, collect messages, call services, get, describe and
  set parameters of another process's node through its parameter services.

Every session runs on its own ``ROS_DOMAIN_ID`` (conftest picks a free one
and exports it to the child processes); DDS stays on this machine
(``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, and the core's loopback-only
Cyclone DDS configuration).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

PACKAGE = "hubbeam_ros"

#: Every RosProcess started in this session (conftest reports and reaps from it).
STARTED: list["RosProcess"] = []


# -- is real ROS here? -----------------------------------------------------------------


def skip_reason() -> str | None:
    """Why the real-ROS tests cannot run in this environment; None when they can."""
    off = os.environ.get("HUBBEAM_ROS_TESTS_REASON")
    if off:
        return off
    how = ("`make test` sources the ROS 2 core and the workspace .ros-ws (built by `make ros-ws`); "
           "by hand: . .ros2-jazzy/activate.sh; . .ros-ws/install/setup.bash")
    try:
        import rclpy  # noqa: F401
    except ImportError as exc:
        return f"rclpy (ROS 2 Jazzy) not importable ({exc}); {how}"
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_prefix
    except ImportError as exc:
        return f"ament_index_python not importable ({exc}); {how}"
    for pkg in (PACKAGE, "hubbeam_msgs"):
        try:
            get_package_prefix(pkg)
        except PackageNotFoundError:
            return f"ROS package {pkg} is not in a sourced workspace (AMENT_PREFIX_PATH); {how}"
    if shutil.which("ros2", path=child_env()["PATH"]) is None:
        return f"the ros2 command line is not on PATH; {how}"
    return None


def domain_id() -> int:
    """This session's ROS domain (conftest sets ``ROS_DOMAIN_ID``)."""
    return int(os.environ["ROS_DOMAIN_ID"])


def child_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """Environment of a child process: this one's, the venv first on PATH, output unbuffered."""
    env = dict(os.environ)
    venv_bin = os.path.dirname(sys.executable)  # ros2 runs on `python3` from PATH: the venv's
    env["PATH"] = venv_bin + os.pathsep + env.get("PATH", "")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_LOGGING_BUFFERED_STREAM"] = "0"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    env.update(extra or {})
    return env


# -- installed files and command lines -------------------------------------------------


def package_prefix() -> Path:
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix(PACKAGE))


def share_dir() -> Path:
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory(PACKAGE))


def installed_config(node: str) -> Path:
    """The installed parameter file of ``node``: <prefix>/share/hubbeam_ros/config/<node>.yaml."""
    return share_dir() / "config" / f"{node}.yaml"


def executable(node: str) -> Path:
    """The installed executable of ``node`` (<prefix>/lib/hubbeam_ros/<node>, as ``ros2 run`` finds it)."""
    return package_prefix() / "lib" / PACKAGE / node


def _literal(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_literal(v) for v in value) + "]"
    return str(value)


def node_command(node: str, namespace: str, *, params: dict[str, Any] | None = None,
                 params_file: Path | str | None = None, via_ros2_run: bool = False,
                 ros_args: Iterable[str] = ()) -> list[str]:
    """Command line that starts ``node`` as ``ros2 run hubbeam_ros <node>`` does.

    ``params`` are added as ``-p name:=value`` after the parameter file (they win).
    """
    args = ["--ros-args", "-r", f"__ns:={namespace}",
            "--params-file", str(params_file or installed_config(node))]
    for name, value in (params or {}).items():
        args += ["-p", f"{name}:={_literal(value)}"]
    args += list(ros_args)
    head = ["ros2", "run", PACKAGE, node] if via_ros2_run else [str(executable(node))]
    return head + args


def launch_command(launch_file: str, **arguments: Any) -> list[str]:
    """``ros2 launch hubbeam_ros <launch_file> name:=value ...``."""
    return ["ros2", "launch", PACKAGE, launch_file] + [f"{k}:={_literal(v)}" for k, v in arguments.items()]


# -- processes -------------------------------------------------------------------------


def _default_sigint() -> None:
    # A shell that starts pytest in the background (CI, `cmd &`) ignores SIGINT, and an
    # ignored signal stays ignored across exec: the child would never see our SIGINT.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


class RosProcess:
    """A child process in its own process group (session), its output in a log file."""

    def __init__(self, cmd: list[str], name: str | None = None, env: dict[str, str] | None = None,
                 cwd: str | Path | None = None) -> None:
        self.cmd = list(cmd)
        self.name = name or Path(cmd[0]).name
        self.log_path = Path(tempfile.mkstemp(prefix=f"hubbeam-{self.name}-", suffix=".log")[1])
        self._log = open(self.log_path, "wb")
        self.started_at = time.monotonic()
        self.stopped_at: float | None = None
        self.stop_signals: list[str] = []  # the signals stop() had to send
        self.popen = subprocess.Popen(self.cmd, stdin=subprocess.DEVNULL, stdout=self._log,
                                      stderr=subprocess.STDOUT, env=env or child_env(),
                                      cwd=cwd, start_new_session=True, preexec_fn=_default_sigint)
        self.pid = self.popen.pid
        STARTED.append(self)

    def __repr__(self) -> str:
        return f"<RosProcess {self.name} pid {self.pid} rc {self.popen.returncode}>"

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def alive(self) -> bool:
        return self.popen.poll() is None

    def output(self) -> str:
        if not self._log.closed:
            self._log.flush()
        return self.log_path.read_text(encoding="utf-8", errors="replace")

    def tail(self, lines: int = 40) -> str:
        return "\n".join(self.output().splitlines()[-lines:])

    def descendants(self) -> list[Any]:
        """The live descendants (psutil.Process), in any process group."""
        import psutil

        try:
            return psutil.Process(self.pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return []

    def _signal_group(self, sig: int) -> None:
        try:
            os.killpg(self.pid, sig)
        except ProcessLookupError:
            pass

    def signal(self, sig: int = signal.SIGINT) -> None:
        """Send ``sig`` to this process only (not its group)."""
        if self.alive():
            self.popen.send_signal(sig)

    def wait(self, timeout: float) -> int | None:
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            return None

    def stop(self, sigint_timeout: float = 15.0, sigterm_timeout: float = 5.0) -> int | None:
        """SIGINT to the whole group, then SIGTERM, then SIGKILL; no descendant survives.

        Returns the process's exit code. :attr:`stop_signals` tells which signals were needed.
        """
        import psutil

        left = self.descendants()
        if self.alive():
            for sig, timeout in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, sigterm_timeout),
                                 (signal.SIGKILL, 5.0)):
                self.stop_signals.append(sig.name)
                self._signal_group(sig)
                if self.wait(timeout) is not None:
                    break
        # whatever is left of the group or of the descendants (a child that made its own session)
        self._signal_group(signal.SIGKILL)
        left = [p for p in left if p.is_running()]
        for p in left:
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass
        psutil.wait_procs(left, timeout=5.0)
        if self.stopped_at is None:
            self.stopped_at = time.monotonic()
        self._log.close()
        return self.popen.returncode


class Processes:
    """The processes of one test: started through it, all stopped at :meth:`stop_all`."""

    def __init__(self) -> None:
        self.procs: list[RosProcess] = []

    def start(self, cmd: list[str], name: str | None = None, **kwargs: Any) -> RosProcess:
        # not the source tree: a node must find its files where the workspace installed them
        kwargs.setdefault("cwd", tempfile.gettempdir())
        proc = RosProcess(cmd, name, **kwargs)
        self.procs.append(proc)
        return proc

    def node(self, node: str, namespace: str, **kwargs: Any) -> RosProcess:
        """Start ``node`` (see :func:`node_command` for the keywords)."""
        return self.start(node_command(node, namespace, **kwargs), name=node)

    def launch(self, launch_file: str, **arguments: Any) -> RosProcess:
        return self.start(launch_command(launch_file, **arguments), name=f"launch-{launch_file}")

    def outputs(self) -> str:
        return "\n".join(f"--- {p.name} (pid {p.pid}, rc {p.returncode}): {' '.join(p.cmd)}\n{p.tail(60)}"
                         for p in self.procs)

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            p.stop()


def stop_everything() -> None:
    """Stop every process this session started (end of session, interrupted runs)."""
    for p in STARTED:
        if p.stopped_at is None:
            p.stop(sigint_timeout=5.0)


# -- the test's own rclpy node -----------------------------------------------------------


@dataclass
class Collected:
    """Messages received on one topic, with the monotonic time each arrived."""

    topic: str
    messages: list[Any] = field(default_factory=list)
    arrived: list[float] = field(default_factory=list)
    subscription: Any = None

    def __len__(self) -> int:
        return len(self.messages)

    def rate(self) -> float:
        """Messages per second between the first and the last arrival."""
        if len(self.arrived) < 2:
            return 0.0
        return (len(self.arrived) - 1) / (self.arrived[-1] - self.arrived[0])


def stamp_ns(msg: Any) -> int:
    s = msg.header.stamp
    return s.sec * 1_000_000_000 + s.nanosec


class Probe:
    """An rclpy node of the test, in its own context on this session's domain.

    Each wait spins the probe's executor until the condition holds or the
    timeout expires (AssertionError naming what was awaited, with the tail of
    the processes' output when ``processes`` is given).
    """

    def __init__(self, name: str = "hubbeam_test_probe", processes: Processes | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.processes = processes
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id())
        self.node = Node(f"{name}_{os.getpid()}", context=self.context, namespace="/hubbeam_test")
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._clients: dict[tuple[str, str], Any] = {}

    def close(self) -> None:
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "Probe":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    # waiting
    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.01, max(0.0, end - time.monotonic())))

    def spin_until(self, condition: Callable[[], bool], timeout: float, what: str,
                   each: Callable[[], None] | None = None, period: float = 0.01) -> None:
        end = time.monotonic() + timeout
        while True:
            if condition():
                return
            if time.monotonic() > end:
                break
            if each is not None:
                each()
            self.executor.spin_once(timeout_sec=period)
        dead = [p for p in (self.processes.procs if self.processes else []) if not p.alive()]
        msg = f"timed out after {timeout:.0f} s waiting for {what}"
        if dead:
            msg += "; exited: " + ", ".join(f"{p.name} (rc {p.returncode})" for p in dead)
        if self.processes is not None:
            msg += "\n" + self.processes.outputs()
        raise AssertionError(msg)

    def node_names(self) -> set[str]:
        """Fully qualified names of the nodes in the graph."""
        return {(ns.rstrip("/") + "/" + n) for n, ns in self.node.get_node_names_and_namespaces()}

    def wait_for_nodes(self, fqns: Iterable[str], timeout: float = 60.0) -> None:
        want = set(fqns)
        self.spin_until(lambda: want <= self.node_names(), timeout,
                        f"nodes {sorted(want - self.node_names())}", period=0.1)

    def wait_for_publishers(self, topic: str, count: int = 1, timeout: float = 60.0) -> None:
        self.spin_until(lambda: self.node.count_publishers(topic) >= count, timeout,
                        f"{count} publisher(s) on {topic}", period=0.05)

    def wait_for_service(self, srv_type: Any, name: str, timeout: float = 60.0) -> Any:
        client = self.client(srv_type, name)
        self.spin_until(client.service_is_ready, timeout, f"service {name}", period=0.05)
        return client

    # topics
    def subscribe(self, topic: str, msg_type: Any, qos: Any = None) -> Collected:
        from rclpy.qos import qos_profile_sensor_data

        box = Collected(topic)

        def got(msg: Any) -> None:
            box.messages.append(msg)
            box.arrived.append(time.monotonic())

        box.subscription = self.node.create_subscription(
            msg_type, topic, got, qos if qos is not None else qos_profile_sensor_data)
        return box

    def unsubscribe(self, box: Collected) -> None:
        """Stop collecting into ``box``."""
        if box.subscription is not None:
            self.node.destroy_subscription(box.subscription)
            box.subscription = None

    def collect(self, topic: str, msg_type: Any, *, count: int | None = None, duration: float | None = None,
                timeout: float = 30.0, qos: Any = None) -> Collected:
        """Messages on ``topic``: ``count`` of them (within ``timeout``), or all within ``duration``.

        The subscription ends when this returns.
        """
        box = self.subscribe(topic, msg_type, qos)
        try:
            if count is not None:
                self.spin_until(lambda: len(box) >= count, timeout, f"{count} messages on {topic} (got {len(box)})")
            else:
                self.spin_for(duration if duration is not None else 1.0)
        finally:
            self.unsubscribe(box)
        return box

    # services and parameters
    def client(self, srv_type: Any, name: str) -> Any:
        key = (srv_type.__name__, name)
        if key not in self._clients:
            self._clients[key] = self.node.create_client(srv_type, name)
        return self._clients[key]

    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 30.0) -> Any:
        client = self.wait_for_service(srv_type, name, timeout)
        future = client.call_async(request)
        self.spin_until(future.done, timeout, f"the answer of {name}")
        if future.exception() is not None:
            raise future.exception()
        return future.result()

    def get_parameters(self, node: str, names: Iterable[str]) -> dict[str, Any]:
        """{name: Python value} of ``node``'s parameters (``<node>/get_parameters``)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        names = list(names)
        res = self.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=names))
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}

    def get_parameter_types(self, node: str, names: Iterable[str]) -> dict[str, int]:
        """{name: rcl_interfaces/msg/ParameterType} of ``node``'s parameters (0: not set)."""
        from rcl_interfaces.srv import GetParameters

        names = list(names)
        res = self.call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=names))
        return {n: v.type for n, v in zip(names, res.values)}

    def list_parameters(self, node: str) -> list[str]:
        from rcl_interfaces.srv import ListParameters

        return list(self.call(ListParameters, f"{node}/list_parameters", ListParameters.Request()).result.names)

    def describe_parameters(self, node: str, names: Iterable[str]) -> dict[str, Any]:
        from rcl_interfaces.srv import DescribeParameters

        names = list(names)
        res = self.call(DescribeParameters, f"{node}/describe_parameters", DescribeParameters.Request(names=names))
        return dict(zip(names, res.descriptors))

    def set_parameters(self, node: str, values: dict[str, Any]) -> dict[str, Any]:
        """{name: SetParametersResult} of setting each value (``<node>/set_parameters``)."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        req = SetParameters.Request(parameters=[Parameter(n, value=v).to_parameter_msg() for n, v in values.items()])
        res = self.call(SetParameters, f"{node}/set_parameters", req)
        return dict(zip(values, res.results))

    # graph introspection
    def endpoints(self, topic: str, node_fqn: str | None = None) -> dict[str, list[Any]]:
        """{'pub': [...], 'sub': [...]} TopicEndpointInfo on ``topic`` (of ``node_fqn`` only if given)."""
        def mine(infos: list[Any]) -> list[Any]:
            if node_fqn is None:
                return list(infos)
            return [i for i in infos
                    if (i.node_namespace.rstrip("/") + "/" + i.node_name) == node_fqn]
        return {"pub": mine(self.node.get_publishers_info_by_topic(topic)),
                "sub": mine(self.node.get_subscriptions_info_by_topic(topic))}

