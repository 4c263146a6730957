"""``make ros-demo``: the graph on real rclpy over DDS, launched, watched, scored, stopped.

    python -m hubbeam_ros.runtime.ros_demo [--graph sim|bench] [--layout rig|nodes|lockstep]
        [--duration 40] [--initial-angle 0.3] [--seed 0] [--plant MODULE:FACTORY] [--out bags/ros-demo]

Starts ``ros2 launch hubbeam_ros <graph>.launch.py`` in its own process group
(the environment must have ROS sourced and the workspace's ``install/setup.bash``),
watches the graph from an observer node of its own (``plant/truth`` for the
true spot, ``pointing/status`` for the phase, ``/diagnostics`` for the nodes'
health reports), measures the CPU of every process of the launch, then stops
the launch with SIGINT (SIGKILL after a grace period, so that nothing is
left behind) and writes ``summary.json``: the keys of ``hubbeam sim --json``
(scored on the stand-in's true spot, times from the plant's first sample),
plus ``latency`` (per hop, from the nodes' own reports), ``samples`` (lost,
held, overruns), ``cpu`` (fraction of one core per process) and ``layout``.

``--duration`` is simulated time: wall time in the real-time layouts, the
plant's clock in lock-step. The bench graph starts idle, as on the bench;
``--point-delay`` s after the DAQ's first sample the observer calls
``point`` (the summary's times count from that first sample, and
``point_called_at`` says when pointing began). ``--excite-at T`` calls the
supervisor's ``excite`` T s into the run (the identification experiment; the
answer goes in the summary under ``excite``): with ``--record``, ``hubbeam
identify OUT/bag`` reads the experiment as the rig's graph recorded it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

__all__ = ["main", "run_demo"]


def _launch_cmd(a: argparse.Namespace) -> list[str]:
    ns = a.namespace
    if a.graph == "sim":
        return ["ros2", "launch", "hubbeam_ros", "sim.launch.py", f"namespace:={ns}", f"seed:={a.seed}",
                f"initial_angle:={a.initial_angle}", f"plant:={a.plant}", f"layout:={a.layout}",
                f"physics:={a.physics}", f"loop_latency:={a.loop_latency}"] + _record_args(a)
    daq = (f"hubbeam_ros.rig.sim_daq:make_sim_daq,seed={a.seed},initial_angle={a.initial_angle},plant={a.plant},"
           f"process={1 if a.physics == 'process' else 0}")
    # as on the bench: the graph comes up idle, and the operator asks for pointing (see run_demo)
    return ["ros2", "launch", "hubbeam_ros", "bench.launch.py", f"namespace:={ns}", f"daq:={daq}", "autostart:=false"] \
        + _record_args(a)


def _security(a: argparse.Namespace) -> tuple[dict[str, str], list[str]]:
    """``--keystore DIR``: the graph under SROS2 (hubbeam_ros/security.py): the environment of the launch,
    and this observer's ``--ros-args`` (the tools' enclave). A keystore not made yet is generated from
    the graph's policy for this namespace (``ros2 security generate_artifacts``)."""
    env = dict(os.environ)
    if not a.keystore:
        return env, []
    from ..security import enclave, policy_xml

    ks = Path(a.keystore).resolve()
    if not (ks / "enclaves").is_dir():
        ks.mkdir(parents=True, exist_ok=True)
        (ks / "policy.xml").write_text(policy_xml(a.namespace))
        gen = subprocess.run(["ros2", "security", "generate_artifacts", "-k", str(ks), "-p", str(ks / "policy.xml")],
                             capture_output=True, text=True)
        if gen.returncode != 0:
            raise RuntimeError(f"ros2 security generate_artifacts failed for {ks}: {gen.stderr.strip()[-500:]}")
        print(f"ros-demo: keystore {ks} generated from the graph's policy for /{a.namespace.strip('/')}", file=sys.stderr)
    env.update(ROS_SECURITY_KEYSTORE=str(ks), ROS_SECURITY_ENABLE="true", ROS_SECURITY_STRATEGY="Enforce")
    os.environ.update(ROS_SECURITY_KEYSTORE=str(ks), ROS_SECURITY_ENABLE="true", ROS_SECURITY_STRATEGY="Enforce")
    return env, ["--ros-args", "--enclave", enclave("tools")]


