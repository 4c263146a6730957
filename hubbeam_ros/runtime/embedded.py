"""The embedded runtime: the node graph in one process, on a simulated clock.

The same node components that run under rclpy on the bench run here with no
ROS: one process, one integer-nanosecond clock that jumps from timer to
timer (so the graph runs as fast as the CPU allows), and synchronous,
deterministic message delivery:

* timers fire in time order; at equal times, in the order the components
  were added;
* a published message is recorded (if a recorder is attached) at the current
  time, then delivered to each subscriber in the order they were added; what
  those callbacks publish is queued behind it (breadth first), so one timer
  tick settles completely before the clock moves on.

For a seed, a run is bit-for-bit repeatable. Per-callback CPU costs can be
collected (``profile=True``) to show that each node's 1 kHz callback fits in
its period under rclpy.

With a transport model (``transport=``, :mod:`hubbeam_ros.runtime.transport`)
the runtime is event driven instead: one heap of (time, rank, order, seq,
event) holds timer firings (rank 0: at equal times timers fire first, in the
order the components were added, as rclpy's executor takes ready timers
before subscriptions) and message deliveries (rank 1, in publication order at
equal times). A delivery the model makes instant (zero latency, nothing of the
same link still in flight) is handed over breadth first as above, so a model
that changes nothing gives bit-for-bit the run without one. Each node sees
the global clock plus its offset; messages are recorded and tapped at their
publication time on the global clock (a recorder on the publishing side).

Topic names resolve as in ROS: a relative port name goes under the
namespace (default ``/hubbeam``), an absolute one stays; ``remap`` maps
resolved names to others.
"""

from __future__ import annotations

import heapq
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from ..nodes.base import NodeComponent, Port
from ..errors import HubbeamError

__all__ = ["EmbeddedRuntime", "GraphError", "CallStats"]


class GraphError(HubbeamError):
    """The node graph is mis-wired: an undeclared publication, a type clash, an unknown node."""


def resolve_name(topic: str, namespace: str) -> str:
    if topic.startswith("/"):
        return topic
    ns = namespace.rstrip("/")
    return f"{ns}/{topic}" if ns else f"/{topic}"


@dataclass
class CallStats:
    """CPU cost of one component's callbacks, in nanoseconds per call."""

    samples: dict[str, list[int]] = field(default_factory=dict)

    def add(self, kind: str, ns: int) -> None:
        self.samples.setdefault(kind, []).append(ns)

    def summary(self) -> dict[str, dict[str, float]]:
        out = {}
        for kind, s in self.samples.items():
            a = np.asarray(s, dtype=float) * 1e-3
            out[kind] = {"calls": len(a), "median_us": float(np.median(a)), "p99_us": float(np.percentile(a, 99)),
                         "max_us": float(a.max())}
        return out


class _Node:
    def __init__(self, comp: NodeComponent, name: str, order: int) -> None:
        self.comp = comp
        self.name = name
        self.order = order
        self.pubs: dict[str, Port] = {}
        self.stats = CallStats()


