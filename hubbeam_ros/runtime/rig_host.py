"""The rig host: the 1 kHz path of the graph in one rclpy process, as ros2_control runs it.

Measured on this project's 2-core machine with the real Jazzy core, one rclpy
callback with a publish costs about 100 to 300 us of CPU: a sample that passes
through ten node-to-node hops over DDS does not fit in 1 ms on two cores, in
any process layout. ros2_control's answer is the one taken here: the
hardware read, every controller's update and the hardware write run in one
loop at a fixed rate, in one process, and topics carry the results to the
outside world.

So the rig host runs several of the graph's nodes in one process. Each is a
real rclpy node (its own name under the namespace, its parameters declared
with their descriptors and parsed by rcl from ``--params-file``, its
services, ``ros2 param set`` validated by the component). Between the hosted
nodes, messages go by direct call in the order of the graph (the embedded
runtime's delivery, :class:`~hubbeam_ros.runtime.embedded.EmbeddedRuntime`),
like rclcpp's intra-process communication; every topic a hosted node
publishes is *also* published over DDS for the rest of the system (bags,
RViz, the optics bench), the 1 kHz topics that only the graph itself needs at
a divided rate (``internal_decimation``), and only while someone subscribes
(checked every :data:`LISTENER_REFRESH` s). Topics a hosted node subscribes to
but none publishes come in over DDS (for example from a node in another
process) and are delivered at the next loop step.

The loop runs on its own thread with an absolute schedule (the wall clock,
``time.monotonic``), not on an rclpy timer, so the executor's overhead stays
off the 1 kHz path; services, parameters and inbound topics run on the
executor's thread, serialised with the loop by one lock. Each hosted node's
timer fires at its period; a tick that comes late fires once, and the
missed ticks are counted as overruns (as rcl timers skip missed periods):
``plant_sim`` and the simulated DAQ then advance the rig by the whole time
elapsed, so a late loop has the physical consequence it has on the bench.

The host's own node ``rig_host`` publishes its health on ``/diagnostics``
once per ``diagnostics_period``: loop period, lateness p50/p99/max, overruns,
CPU of the process.

Run it as ``ros2 run hubbeam_ros rig_host --nodes plant_sim,encoder_driver,...
--ros-args -r __ns:=/hubbeam --params-file ...``; the launch files do.
Real time only: under ``use_sim_time`` run the nodes as separate processes
(``plant_sim`` in lock-step is then the clock).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections import deque
from typing import Any, Sequence

import numpy as np

from ..errors import HubbeamError
from ..nodes.graph import GRAPH, component_class
from ..parameters import ParamSpec, ParameterError, check_params, node_defaults
from ..realtime import freeze_startup_objects, set_realtime
from .embedded import EmbeddedRuntime

__all__ = ["main", "run_rig_host", "HOST_PARAMS", "FULL_RATE_TOPICS", "SIM_NODES", "BENCH_NODES"]

#: The graph's nodes hosted by default: the whole 1 kHz path and the TF publisher.
SIM_NODES = ("plant_sim", "encoder_driver", "strain_driver", "psd_driver", "coarse_controller",
             "fine_controller", "supervisor", "amplifier_driver", "rig_tf_publisher")
BENCH_NODES = ("daq",) + SIM_NODES[1:]

#: The contract's four topics: over DDS at every sample (while someone subscribes); plant/truth, for
#: scoring a simulated run, every truth_decimation samples.
FULL_RATE_TOPICS = ("encoder", "strain", "psd", "motor/cmd")
#: Topics at the graph's rate that only the graph needs; over DDS at a divided rate.
INTERNAL_TOPICS = ("daq/sample", "coarse/cmd", "fine/cmd", "amplifier/applied")

#: s between two looks at which of the host's DDS publishers have subscribers (a topic without is not written).
LISTENER_REFRESH = 0.1

HOST_PARAMS = (
    ParamSpec("internal_decimation", "int", "publish the graph-internal 1 kHz topics (daq/sample, coarse/cmd, "
              "fine/cmd, amplifier/applied) over DDS every this many messages (1: all)", 1, 100000, read_only=True),
    ParamSpec("truth_decimation", "int", "publish plant/truth over DDS every this many samples", 1, 100000, read_only=True),
    ParamSpec("diagnostics_period", "float", "period of the host's /diagnostics", 0.1, 60.0, unit="s"),
    ParamSpec("realtime_priority", "int", "SCHED_FIFO priority of the loop's thread, as ros2_control's "
              "controller_manager takes (0: normal scheduling); refused without the rtprio right, then a warning",
              0, 99, read_only=True),
)


class _Host:
    """The hosted components, their rclpy nodes, the DDS bridge and the real-time loop."""

    def __init__(self, rclpy: Any, names: Sequence[str], context_args: Any) -> None:
        from rclpy.node import Node

        from ..nodes.messages import typestore
        from .rclpy_binding import MessageConverters, declare_parameters, qos_profile

        self.rclpy = rclpy
        self.lock = threading.RLock()
        self.inbox: deque[tuple[str, Any]] = deque()
        self.stop = threading.Event()
        self.error: BaseException | None = None
        self.conv = MessageConverters(typestore())
        self.qos_profile = qos_profile
        self.host_node = Node("rig_host")
        hp = declare_parameters(self.host_node, HOST_PARAMS, node_defaults("rig_host", HOST_PARAMS))
        self.host_params = check_params("rig_host", HOST_PARAMS, hp)
        self.namespace = self.host_node.get_namespace()
        self.rt = EmbeddedRuntime(namespace=self.namespace)
        self.nodes: dict[str, Any] = {}
        self.comps: dict[str, Any] = {}
        by_name = {n.name: n for n in GRAPH}
        for name in names:
            if name not in by_name:
                raise HubbeamError(f"rig_host: no node '{name}' in the graph; nodes: {', '.join(by_name)}")
            cls = component_class(by_name[name])
            node = Node(cls.node_name)
            try:
                values = declare_parameters(node, cls.parameters, node_defaults(cls.node_name, cls.parameters)) if cls.parameters else {}
                comp = cls(values)
            except Exception:
                node.destroy_node()
                raise
            self.rt.add(comp, name)
            self.nodes[name], self.comps[name] = node, comp
            node.add_on_set_parameters_callback(self._on_set(name))
            node.add_post_set_parameters_callback(self._post_set(name))
            for sport in comp.services:
                node.create_service(self.conv.ros_class(sport.srvtype), sport.name, self._service(name, sport.name, sport.srvtype))
        # DDS out: every topic a hosted node publishes; DDS in: what is subscribed but not produced here
        produced: dict[str, tuple[Any, Any]] = {}
        self.publishers: dict[str, Any] = {}
        for name, comp in self.comps.items():
            for p in comp.publishes:
                full = self.rt.resolve(p.topic)
                if full in produced:
                    continue
                produced[full] = (self.nodes[name], p)
        internal = {self.rt.resolve(t) for t in INTERNAL_TOPICS}
        truth = self.rt.resolve("plant/truth")
        from .cdr import cdr_serializer

        self.listened: dict[Any, bool] = {}

        for full, (node, p) in produced.items():
            conv = self.conv[p.msgtype]
            pub = node.create_publisher(conv.ros_type, full, qos_profile(p.qos))
            div = (self.host_params["truth_decimation"] if full == truth
                   else self.host_params["internal_decimation"] if full in internal else 1)
            # published as CDR bytes (rclpy's publish_raw): the project's compiled serializer costs about
            # 1 us a message, building the rclpy message field by field tens of us
            self.rt.tap(full, self._bridge_out(pub, cdr_serializer(p.msgtype), div))
            self.publishers[full] = pub
        for name, comp in self.comps.items():
            for p in comp.subscribes:
                full = self.rt.resolve(p.topic)
                if full in produced:
                    continue
                conv = self.conv[p.msgtype]
                self.nodes[name].create_subscription(conv.ros_type, full, self._bridge_in(full, conv), qos_profile(p.qos))
        # the schedule: each hosted node's timer period
        self.periods = {n: int(round(c.period * 1e9)) for n, c in self.comps.items() if c.period is not None}
        self.order = list(self.comps)
        self.overruns = {n: 0 for n in self.periods}
        self.late_ns: deque[int] = deque(maxlen=20000)
        self.ticks = 0

    # -- rclpy callbacks (executor thread) ---------------------------------------------
    def _bridge_out(self, pub: Any, serialize: Any, div: int):
        count = [0]
        self.listened[pub] = True  # until the first look at the graph

        def fn(msg: Any, now: int) -> None:
            count[0] += 1
            if (div == 1 or count[0] % div == 1) and self.listened[pub]:
                try:
                    pub.publish(serialize(msg))
                except Exception:
                    if self.rclpy.ok():
                        raise

        return fn

    def _refresh_listeners(self) -> None:
        """Loop thread, every LISTENER_REFRESH s: which DDS publishers have a subscriber.

        (On the loop thread, a few rcl calls, rather than an executor timer: each wake of
        the executor rebuilds its wait set over every hosted node's services in Python,
        milliseconds here, with the GIL held.)

        A topic nobody subscribes to is not published (its publisher stays, so it is
        in the graph and discoverable): a DDS write costs tens of microseconds of the
        loop's millisecond, and most of the 1 kHz topics have no reader outside a
        recording. A new subscriber (``ros2 bag record``, ``ros2 topic echo``, RViz)
        gets the topic from the next look on, within LISTENER_REFRESH.
        """
        for pub in list(self.listened):
            try:
                self.listened[pub] = pub.get_subscription_count() > 0
            except Exception:  # noqa: BLE001 - shutting down
                return

    def _bridge_in(self, full: str, conv: Any):
        def cb(msg: Any) -> None:
            self.inbox.append((full, conv.from_ros(msg)))

        return cb

    def _service(self, name: str, service: str, srvtype: str):
        req_conv = self.conv[f"{srvtype}_Request"]
        res_conv = self.conv[f"{srvtype}_Response"]

        def cb(request: Any, response: Any) -> Any:
            with self.lock:
                self.rt.now = max(self.rt.now, time.time_ns())
                answer = self.rt.call(name, service, req_conv.from_ros(request))
            return res_conv.to_ros(answer)

        return cb

    def _own_changes(self, name: str, parameters: Sequence[Any]) -> dict[str, Any]:
        """The changes of ``parameters`` that belong to hosted node ``name`` (not use_sim_time, ...)."""
        from .rclpy_binding import _python_value

        own = {p.name for p in self.comps[name].parameters}
        return {p.name: _python_value(p.value) for p in parameters if p.name in own}

    def _on_set(self, name: str):
        """rclpy's on-set callback: the component checks, nothing is applied yet."""
        from rcl_interfaces.msg import SetParametersResult

        def cb(parameters: Sequence[Any]) -> Any:
            changes = self._own_changes(name, parameters)
            if changes:
                try:
                    with self.lock:
                        self.comps[name].check_parameters(changes)
                except ParameterError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
            return SetParametersResult(successful=True)

        return cb

    def _post_set(self, name: str):
        """rclpy's post-set callback: the whole set was accepted; the component applies it."""

        def cb(parameters: Sequence[Any]) -> None:
            changes = self._own_changes(name, parameters)
            if changes:
                comp = self.comps[name]
                with self.lock:
                    comp.apply_parameters(comp.check_parameters(changes))
                    if comp.period is not None:
                        self.periods[name] = int(round(comp.period * 1e9))

        return cb

    # -- the loop (its own thread) ---------------------------------------------------------
    def loop(self) -> None:
        try:
            self._loop()
        except BaseException as exc:  # noqa: BLE001 - reported by main
            self.error = exc
            self.stop.set()

    def _loop(self) -> None:
        self.scheduling = set_realtime(int(self.host_params["realtime_priority"]))
        if not self.scheduling.startswith("fifo"):
            self.host_node.get_logger().warning(f"loop thread: {self.scheduling}")
        mono0 = time.monotonic_ns()
        wall0 = time.time_ns()
        nxt = {n: p for n, p in self.periods.items()}  # relative to the start
        diag_every = int(self.host_params["diagnostics_period"] * 1e9)
        next_diag = diag_every
        refresh_every = int(LISTENER_REFRESH * 1e9)
        next_refresh = 0
        cpu0 = time.process_time()
        while not self.stop.is_set():
            due = min(nxt.values()) if nxt else diag_every
            delay = (mono0 + due - time.monotonic_ns()) * 1e-9
            if delay > 0:
                time.sleep(delay)
            rel = time.monotonic_ns() - mono0
            now = wall0 + rel  # ROS time (use_sim_time false): the system clock, stepped with the monotonic one
            with self.lock:
                while self.inbox:
                    topic, msg = self.inbox.popleft()
                    self.rt.now = max(self.rt.now, now)
                    self.rt.inject(topic, msg, self.rt.now, publisher="<dds>")
                for n in self.order:
                    if n not in nxt or nxt[n] > rel:
                        continue
                    p = self.periods[n]
                    late = rel - nxt[n]
                    if n == self.order[0] or n == "daq" or n == "plant_sim":
                        self.late_ns.append(late)
                    missed = late // p
                    self.overruns[n] += missed
                    nxt[n] += (missed + 1) * p
                    self.rt.fire_timer(n, max(now, self.rt.now))
                self.ticks += 1
                if rel >= next_refresh:
                    next_refresh = rel + refresh_every
                    self._refresh_listeners()
                if rel >= next_diag:
                    next_diag += diag_every
                    self._diagnostics(now, rel, time.process_time() - cpu0)

    def _diagnostics(self, now: int, rel: int, cpu_s: float) -> None:
        from ..nodes import messages as M

        late = np.asarray(self.late_ns, dtype=float) * 1e-6 if self.late_ns else np.zeros(1)
        vals = {
            "nodes": ",".join(self.order),
            "loop_lateness_p50_ms": f"{np.percentile(late, 50):.3f}",
            "loop_lateness_p99_ms": f"{np.percentile(late, 99):.3f}",
            "loop_lateness_max_ms": f"{late.max():.3f}",
            "overruns": sum(self.overruns.values()),
            **{f"overruns_{n}": k for n, k in self.overruns.items() if k},
            "cpu_fraction": f"{cpu_s / max(rel * 1e-9, 1e-9):.3f}",
            "scheduling": getattr(self, "scheduling", "?"),
        }
        level = "warn" if sum(self.overruns.values()) else "ok"
        msg = M.diagnostic_array(now, [("hubbeam: rig_host", level, "loop running", vals, "hubbeam")])
        pub = self.publishers.get("/diagnostics")
        if pub is None:
            pub = self.publishers["/diagnostics"] = self.host_node.create_publisher(
                self.conv[M.DIAGNOSTIC_ARRAY].ros_type, "/diagnostics", self.qos_profile("reliable"))
        pub.publish(self.conv[M.DIAGNOSTIC_ARRAY].to_ros(msg))  # once a second: the converter is fine

    def destroy(self) -> None:
        from ..nodes._hardware import close_all

        close_all()
        for node in list(self.nodes.values()) + [self.host_node]:
            try:
                node.destroy_node()
            except Exception:  # noqa: BLE001 - shutting down
                pass


