"""Fault injection for the embedded runtime: rehearse what a lab's rig does to the graph.

``hubbeam sim --fault SPEC`` (repeatable) and ``run_sim(faults=[...])`` take
specs of the form ``KIND:ARG:...``; times are seconds of rig time, from the
run's start:

``drop:TOPIC:P``
    each message published on TOPIC is lost with probability P (seeded by the
    run's seed), for every subscriber.
``delay:TOPIC:MS``
    every delivery on TOPIC arrives MS milliseconds after its publication
    (runs the graph event driven, as with a transport model).
``nan:TOPIC:T0:T1``
    from T0 to T1 every message on TOPIC carries NaN in its numeric fields
    (a driver reading garbage): recorded so, as the driver published it.
``block:psd:T0:T1``
    the laser path is blocked: the PSD reads no spot (``in_range`` false,
    NaN position) from T0 to T1.
``stale:TOPIC:T0:T1``
    TOPIC falls silent from T0 to T1 (a hung driver): nothing is published.
``kill:NODE:T``
    NODE stops at T: no timer, no message, no service from then on (a
    crashed process).
``kick:T:IMPULSE``
    a knock on the hub at T: an angular impulse of IMPULSE N m s (applied
    as an instantaneous change of the hub's momentum; the 10 ms of a real
    knock are short against the rig's 1.4 Hz and 27 Hz modes).
``intruder:T0:T1``
    a second publisher on ``motor/cmd`` (a node ``intruder``) sends +5 V at
    every sample from T0 to T1; the amplifier driver must refuse it.

TOPIC is a graph topic (``psd``, ``encoder``, ``strain``, ``motor/cmd``,
``fine/cmd``, ... relative to the namespace, or absolute). What each fault
did is counted (:meth:`FaultPlan.summary`): the run's JSON has it under
``faults``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

from ..errors import HubbeamError

__all__ = ["Fault", "FaultPlan", "FaultSpecError", "parse_fault", "KINDS"]

#: kind -> the spec's form, for the error messages
KINDS = {
    "drop": "drop:TOPIC:P",
    "delay": "delay:TOPIC:MS",
    "nan": "nan:TOPIC:T0:T1",
    "block": "block:psd:T0:T1",
    "stale": "stale:TOPIC:T0:T1",
    "kill": "kill:NODE:T",
    "kick": "kick:T:IMPULSE",
    "intruder": "intruder:T0:T1",
}
#: what the intruder sends, V
INTRUDER_VOLTS = 5.0


class FaultSpecError(HubbeamError, ValueError):
    """A ``--fault`` spec that cannot be read; the message names it and the accepted forms."""


@dataclass(frozen=True)
class Fault:
    spec: str
    kind: str
    target: str = ""  # topic or node
    t0: float = 0.0
    t1: float = math.inf
    value: float = 0.0  # probability, milliseconds or N m s


def _forms() -> str:
    return ", ".join(KINDS.values())


def _num(text: str, what: str, spec: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise FaultSpecError(f"--fault {spec!r}: {what} must be a number, got {text!r} (forms: {_forms()})") from None
    if not math.isfinite(v):
        raise FaultSpecError(f"--fault {spec!r}: {what} must be finite, got {text!r}")
    return v


def parse_fault(spec: str) -> Fault:
    """One spec -> :class:`Fault`; :class:`FaultSpecError` naming what is wrong."""
    parts = [p.strip() for p in str(spec).split(":")]
    kind = parts[0]
    if kind not in KINDS:
        raise FaultSpecError(f"--fault {spec!r}: unknown kind {kind!r}; the forms are {_forms()}")
    want = KINDS[kind].count(":") + 1
    if len(parts) != want:
        raise FaultSpecError(f"--fault {spec!r}: {kind} takes the form {KINDS[kind]}")
    if kind == "drop":
        p = _num(parts[2], "P", spec)
        if not 0.0 <= p <= 1.0:
            raise FaultSpecError(f"--fault {spec!r}: P must lie in [0, 1], got {p:g}")
        return Fault(spec, kind, parts[1], value=p)
    if kind == "delay":
        ms = _num(parts[2], "MS", spec)
        if not 0.0 <= ms <= 1000.0:
            raise FaultSpecError(f"--fault {spec!r}: MS must lie in [0, 1000], got {ms:g}")
        return Fault(spec, kind, parts[1], value=ms)
    if kind in ("nan", "block", "stale"):
        if kind == "block" and parts[1] != "psd":
            raise FaultSpecError(f"--fault {spec!r}: only the PSD can be blocked (block:psd:T0:T1)")
        t0, t1 = _num(parts[2], "T0", spec), _num(parts[3], "T1", spec)
        if not 0.0 <= t0 < t1:
            raise FaultSpecError(f"--fault {spec!r}: needs 0 <= T0 < T1, got T0 {t0:g}, T1 {t1:g}")
        return Fault(spec, kind, parts[1], t0, t1)
    if kind == "intruder":
        t0, t1 = _num(parts[1], "T0", spec), _num(parts[2], "T1", spec)
        if not 0.0 <= t0 < t1:
            raise FaultSpecError(f"--fault {spec!r}: needs 0 <= T0 < T1, got T0 {t0:g}, T1 {t1:g}")
        return Fault(spec, kind, "intruder", t0, t1, INTRUDER_VOLTS)
    if kind == "kill":
        t = _num(parts[2], "T", spec)
        if t < 0:
            raise FaultSpecError(f"--fault {spec!r}: T must be >= 0, got {t:g}")
        return Fault(spec, kind, parts[1], t, math.inf)
    t = _num(parts[1], "T", spec)
    imp = _num(parts[2], "IMPULSE", spec)
    if t < 0:
        raise FaultSpecError(f"--fault {spec!r}: T must be >= 0, got {t:g}")
    return Fault(spec, "kick", "", t, t, imp)


def _nan_copy(msg: Any) -> Any:
    """The message with NaN in every floating-point field (the header and the rest as they are)."""
    changes = {}
    for f in dataclasses.fields(msg):
        v = getattr(msg, f.name)
        if isinstance(v, float):
            changes[f.name] = math.nan
        elif isinstance(v, np.ndarray) and v.dtype.kind == "f":
            changes[f.name] = np.full_like(v, np.nan)
    return dataclasses.replace(msg, **changes)


class FaultPlan:
    """The faults of one run, resolved against the runtime's namespace; counts what each did."""

    def __init__(self, specs: Iterable[str | Fault], seed: int = 0, resolve: Any = None) -> None:
        self.faults = [s if isinstance(s, Fault) else parse_fault(s) for s in specs]
        self._resolve = resolve or (lambda name: name)
        self.events = {f.spec: 0 for f in self.faults}
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xFA17]))
        self._by_topic: dict[str, list[Fault]] = {}
        for f in self.faults:
            if f.kind in ("drop", "nan", "block", "stale"):
                topic = self._resolve(f.target)
                self._by_topic.setdefault(topic, []).append(f)
        self._kills = [f for f in self.faults if f.kind == "kill"]
        self._kicks = sorted((f for f in self.faults if f.kind == "kick"), key=lambda f: f.t0)
        self._kick_next = 0
        self._killed: set[str] = set()

    def __bool__(self) -> bool:
        return bool(self.faults)

    def check_graph(self, topics: Iterable[str], nodes: Iterable[str]) -> None:
        """Every fault names a topic or node of the graph (else FaultSpecError listing them)."""
        topics, nodes = set(topics), set(nodes)
        for f in self.faults:
            if f.kind in ("drop", "delay", "nan", "block", "stale") and self._resolve(f.target) not in topics:
                raise FaultSpecError(f"--fault {f.spec!r}: no topic {self._resolve(f.target)} in the graph; "
                                     f"topics: {', '.join(sorted(topics))}")
            if f.kind == "kill" and f.target not in nodes:
                raise FaultSpecError(f"--fault {f.spec!r}: no node {f.target!r} in the graph; nodes: {', '.join(sorted(nodes))}")
            if f.kind == "block" and self._resolve("psd") != self._resolve(f.target):
                raise FaultSpecError(f"--fault {f.spec!r}: only the PSD can be blocked")

    def delays(self) -> list[tuple[str, float]]:
        """(resolved topic, ms) of the delay faults."""
        return [(self._resolve(f.target), f.value) for f in self.faults if f.kind == "delay"]

    def on_publish(self, topic: str, msg: Any, now_ns: int) -> Any:
        """What goes out when ``msg`` is published on ``topic`` at ``now_ns``: the message, a changed copy, or None."""
        fs = self._by_topic.get(topic)
        if not fs:
            return msg
        t = now_ns * 1e-9
        for f in fs:
            if f.kind == "drop":
                if self._rng.random() < f.value:
                    self.events[f.spec] += 1
                    return None
            elif f.t0 <= t < f.t1:
                self.events[f.spec] += 1
                if f.kind == "stale":
                    return None
                if f.kind == "nan":
                    msg = _nan_copy(msg)
                else:  # block: no spot on the PSD
                    msg = dataclasses.replace(msg, x=math.nan, y=math.nan, in_range=False)
        return msg

    def killed(self, node: str, now_ns: int) -> bool:
        """Whether ``node`` has stopped by ``now_ns`` (its first stop is counted)."""
        if node in self._killed:
            return True
        t = now_ns * 1e-9
        for f in self._kills:
            if f.target == node and t >= f.t0:
                self._killed.add(node)
                self.events[f.spec] += 1
                return True
        return False

    def due_kicks(self, now_ns: int) -> list[float]:
        """Impulses (N m s) due by ``now_ns`` and not yet given."""
        out = []
        t = now_ns * 1e-9
        while self._kick_next < len(self._kicks) and self._kicks[self._kick_next].t0 <= t + 1e-12:
            f = self._kicks[self._kick_next]
            self._kick_next += 1
            self.events[f.spec] += 1
            out.append(f.value)
        return out

    def intruders(self) -> list["IntruderNode"]:
        """One :class:`IntruderNode` per ``intruder`` fault, to be added to the graph."""
        return [IntruderNode(f, self) for f in self.faults if f.kind == "intruder"]

    def summary(self) -> list[dict[str, Any]]:
        return [{"spec": f.spec, "kind": f.kind, "events": self.events[f.spec]} for f in self.faults]


def _intruder_base():
    from ..nodes.base import NodeComponent, Port, QOS_RELIABLE
    from ..nodes.messages import MOTOR_COMMAND

    return NodeComponent, Port("motor/cmd", MOTOR_COMMAND, QOS_RELIABLE)


class IntruderNode(_intruder_base()[0]):  # type: ignore[misc]
    """A node that is not the supervisor publishing on ``motor/cmd`` (fault ``intruder:T0:T1``)."""

    node_name = "intruder"
    publishes = (_intruder_base()[1],)

    def __init__(self, fault: Fault, plan: FaultPlan) -> None:
        super().__init__()
        self.fault, self.plan = fault, plan

    @property
    def period(self) -> float:
        return 0.001

    def on_timer(self, now: int) -> list:
        from ..nodes.messages import motor_command

        t = now * 1e-9
        if not self.fault.t0 <= t < self.fault.t1:
            return []
        self.plan.events[self.fault.spec] += 1
        return [("motor/cmd", motor_command(now, self.fault.value))]