class EmbeddedRuntime:
    """Host node components in one process on a simulated clock.

    Parameters
    ----------
    namespace : str
        Namespace for relative topic names (default ``/hubbeam``).
    recorder : BagWriter, optional
        Every published message is recorded at its publication time.
    remap : mapping, optional
        Resolved topic name -> new name.
    start_ns : int
        Clock at start (ns).
    profile : bool
        Collect per-callback CPU costs (:meth:`stats`).
    transport : TransportModel, optional
        Delivery latency, drops, order, node clock offsets and timer jitter
        (:mod:`hubbeam_ros.runtime.transport`); None: synchronous and ideal.
        What the model did: :meth:`transport_summary`.
    faults : FaultPlan, optional
        Faults to inject (:mod:`hubbeam_ros.runtime.faults`): publications
        dropped, changed or silenced, nodes killed, knocks on the hub (through
        ``plant_sim``'s ``kick``). Delay faults go in ``transport``.
    """

    def __init__(
        self,
        *,
        namespace: str = "/hubbeam",
        recorder: Any = None,
        remap: Mapping[str, str] | None = None,
        start_ns: int = 0,
        profile: bool = False,
        transport: Any = None,
        faults: Any = None,
    ) -> None:
        self.namespace = namespace if namespace.startswith("/") else "/" + namespace
        self._faults = faults if faults else None
        self.recorder = recorder
        self.remap = dict(remap or {})
        self.now = int(start_ns)
        self.profile = profile
        self._nodes: dict[str, _Node] = {}
        #: per topic: (subscriber, handler, publisher-aware); an aware handler takes (msg, now, publisher)
        self._subs: dict[str, list[tuple[_Node, Callable[..., list], bool]]] = {}
        self._types: dict[str, str] = {}
        self._timers: list[tuple[int, int, str]] = []
        self._periods: dict[str, int] = {}
        self._queue: deque[tuple[str, str, Any]] = deque()
        self.published = 0
        self._taps: dict[str, list[Callable[[Any, int], None]]] = {}
        self._tr = None
        if transport is not None:
            from .transport import TransportState

            self._tr = TransportState(transport)
            self._events: list[tuple] = []  # (time, rank, order, seq, payload)
            self._ready: deque[tuple] = deque()  # instant deliveries, breadth first
            self._seq = 0
            self._links: dict[tuple[str, str, int], Any] = {}
            self._sub_qos: dict[str, list[str]] = {}
            self._offsets: dict[str, int] = {}

    # -- wiring --------------------------------------------------------------------
    def resolve(self, topic: str) -> str:
        full = resolve_name(topic, self.namespace)
        return self.remap.get(full, full)

    def add(self, comp: NodeComponent, name: str | None = None) -> NodeComponent:
        """Add a component; its subscriptions, publications and timer take effect at once."""
        name = name or comp.node_name
        if name in self._nodes:
            raise GraphError(f"a node named '{name}' is already in the graph")
        node = _Node(comp, name, len(self._nodes))
        self._nodes[name] = node
        for p in comp.publishes:
            full = self.resolve(p.topic)
            self._declare(full, p.msgtype, name)
            node.pubs[full] = p
            if self.recorder is not None and full not in self.recorder.topics:
                self.recorder.add_topic(full, p.msgtype, qos=p.qos)
        handlers = comp.handlers()
        for p in comp.subscribes:
            full = self.resolve(p.topic)
            self._declare(full, p.msgtype, name)
            if p.topic in comp.publisher_aware:
                h = (lambda m, t, pub, _c=comp, _p=p.topic: _c.on_message_from(_p, m, t, pub))
                self._subs.setdefault(full, []).append((node, h, True))
            else:
                self._subs.setdefault(full, []).append((node, handlers[p.topic], False))
            if self._tr is not None:
                self._sub_qos.setdefault(full, []).append(p.qos)
        if self._tr is not None:
            self._offsets[name] = self._tr.offset(name)
        period = comp.period
        if period is not None:
            if not period > 0:
                raise GraphError(f"node '{name}' has a non-positive timer period {period}")
            pns = int(round(period * 1e9))
            self._periods[name] = pns
            if self._tr is None:
                heapq.heappush(self._timers, (self.now + pns, node.order, name))
            else:
                due = self.now + pns
                self._push(self._tr.first_firing(name, due), 0, node.order, (name, due))
        return comp

    def _declare(self, full: str, msgtype: str, who: str) -> None:
        have = self._types.setdefault(full, msgtype)
        if have != msgtype:
            raise GraphError(f"topic {full} is {have} elsewhere, but node '{who}' uses it as {msgtype}")

    def tap(self, topic: str, fn: Callable[[Any, int], None]) -> None:
        """Watch a topic from outside the graph (tests, summaries): ``fn(msg, now)``."""
        self._taps.setdefault(self.resolve(topic), []).append(fn)

    def node(self, name: str) -> NodeComponent:
        try:
            return self._nodes[name].comp
        except KeyError:
            raise GraphError(f"no node '{name}' in the graph; nodes: {', '.join(self._nodes)}") from None

    @property
    def topics(self) -> dict[str, str]:
        return dict(self._types)

    # -- running -------------------------------------------------------------------
    def _emit(self, node: _Node, outputs: list) -> None:
        if self._tr is not None:
            return self._emit_ev(node, outputs)
        for topic, msg in outputs:
            full = self.resolve(topic)
            if full not in node.pubs:
                raise GraphError(
                    f"node '{node.name}' published on {full}, which it did not declare; declared: {', '.join(node.pubs)}"
                )
            if self._faults is not None:
                msg = self._faults.on_publish(full, msg, self.now)
                if msg is None:
                    continue
            self._queue.append((full, node.name, msg))

    def _faulted(self, name: str, t: int) -> bool:
        """Faults due at ``t``: knocks on the hub given; whether node ``name`` has been killed."""
        f = self._faults
        for imp in f.due_kicks(t):
            plant = self._nodes.get("plant_sim")
            if plant is None or not hasattr(plant.comp, "kick"):
                raise GraphError("kick: the graph has no plant_sim to knock")
            plant.comp.kick(imp)
        return f.killed(name, t)

    def _deliver(self) -> None:
        q = self._queue
        rec = self.recorder
        prof = self.profile
        while q:
            full, src, msg = q.popleft()
            self.published += 1
            if rec is not None:
                rec.write(full, msg, self.now)
            for fn in self._taps.get(full, ()):
                fn(msg, self.now)
            for node, handler, aware in self._subs.get(full, ()):
                if self._faults is not None and self._faults.killed(node.name, self.now):
                    continue
                if prof:
                    t0 = time.perf_counter_ns()
                    out = handler(msg, self.now, src) if aware else handler(msg, self.now)
                    node.stats.add("message:" + full, time.perf_counter_ns() - t0)
                else:
                    out = handler(msg, self.now, src) if aware else handler(msg, self.now)
                if out:
                    self._emit(node, out)

    def run_until(self, t_end_ns: int, progress: Callable[[int], None] | None = None, progress_every_ns: int = 1_000_000_000) -> None:
        """Fire every timer due up to and including ``t_end_ns`` (with a transport: every event)."""
        if self._tr is not None:
            return self._run_events(t_end_ns, progress, progress_every_ns)
        timers = self._timers
        next_report = self.now + progress_every_ns
        prof = self.profile
        while timers and timers[0][0] <= t_end_ns:
            t, order, name = heapq.heappop(timers)
            self.now = t
            node = self._nodes[name]
            if self._faults is not None and self._faulted(name, t):
                heapq.heappush(timers, (t + self._periods[name], order, name))
                continue
            if prof:
                t0 = time.perf_counter_ns()
                out = node.comp.on_timer(t)
                node.stats.add("timer", time.perf_counter_ns() - t0)
            else:
                out = node.comp.on_timer(t)
            if out:
                self._emit(node, out)
            self._deliver()
            heapq.heappush(timers, (t + self._periods[name], order, name))
            if progress is not None and t >= next_report:
                progress(t)
                next_report += progress_every_ns
        self.now = max(self.now, t_end_ns)

    def inject(self, topic: str, msg: Any, t_ns: int, publisher: str = "<inject>") -> None:
        """Deliver ``msg`` on ``topic`` at time ``t_ns`` from outside the graph (bag replay).

        The clock moves to ``t_ns`` (it never goes back); no timer fires.
        ``publisher`` is what a publisher-aware subscriber is told (``'<bag>'``
        for a replayed recording, ``'<dds>'`` for a message from another process).
        """
        t = int(t_ns)
        if self._tr is not None:
            raise GraphError("inject() replays recorded arrivals and takes no transport model; "
                             "build the runtime without transport= for replay")
        if t < self.now:
            raise GraphError(f"inject at {t} ns is before the clock ({self.now} ns): messages must come in time order")
        self.now = t
        self._queue.append((self.resolve(topic), publisher, msg))
        self._deliver()

    def fire_timer(self, node_name: str, t_ns: int) -> None:
        """Fire ``node_name``'s timer once at ``t_ns`` and deliver what follows (an outside scheduler).

        For a host that keeps its own schedule (the rig host's real-time loop);
        the runtime's own timer heap is not used then. No transport model.
        """
        t = int(t_ns)
        if self._tr is not None:
            raise GraphError("fire_timer() is for an outside real-time scheduler and takes no transport model")
        if t < self.now:
            raise GraphError(f"fire_timer at {t} ns is before the clock ({self.now} ns)")
        self.now = t
        node = self._nodes[node_name]
        out = node.comp.on_timer(t)
        if out:
            self._emit(node, out)
        self._deliver()

    def call(self, node_name: str, service: str, request: Any) -> Any:
        """Call a node's service now; what the node publishes in response is delivered at once."""
        comp = self.node(node_name)
        if self._faults is not None and self._faults.killed(node_name, self.now):
            raise GraphError(f"node '{node_name}' was killed (fault injection): no service answers")
        names = {s.name for s in comp.services}
        if service not in names:
            raise GraphError(f"node '{node_name}' offers no service '{service}'; it offers: {', '.join(sorted(names)) or 'none'}")
        if self._tr is not None:
            resp = comp.on_service(service, request, self.now + self._offsets[node_name])
            self._drain()
            return resp
        resp = comp.on_service(service, request, self.now)
        self._deliver()
        return resp

    def set_parameters(self, node_name: str, changes: Mapping[str, Any]) -> None:
        """Change parameters at run time, validated by the node (raises ParameterError)."""
        self.node(node_name).set_parameters(changes)

    def stats(self) -> dict[str, dict[str, dict[str, float]]]:
        """Per node, per callback kind: calls, median, 99th percentile and max CPU cost (us)."""
        return {name: n.stats.summary() for name, n in self._nodes.items() if n.stats.samples}

    # -- the event-driven runtime (with a transport model) ------------------------------
    def transport_summary(self) -> dict[str, Any] | None:
        """What the transport model did (per topic: deliveries, drops, delay percentiles; per node:
        timer lateness), or None without a model. See :meth:`TransportState.summary`."""
        return None if self._tr is None else self._tr.summary()

    @property
    def transport(self) -> Any:
        """The :class:`~hubbeam_ros.runtime.transport.TransportState` of the run, or None."""
        return self._tr

    def _push(self, t: int, rank: int, order: int, payload: Any) -> None:
        self._seq += 1
        heapq.heappush(self._events, (t, rank, order, self._seq, payload))

    def _emit_ev(self, node: _Node, outputs: list) -> None:
        tr, now, rec = self._tr, self.now, self.recorder
        for topic, msg in outputs:
            full = self.resolve(topic)
            if full not in node.pubs:
                raise GraphError(
                    f"node '{node.name}' published on {full}, which it did not declare; declared: {', '.join(node.pubs)}"
                )
            if self._faults is not None:
                msg = self._faults.on_publish(full, msg, now)
                if msg is None:
                    continue
            self.published += 1
            tr.published(full)
            if rec is not None:
                rec.write(full, msg, now)
            for fn in self._taps.get(full, ()):
                fn(msg, now)
            for i, (sub, handler, aware) in enumerate(self._subs.get(full, ())):
                key = (full, node.name, i)
                link = self._links.get(key)
                if link is None:
                    link = self._links[key] = tr.link(full, node.name, sub.name, self._sub_qos[full][i])
                fate = link.send(now)
                if fate is None:
                    continue
                t, seq = fate
                ev = (sub, (lambda m, t, _h=handler, _src=node.name: _h(m, t, _src)) if aware else handler,
                      msg, full, link, seq, now)
                if t == now and link.inflight == 0:
                    self._ready.append(ev)
                else:
                    link.inflight += 1
                    self._push(t, 1, 0, ev)

    def _deliver_one(self, ev: tuple) -> None:
        sub, handler, msg, full, link, seq, sent_at = ev
        if not link.accept(seq, sent_at, self.now):
            return
        if self._faults is not None and self._faults.killed(sub.name, self.now):
            return
        local = self.now + self._offsets[sub.name]
        if self.profile:
            t0 = time.perf_counter_ns()
            out = handler(msg, local)
            sub.stats.add("message:" + full, time.perf_counter_ns() - t0)
        else:
            out = handler(msg, local)
        if out:
            self._emit_ev(sub, out)

    def _drain(self) -> None:
        r = self._ready
        while r:
            self._deliver_one(r.popleft())

    def _run_events(self, t_end_ns: int, progress: Callable[[int], None] | None, progress_every_ns: int) -> None:
        ev, tr, prof = self._events, self._tr, self.profile
        next_report = self.now + progress_every_ns
        self._drain()
        while ev and ev[0][0] <= t_end_ns:
            t, rank, order, _, payload = heapq.heappop(ev)
            self.now = t
            if rank == 0:
                name, due = payload
                node = self._nodes[name]
                if self._faults is not None and self._faulted(name, t):
                    nxt, fire = tr.next_firing(name, due, self._periods[name], t)
                    self._push(fire, 0, order, (name, nxt))
                    continue
                tr.fired(name)
                local = t + self._offsets[name]
                if prof:
                    t0 = time.perf_counter_ns()
                    out = node.comp.on_timer(local)
                    node.stats.add("timer", time.perf_counter_ns() - t0)
                else:
                    out = node.comp.on_timer(local)
                if out:
                    self._emit_ev(node, out)
                self._drain()
                nxt, fire = tr.next_firing(name, due, self._periods[name], t)
                self._push(fire, 0, order, (name, nxt))
            else:
                payload[4].inflight -= 1
                self._deliver_one(payload)
                self._drain()
            if progress is not None and t >= next_report:
                progress(t)
                next_report += progress_every_ns
        self.now = max(self.now, t_end_ns)