def _record_args(a: argparse.Namespace) -> list[str]:
    """``--record``: every topic to ``OUT/bag`` with ``ros2 bag record`` (the launch files' record:=true)."""
    return ["record:=true", f"bag:={Path(a.out).resolve() / 'bag'}"] if a.record else []


def _processes(root_pid: int) -> list[Any]:
    import psutil

    try:
        return psutil.Process(root_pid).children(recursive=True)
    except psutil.Error:
        return []


def _proc_name(p: Any) -> str:
    try:
        cmd = p.cmdline()
    except Exception:  # noqa: BLE001 - gone
        return "?"
    if "hubbeam_ros.rig.daq_process" in cmd:
        return "plant_physics"
    for c in cmd:
        base = os.path.basename(c)
        if base in ("rig_host", "plant_sim", "daq", "encoder_driver", "strain_driver", "psd_driver", "coarse_controller",
                    "fine_controller", "supervisor", "amplifier_driver", "rig_tf_publisher", "robot_state_publisher"):
            return base
    return os.path.basename(cmd[1] if len(cmd) > 1 and "python" in cmd[0] else (cmd[0] if cmd else "?"))


def _cpu(procs: list[Any]) -> dict[int, float]:
    out = {}
    for p in procs:
        try:
            t = p.cpu_times()
            out[p.pid] = t.user + t.system
        except Exception:  # noqa: BLE001 - gone
            pass
    return out


def _point_after(node: Any, ns: str, delay: float, spin: Any) -> float:
    """Wait ``delay`` s (spinning), then call ``point`` as the bench's operator does; the wall time of the call."""
    from hubbeam_msgs.srv import Point

    t_end = time.monotonic() + delay
    while time.monotonic() < t_end:
        spin()
    cli = node.create_client(Point, f"{ns}/point")
    if not cli.wait_for_service(timeout_sec=10.0):
        raise RuntimeError(f"no {ns}/point service within 10 s")
    fut = cli.call_async(Point.Request(target_x=0.0))
    t_end = time.monotonic() + 10.0
    while not fut.done() and time.monotonic() < t_end:
        spin()
    if not fut.done() or not fut.result().accepted:
        raise RuntimeError(f"{ns}/point was not accepted: {fut.result().message if fut.done() else 'no answer in 10 s'}")
    return time.monotonic()