def _quiet_interpreter() -> None:
    """Keep the interpreter's own pauses off the 1 kHz loop.

    * Everything built at start-up goes to the collector's permanent
      generation (:func:`~hubbeam_ros.realtime.freeze_startup_objects`:
      a full collection of it took 71-75 ms here, seventy samples).
    * The GIL changes hands every 0.5 ms instead of 5 ms, so a callback on the
      executor's thread (a service, a parameter, an inbound topic) delays a
      loop step by at most that much.
    """
    freeze_startup_objects()
    sys.setswitchinterval(0.0005)


def _parse(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    ap = argparse.ArgumentParser(prog="rig_host", description="Host the graph's 1 kHz path in one rclpy process.")
    ap.add_argument("--nodes", default=",".join(SIM_NODES),
                    help=f"comma-separated graph nodes to host (default: the simulated graph: {','.join(SIM_NODES)}; "
                         f"bench: {','.join(BENCH_NODES)})")
    ours, ros = [], []
    it = list(argv)
    if "--ros-args" in it:
        i = it.index("--ros-args")
        ours, ros = it[:i], it[i:]
    else:
        ours = it
    return ap.parse_args(ours), ros


def run_rig_host(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run hubbeam_ros rig_host``; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    opts, ros_args = _parse(argv)
    names = [n.strip() for n in opts.nodes.split(",") if n.strip()]
    try:
        import rclpy
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    except ImportError as exc:
        from .rclpy_binding import RCLPY_MISSING

        print(f"rig_host: {RCLPY_MISSING} ({exc})", file=sys.stderr)
        return 2
    from .rclpy_binding import _StopSignals, missing_module_message

    stop = _StopSignals()  # SIGINT/SIGTERM noted, never raised: no traceback at any point of a stop
    stop.install()
    host = None
    th = None
    code = 0
    try:
        rclpy.init(args=["rig_host", *ros_args])
        host = _Host(rclpy, names, None)
        ex = SingleThreadedExecutor()
        for node in list(host.nodes.values()) + [host.host_node]:
            ex.add_node(node)
        host.host_node.get_logger().info(
            f"hosting {', '.join(host.order)} under {host.namespace} (loop on its own thread; DDS for the outside)")
        for name in host.order:
            host.rt.node(name).warm_up()  # what a callback would otherwise import or compute first in mid-run
        _quiet_interpreter()
        # the executor's thread holds the GIL for each service, parameter or inbound topic: at the
        # loop's priority, so that no ordinary thread can preempt it while the loop waits for the GIL
        set_realtime(int(host.host_params["realtime_priority"]))
        th = threading.Thread(target=host.loop, name="rig_host_loop", daemon=True)
        th.start()
        while rclpy.ok() and not host.stop.is_set():
            # each wake rebuilds the executor's wait set (milliseconds of Python with the GIL, here):
            # woken by services, parameters and inbound topics; a stop shuts the context and wakes it too
            ex.spin_once(timeout_sec=1.0)
        host.stop.set()
        th.join(timeout=2.0)
        if host.error is not None:
            raise host.error
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ImportError as exc:  # a package the hosted nodes need (rosbags, control) is not in this Python
        print(f"rig_host: {missing_module_message(exc)}", file=sys.stderr)
        code = 2
    except Exception as exc:  # noqa: BLE001
        name = type(exc).__name__
        if not rclpy.ok() or stop.signalled is not None:  # a SIGINT/SIGTERM while starting (rclpy's handler shut the context): a stop
            code = 0
        elif isinstance(exc, (ParameterError, HubbeamError)):
            print(f"rig_host: {exc}", file=sys.stderr)
            code = 1
        elif name in ("ParameterException", "InvalidParameterTypeException", "InvalidParameterValueException",
                      "RCLError", "ParameterNotDeclaredException", "ParameterUninitializedException"):
            # rclpy's own parameter and rcl errors: one line, no traceback
            print(f"rig_host: {name}: {exc}", file=sys.stderr)
            code = 1
        else:
            raise
    finally:
        if host is not None:
            host.stop.set()
            if th is not None:
                th.join(timeout=5.0)  # the loop stops publishing before its nodes go
            host.destroy()
        try:
            rclpy.try_shutdown()
        except Exception:  # noqa: BLE001
            pass
        stop.restore()
    return code


def main(args: Sequence[str] | None = None) -> int:
    return run_rig_host(args)


if __name__ == "__main__":
    sys.exit(main())
