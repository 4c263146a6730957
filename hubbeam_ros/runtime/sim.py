"""``hubbeam sim``: the whole node graph on the embedded runtime, recorded to a bag.

Builds every node of :data:`hubbeam_ros.nodes.graph.GRAPH` from its parameter
file (``config/<node>.yaml``), applies the run's overrides (seed, initial
angle, plant plug-in), runs the graph on the simulated clock, records every
topic to a rosbag2 bag, and scores the run from the plant's truth with
:func:`hubbeam_ros.control.closed_loop.summarize` (the contract's JSON keys).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..blas import single_blas_thread
from ..nodes.graph import component_class, graph_nodes
from .embedded import EmbeddedRuntime
from ..nodes.messages import plant_truth_values, pointing_status_values

__all__ = ["SimResult", "run_sim", "DRIVERS"]

DRIVERS = ("encoder_driver", "strain_driver", "psd_driver")


@dataclass
class SimResult:
    summary: dict[str, Any]
    t: np.ndarray
    spot: np.ndarray
    phases: list[str]
    timeline: list[tuple[float, str, str]]
    cpu_s: float
    stats: dict[str, Any] = field(default_factory=dict)
    bag: str | None = None

    @property
    def realtime_ratio(self) -> float:
        return float(self.summary["duration_s"] / self.cpu_s) if self.cpu_s > 0 else math.inf


def run_overrides(seed: int, initial_angle: float | None, plant: str | None) -> dict[str, dict[str, Any]]:
    """Per-node parameter overrides for one run."""
    o: dict[str, dict[str, Any]] = {"plant_sim": {"seed": int(seed)}}
    for d in DRIVERS:
        o[d] = {"seed": int(seed)}
    if initial_angle is not None:
        o["plant_sim"]["initial_angle"] = float(initial_angle)
    if plant:
        o["plant_sim"]["plant"] = plant
    return o


def build_graph(runtime: EmbeddedRuntime, overrides: Mapping[str, Mapping[str, Any]] | None = None) -> None:
    overrides = overrides or {}
    for node in graph_nodes(simulated=True):
        cls = component_class(node)
        runtime.add(cls(dict(overrides.get(node.name, {}))), node.name)


class _ctrl_c_between_samples:
    """SIGINT noted while the graph runs (main thread only), acted on by the caller at a safe point."""

    def __init__(self) -> None:
        self.signalled = False
        self._previous = None

    def __enter__(self) -> "_ctrl_c_between_samples":
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._note)
        return self

    def _note(self, signum: int, frame: Any) -> None:
        self.signalled = True

    def __exit__(self, *exc: Any) -> None:
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


@single_blas_thread
def run_sim(
    *,
    seed: int = 0,
    duration: float = 30.0,
    initial_angle: float | None = None,
    plant: str | None = None,
    out: str | Path | None = None,
    storage: str = "mcap",
    compression: str | None = None,
    overwrite: bool = False,
    node_overrides: Mapping[str, Mapping[str, Any]] | None = None,
    progress: Callable[[float, float], None] | None = None,
    profile: bool = False,
    transport: Any = None,
    faults: Sequence[str] = (),
    calls: Sequence[tuple[float, str, str, Any]] = (),
) -> SimResult:
    """Run the graph for ``duration`` seconds; record to ``out`` if given.

    ``node_overrides`` adds per-node parameter overrides (``{'fine_controller':
    {'design_model': 'nominal'}}``) on top of the run's own. ``transport`` (a
    :class:`~hubbeam_ros.runtime.transport.TransportModel`, a YAML file path or a
    compact spec; see :mod:`hubbeam_ros.runtime.transport`) runs the graph
    event driven through that model; the summary then has ``transport``: what
    the model did (per topic deliveries, drops, delay percentiles).
    ``calls``: service calls ``(t_s, node, service, request)`` made at rig time
    ``t_s`` (between two samples: they take effect at the next), as an
    operator's would be (``hubbeam resim`` replays a bag's ``point`` calls);
    their answers go in the summary under ``calls``.
    ``faults``: ``--fault`` specs (:mod:`hubbeam_ros.runtime.faults`); the
    summary then has ``faults``: what each did. ``max_command_v`` is the
    largest voltage the amplifier wrote to the plant, always.
    """
    from ..control.closed_loop import summarize
    from ..rig import load_rig

    if not (duration > 0 and math.isfinite(duration)):
        raise ValueError(f"--duration must be a positive number of seconds, got {duration}")
    ov = run_overrides(seed, initial_angle, plant)
    for k, v in (node_overrides or {}).items():
        ov.setdefault(k, {}).update(v)
    from .transport import load_transport

    transport = load_transport(transport)
    from .embedded import resolve_name
    from .faults import FaultPlan

    plan = FaultPlan(faults, seed, resolve=lambda name: resolve_name(name, "/hubbeam"))
    if plan.delays():
        from .transport import Latency, TopicRule, TransportModel

        rules = tuple(TopicRule(topic, Latency("constant", int(round(ms * 1e6)))) for topic, ms in plan.delays())
        transport = (TransportModel(rules, (), seed) if transport is None
                     else TransportModel(rules + tuple(transport.topics), transport.nodes, transport.seed))
    rig = load_rig()
    recorder = None
    if out is not None:
        from .bag import BagWriter

        recorder = BagWriter(out, storage=storage, overwrite=overwrite, compression=compression,
                             custom_data={"hubbeam.seed": str(seed), "hubbeam.tool": "hubbeam sim"})
        recorder.open()
    t_list: list[float] = []
    spot_list: list[float] = []
    phase_now = ["idle"]
    phases: list[str] = []
    timeline: list[tuple[float, str, str]] = []

    def on_truth(msg: Any, now: int) -> None:
        v = plant_truth_values(msg)
        t_list.append(v.stamp_ns * 1e-9)
        spot_list.append(v.spot_x)
        phases.append(phase_now[0])

    def on_status(msg: Any, now: int) -> None:
        v = pointing_status_values(msg)
        if v.phase != phase_now[0]:
            timeline.append((now * 1e-9, v.phase, v.detail))
            phase_now[0] = v.phase

    max_v = [0.0]

    def on_applied(msg: Any, now: int) -> None:
        v = abs(float(msg.voltage))
        if v > max_v[0] or v != v:
            max_v[0] = v

    rt = EmbeddedRuntime(recorder=recorder, profile=profile, transport=transport, faults=plan)
    try:
        build_graph(rt, ov)
        plan.check_graph(rt.topics, [n.name for n in graph_nodes(simulated=True)])
        for i, intruder in enumerate(plan.intruders()):
            rt.add(intruder, f"intruder_{i}" if i else "intruder")
        rt.tap("plant/truth", on_truth)
        rt.tap("pointing/status", on_status)
        rt.tap("amplifier/applied", on_applied)
        end_ns = int(round(duration * 1e9))
        cb = (lambda now: progress(now * 1e-9, duration)) if progress else None
        c0 = time.process_time()
        pending = sorted(((int(round(t * 1e9)), node, srv, req) for t, node, srv, req in calls), key=lambda c: c[0])
        answers: list[dict] = []
        with _ctrl_c_between_samples() as stop:
            # in steps of 1 s of rig time: a Ctrl-C takes effect between two deliveries, never
            # inside a write to the bag (which would leave a record cut in half in the file)
            while rt.now < end_ns:
                until = min(end_ns, rt.now + 1_000_000_000)
                if pending and pending[0][0] <= until:
                    until = pending[0][0]
                rt.run_until(until, progress=cb)  # every sample up to and including `until`, then the calls
                while pending and pending[0][0] <= until:
                    t_c, node, srv, req = pending.pop(0)
                    answers.append({"t": t_c * 1e-9, "node": node, "service": srv, "answer": str(rt.call(node, srv, req))})
                if stop.signalled:
                    raise KeyboardInterrupt
        cpu = time.process_time() - c0
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    if recorder is not None:
        recorder.close()
    t = np.asarray(t_list)
    spot = np.asarray(spot_list)
    # the phase a sample belongs to is the one the status reported after it; the last status wins
    if phases:
        phases[-1] = phase_now[0]
    summary = dict(summarize(t, spot, phases, rig))
    summary.update({
        "seed": int(seed),
        "duration_s": float(duration),
        "initial_angle": float(rt.node("plant_sim").params["initial_angle"]),
        "plant": rt.node("plant_sim").params["plant"],
        "bag": str(out) if out is not None else None,
        "phase_timeline": [{"t": round(tt, 4), "phase": ph, "detail": d} for tt, ph, d in timeline],
        "cpu_s": round(cpu, 3),
        "realtime_ratio": round(duration / cpu, 2) if cpu > 0 else None,
        "messages": rt.published,
        "max_command_v": max_v[0],
    })
    if calls:
        summary["calls"] = answers
    if plan:
        summary["faults"] = plan.summary()
        amp = rt.node("amplifier_driver")
        summary["motor_cmd_refused"] = {"count": amp.refused_publisher, "publishers": sorted(amp.intruders)}
    if transport is not None:
        summary["transport"] = rt.transport_summary()
    return SimResult(summary, t, spot, phases, timeline, cpu, rt.stats() if profile else {}, str(out) if out else None)


def print_progress(t: float, duration: float) -> None:
    """Progress on stderr: a self-updating line on a terminal, a line every 10 s otherwise."""
    tty = sys.stderr.isatty()
    if tty:
        print(f"\rhubbeam sim: {t:6.1f} / {duration:.1f} s simulated", end="" if t < duration - 1e-9 else "\n",
              file=sys.stderr, flush=True)
    elif round(t) % 10 == 0 or t >= duration - 1e-9:
        print(f"hubbeam sim: {t:6.1f} / {duration:.1f} s simulated", file=sys.stderr, flush=True)