def run_demo(a: argparse.Namespace) -> dict[str, Any]:
    import numpy as np
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    from diagnostic_msgs.msg import DiagnosticArray
    from hubbeam_msgs.msg import PlantTruth, PointingStatus

    from ..control.closed_loop import summarize
    from ..rig import load_rig

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    from ..realtime import machine_jitter

    # the machine's own ability to keep a 1 ms loop, just before the run: read the run's figures with it
    machine = machine_jitter(1.0)
    print(f"ros-demo: machine: 0.5 ms sleeps wake late by p99 {machine['wakeup_late_us']['p99']:.0f} us; "
          f"{100 * machine['lost']['share']:.1f} % of a spinning thread's time lost, longest gap "
          f"{machine['lost']['longest_ms']:.1f} ms (bench/machine_jitter.py)", file=sys.stderr)
    log = open(out / "launch.log", "w")
    env, observer_args = _security(a)
    cmd = _launch_cmd(a) + (["enclaves:=true"] if a.keystore else [])
    print(f"ros-demo: {' '.join(cmd)}", file=sys.stderr)
    launch = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True, env=env)
    rclpy.init(args=observer_args or None)
    node = Node("ros_demo_observer")
    ns = "/" + a.namespace.strip("/")
    truth: list[tuple[int, float, float]] = []  # (stamp, spot_x, receive wall ns)
    status: list[tuple[int, str]] = []
    diags: dict[str, dict[str, str]] = {}

    def on_truth(m):
        truth.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.spot_x, time.time_ns()))

    transitions: list[dict[str, Any]] = []

    def on_status(m):
        st = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        if not status or status[-1][1] != m.phase:
            transitions.append({"stamp_ns": st, "phase": m.phase, "detail": m.detail})
        status.append((st, m.phase))

    def on_diag(m):
        for s in m.status:
            diags[s.name] = {kv.key: kv.value for kv in s.values} | {"_level": str(int.from_bytes(s.level, "little") if isinstance(s.level, bytes) else s.level), "_message": s.message}

    node.create_subscription(PlantTruth, f"{ns}/plant/truth", on_truth, QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT))
    node.create_subscription(PointingStatus, f"{ns}/pointing/status", on_status,
                             QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
    del qos_profile_sensor_data
    excite: dict[str, Any] = {}
    if a.excite_at is not None:
        from std_srvs.srv import Trigger

        excite_cli = node.create_client(Trigger, f"{ns}/excite")  # made now: discovered by the time it is called
    t_start = time.monotonic()
    cpu0: dict[int, float] = {}
    wall0 = None
    procs: list[Any] = []
    names: dict[int, str] = {}
    try:
        while not truth:
            rclpy.spin_once(node, timeout_sec=0.1)
            if launch.poll() is not None:
                raise RuntimeError(f"the launch exited with {launch.returncode} before the first sample; see {out / 'launch.log'}")
            if time.monotonic() - t_start > a.startup_timeout:
                raise RuntimeError(f"no plant/truth within {a.startup_timeout:.0f} s of the launch; see {out / 'launch.log'}")
        first = truth[0][0]
        if a.graph == "bench":
            _point_after(node, ns, a.point_delay, lambda: rclpy.spin_once(node, timeout_sec=0.05))
            print(f"ros-demo: called {ns}/point {a.point_delay:g} s after the DAQ's first sample", file=sys.stderr)
        procs = _processes(launch.pid)
        names = {p.pid: _proc_name(p) for p in procs}
        cpu0, wall0 = _cpu(procs), time.monotonic()
        print(f"ros-demo: first sample after {wall0 - t_start:.1f} s; running {a.duration:g} s of the rig", file=sys.stderr)
        deadline = wall0 + a.duration * (1.0 if a.layout != "lockstep" else a.lockstep_slowdown) + 30.0 + a.point_delay
        next_report = wall0 + 10.0
        span = a.duration + (a.point_delay if a.graph == "bench" else 0.0)  # the pointing gets the whole duration
        while truth[-1][0] - first < span * 1e9 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
            if a.excite_at is not None and "future" not in excite and truth[-1][0] - first >= a.excite_at * 1e9:
                if excite_cli.service_is_ready():
                    excite["future"] = excite_cli.call_async(Trigger.Request())
                    excite["called_at"] = round((truth[-1][0] - first) * 1e-9, 3)
                    print(f"ros-demo: called {ns}/excite at t = {excite['called_at']:.1f} s", file=sys.stderr)
            if "future" in excite and "answer" not in excite and excite["future"].done():
                r = excite["future"].result()
                excite["answer"] = {"success": bool(r.success), "message": r.message}
            if launch.poll() is not None:
                raise RuntimeError(f"the launch exited with {launch.returncode} during the run; see {out / 'launch.log'}")
            if time.monotonic() >= next_report:
                next_report += 10.0
                ph = status[-1][1] if status else "?"
                print(f"ros-demo: t = {(truth[-1][0] - first) * 1e-9:6.1f} s  phase {ph}  spot {truth[-1][1] * 1e3:+.4f} mm",
                      file=sys.stderr)
        wall = time.monotonic() - wall0
        cpu1 = _cpu(procs)
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:  # the last health reports
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        alive = _processes(launch.pid)
        try:
            os.killpg(launch.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
        try:
            launch.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(launch.pid, signal.SIGKILL)
            launch.wait()
        time.sleep(0.5)
        orphans = [p.pid for p in alive if p.is_running() and p.status() != "zombie"]
        for p in orphans:
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
        node.destroy_node()
        rclpy.try_shutdown()
        log.close()
    rig = load_rig()
    st = np.array([s for s, _, _ in truth], dtype=np.int64)
    spot = np.array([x for _, x, _ in truth])
    recv = np.array([r for _, _, r in truth], dtype=float)
    # scored as hubbeam sim scores its run: each sample once (lock-step offers the first sample again while
    # the graph starts), the run's span only (the observer keeps listening for the last health reports)
    st, keep = np.unique(st, return_index=True)
    spot, recv = spot[keep], recv[keep]
    inside = st - first < int(round(span * 1e9))
    st, spot, recv = st[inside], spot[inside], recv[inside]
    t = (st - first) * 1e-9 + rig.dt
    sst = np.array([s for s, _ in status], dtype=np.int64)
    order = np.argsort(sst, kind="stable")
    sst, sph = sst[order], [status[i][1] for i in order]
    idx = np.searchsorted(sst, st, side="right") - 1
    phases = [sph[i] if i >= 0 else "idle" for i in idx]
    summary: dict[str, Any] = dict(summarize(t, spot, phases, rig))
    gaps = np.diff(st) // int(round(rig.dt * 1e9)) if st.size > 1 else np.zeros(0, dtype=np.int64)
    # the rig layout publishes plant/truth every truth_decimation samples (config/rig_host.yaml)
    truth_every = int(np.median(gaps)) if gaps.size else 1
    age_obs = (recv - st) * 1e-6
    sup = diags.get("hubbeam: pointing supervisor", {})
    amp = diags.get("hubbeam: amplifier", {})
    host = diags.get("hubbeam: rig_host", {})
    plant = diags.get("hubbeam: plant_sim", {})
    daq = diags.get("hubbeam: daq", {})
    summary.update({
        "graph": a.graph, "layout": a.layout, "physics": a.physics, "seed": a.seed, "initial_angle": a.initial_angle,
        "duration_s": float(t[-1]) if t.size else 0.0, "wall_s": wall,
        "realtime_ratio": (float(t[-1]) / wall) if t.size and wall > 0 else None,
        "latency_ms": {
            "sample_to_supervisor_encoder": {k.split("_")[-2]: float(v) for k, v in sup.items() if k.startswith("age_encoder_")},
            "sample_to_supervisor_psd": {k.split("_")[-2]: float(v) for k, v in sup.items() if k.startswith("age_psd_")},
            "sample_to_supervisor_fine_cmd": {k.split("_")[-2]: float(v) for k, v in sup.items() if k.startswith("age_fine_cmd_")},
            "sample_to_supervisor_coarse_cmd": {k.split("_")[-2]: float(v) for k, v in sup.items() if k.startswith("age_coarse_cmd_")},
            "sample_to_amplifier": {k.split("_")[-2]: float(v) for k, v in amp.items() if k.startswith("sample_to_amplifier_")},
            "sample_to_observer_truth": {"p50": float(np.percentile(age_obs, 50)), "p99": float(np.percentile(age_obs, 99)),
                                         "max": float(age_obs.max())} if age_obs.size else {},
        },
        "samples": {
            "truth_received": int(st.size),
            "truth_every_samples": truth_every,
            "truth_missing_at_observer": int(np.sum(np.maximum(gaps - truth_every, 0)) // max(truth_every, 1)),
            "supervisor_complete": int(sup.get("samples_complete", -1)),
            "supervisor_dropped": int(sup.get("samples_dropped", -1)),
            "supervisor_held": {k[5:]: int(v) for k, v in sup.items() if k.startswith("held_")},
            "plant_overruns": int(plant.get("overruns", -1)) if plant else None,
            # lock-step: samples advanced with the held voltage because no command came within lockstep_timeout
            # of wall time (a run with any is not the same run as hubbeam sim's)
            "plant_lockstep_timeouts": int(plant.get("lockstep_timeouts", -1)) if plant else None,
            "daq_missed": int(daq.get("missed_samples", -1)) if daq else None,
            "rig_host_overruns": int(host.get("overruns", -1)) if host else None,
            "amplifier_deadline_trips": int(amp.get("deadline_trips", -1)),
        },
        "rig_host_loop": {k: v for k, v in host.items() if k.startswith("loop_")},
        "cpu": {},
        "orphans_after_stop": orphans,
        "point_called_at": (a.point_delay if a.graph == "bench" else 0.0),
        "machine_before_run": machine,
        "phase_changes": [{"t": round((c["stamp_ns"] - first) * 1e-9 + rig.dt, 4), "phase": c["phase"],
                           "detail": c["detail"]} for c in transitions],
        "supervisor_message": sup.get("_message", ""),
    })
    if a.excite_at is not None:
        summary["excite"] = {k: v for k, v in excite.items() if k != "future"} or {"answer": "never called (no service)"}
    for p in procs:
        if p.pid in cpu0 and p.pid in cpu1:
            name = names.get(p.pid, "?")
            summary["cpu"][f"{name}:{p.pid}"] = round((cpu1[p.pid] - cpu0[p.pid]) / max(wall, 1e-9), 3)
    summary["cpu_total_cores"] = round(sum(summary["cpu"].values()), 3)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    return summary


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="ros-demo", description=__doc__.split("\n\n")[0])
    ap.add_argument("--graph", choices=("sim", "bench"), default="sim")
    ap.add_argument("--layout", choices=("rig", "nodes", "lockstep"), default="rig")
    ap.add_argument("--point-delay", type=float, default=3.0,
                    help="bench graph: seconds after the DAQ's first sample before calling point (the graph "
                         "starts idle, as on the bench; the sim graph's plant waits its start_delay the same way)")
    ap.add_argument("--physics", choices=("process", "inline"), default="process",
                    help="rig layout and bench graph: the stand-in in a process of its own (default) or in rig_host")
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--initial-angle", type=float, default=0.3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plant", default="hubbeam_ros.rig.standin:make_standin")
    ap.add_argument("--namespace", default="hubbeam")
    ap.add_argument("--out", default="bags/ros-demo")
    ap.add_argument("--record", action="store_true", help="record every topic to OUT/bag (ros2 bag record)")
    ap.add_argument("--excite-at", type=float, default=None, metavar="T",
                    help="call the supervisor's excite T s into the run (the identification experiment)")
    ap.add_argument("--loop-latency", type=float, default=0.0,
                    help="sim graph: the loop's latency designed in, s (sim.launch.py loop_latency:=)")
    ap.add_argument("--keystore", default=None, metavar="DIR",
                    help="run the graph under SROS2 from this keystore (generated from the graph's policy if "
                         "DIR has none): every process in its enclave, only the supervisor may publish motor/cmd")
    ap.add_argument("--startup-timeout", type=float, default=180.0)
    ap.add_argument("--lockstep-slowdown", type=float, default=20.0,
                    help="lock-step: allow this many seconds of wall time per simulated second")
    a = ap.parse_args(argv)
    if a.graph == "bench" and a.layout != "rig":
        ap.error("the bench graph runs in the rig layout only (the DAQ is opened once, in the rig process)")
    try:
        s = run_demo(a)
    except RuntimeError as exc:
        print(f"ros-demo: error: {exc}", file=sys.stderr)
        return 2
    keys = ("captured_at", "in_spec_at", "hold_rms_m", "hold_max_m", "final_phase", "realtime_ratio", "cpu_total_cores")
    for k in keys:
        print(f"{k:18s} {_fmt(s.get(k))}")
    print(f"{'latency_ms':18s} {json.dumps(s['latency_ms'])}")
    print(f"{'samples':18s} {json.dumps(s['samples'])}")
    print(f"{'cpu':18s} {json.dumps(s['cpu'])}")
    print(f"summary            {Path(a.out) / 'summary.json'}")
    ok = s.get("in_spec_at") is not None and s.get("final_phase") == "hold"
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
