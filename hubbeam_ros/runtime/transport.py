"""A seeded transport model for the embedded runtime: latency, drops, order, clock offsets, timer jitter.

Without a model the embedded runtime delivers every message synchronously,
in order, lossless and instantly. With a :class:`TransportModel` it becomes
event driven (see :mod:`hubbeam_ros.runtime.embedded`) and every delivery
goes through the model, so that bench conditions (DDS latency and loss,
unsynchronised clocks, late timers) are reproducible in CI without DDS.

What the model does
-------------------
Per **topic** (glob patterns, :func:`fnmatch.fnmatchcase`, on the *resolved*
name, e.g. ``/hubbeam/psd``, ``/hubbeam/*/cmd``, ``*``; the first rule that
matches wins, topics that match none are ideal):

* ``latency``: the time from publication to the subscriber's callback, drawn
  independently for each delivery (each subscriber of each message) from
  ``constant(D)``, ``uniform(LO, HI)`` or ``lognormal(MEDIAN, P99)``;
* ``drop``: the probability that one delivery is lost, per subscriber (DDS
  best effort loses per reader: one reader may miss a sample another gets);
* ``order``, per publisher and subscriber pair:

  - ``keep`` (reliable DDS): a message is never delivered before an earlier
    one of the same publisher; if its drawn latency would overtake, it waits
    behind it (head-of-line blocking; its delay is counted as it happened);
  - ``stale`` (best-effort DDS): a message that arrives after a newer one
    from the same publisher is discarded, counted as ``stale``; what is
    delivered is in order, but some arrivals are lost (DDS 1.4, 2.2.3.14:
    a best-effort reader "may miss some data-samples but it will never see
    the value of a data-object change from a newer value to an older value";
    Cyclone DDS drops such a sample as "too old");
  - ``any``: delivered in the order the latencies give (plain UDP);

  the default is ``keep`` for ports with reliable or latched QoS and
  ``stale`` for best-effort (sensor) ports. A drop is a loss whatever the
  QoS: on a reliable topic it stands for a sample that was lost to the
  reader (a KEEP_LAST queue overrun, a retransmission too late to matter).

Per **node** (glob patterns on the node name, first match wins):

* ``clock_offset``: the node's clock reads the runtime's global time plus
  this offset; every ``now`` handed to the node (timer, message, service),
  and so every stamp it writes from its clock, carries it;
* ``timer_jitter``: each timer firing is late by an amount drawn from this
  distribution (``0.2ms`` means uniform in [0, 0.2 ms]); the schedule itself
  does not drift (firing k is due at k periods, as an rcl timer's next call
  time advances by whole periods); a firing so late that whole periods have
  passed skips them, as rcl does, and the skips are counted.

Recording is on the publishing side: a message is recorded (and handed to
the runtime's taps) at its publication time in global time.

Randomness: each (topic, publisher, subscriber) link and each node's timer
has its own stream, ``numpy.random.Generator(PCG64(SeedSequence(seed,
spawn_key=...)))`` keyed by the names, so one link's draws do not depend on
what else is in the graph or on the order of events, and a seed reproduces a
run bit for bit.

Durations are integers in nanoseconds, or strings with a unit (``250us``,
``1.5ms``, ``0.002s``, ``300ns``); a bare number is nanoseconds.

Loading
-------
:func:`load_transport` takes a YAML file or a compact spec::

    # transport.yaml
    seed: 3
    topics:                       # first match wins
      - match: /hubbeam/psd
        latency: lognormal(0.4ms, 2ms)   # median, 99th percentile
        drop: 0.02
        order: stale
      - match: "*"
        latency: uniform(0.3ms, 1.5ms)   # or {dist: uniform, low: 0.3ms, high: 1.5ms}, or 0.5ms (constant)
        drop: 0.01
    nodes:
      - match: "*_driver"
        clock_offset: 3ms
        timer_jitter: 0.2ms              # uniform [0, 0.2 ms]; or any latency form

    seed=3; topic * latency=uniform(0.3ms,1.5ms) drop=0.01; node encoder_driver offset=2ms jitter=0.2ms

(items separated by ``;``: ``seed=N``, ``topic PATTERN key=value...`` with
keys ``latency``, ``drop``, ``order``, ``node PATTERN key=value...`` with
keys ``offset`` (or ``clock_offset``) and ``jitter`` (or ``timer_jitter``)).
"""

from __future__ import annotations

import math
import re
import zlib
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..errors import HubbeamError

__all__ = [
    "TransportError",
    "Latency",
    "TopicRule",
    "NodeRule",
    "TransportModel",
    "TransportState",
    "load_transport",
    "parse_duration",
    "parse_latency",
    "ORDERS",
]

#: Order policies per publisher/subscriber pair (see the module docstring).
ORDERS = ("keep", "stale", "any")
_Z99 = 2.3263478740408408  # standard normal 99th percentile
_BLOCK = 1024  # draws per refill of a stream


class TransportError(HubbeamError, ValueError):
    """A transport model is malformed (a bad duration, distribution, probability or key)."""


# -- durations and distributions -------------------------------------------------
_UNITS = {"ns": 1, "us": 1_000, "ms": 1_000_000, "s": 1_000_000_000}
_DUR = re.compile(r"^\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(ns|us|ms|s)?\s*$")


def parse_duration(v: Any, what: str = "duration") -> int:
    """A duration in integer nanoseconds from ``1500``, ``1.5ms``, ``250us``, ``0.002s``."""
    if isinstance(v, bool):
        raise TransportError(f"{what}: expected a duration (e.g. 1.5ms, 250us, or integer ns), got {v!r}")
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise TransportError(f"{what}: expected a finite duration, got {v!r}")
        return int(round(v))
    m = _DUR.match(str(v))
    if not m:
        raise TransportError(f"{what}: cannot read {v!r} as a duration; write e.g. 1.5ms, 250us, 0.002s or integer ns")
    return int(round(float(m.group(1)) * _UNITS[m.group(2) or "ns"]))


@dataclass(frozen=True)
class Latency:
    """A delay distribution in nanoseconds.

    ``kind`` is ``'constant'`` (``a`` = the delay), ``'uniform'`` (``a``..``b``)
    or ``'lognormal'`` (``a`` = median, ``b`` = 99th percentile, ``b > a > 0``).
    """

    kind: str = "constant"
    a: int = 0
    b: int = 0

    def __post_init__(self) -> None:
        if self.kind == "constant":
            if self.a < 0:
                raise TransportError(f"constant latency must be >= 0, got {self.a} ns")
        elif self.kind == "uniform":
            if not 0 <= self.a <= self.b:
                raise TransportError(f"uniform latency wants 0 <= low <= high, got {self.a} .. {self.b} ns")
        elif self.kind == "lognormal":
            if not 0 < self.a < self.b:
                raise TransportError(f"lognormal latency wants 0 < median < p99, got median {self.a} ns, p99 {self.b} ns")
        else:
            raise TransportError(f"unknown latency distribution '{self.kind}': use constant, uniform or lognormal")

    @property
    def is_zero(self) -> bool:
        return (self.kind == "constant" and self.a == 0) or (self.kind == "uniform" and self.b == 0)

    @property
    def sigma(self) -> float:
        """Log-space standard deviation of a lognormal."""
        return math.log(self.b / self.a) / _Z99

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` delays (int64 ns) drawn from ``rng``."""
        if self.kind == "constant":
            return np.full(n, self.a, dtype=np.int64)
        if self.kind == "uniform":
            return np.rint(rng.uniform(self.a, self.b, n)).astype(np.int64)
        return np.rint(np.exp(math.log(self.a) + self.sigma * rng.standard_normal(n))).astype(np.int64)

    def describe(self) -> str:
        us = lambda v: f"{v / 1e3:g}us"  # noqa: E731
        if self.kind == "constant":
            return us(self.a)
        if self.kind == "uniform":
            return f"uniform({us(self.a)},{us(self.b)})"
        return f"lognormal({us(self.a)},{us(self.b)})"


ZERO = Latency()
_DIST = re.compile(r"^\s*(constant|uniform|lognormal)\s*\((.*)\)\s*$")


def parse_latency(v: Any, what: str = "latency", jitter: bool = False) -> Latency:
    """A :class:`Latency` from ``1ms`` / ``uniform(0.3ms,1.5ms)`` / ``lognormal(0.4ms,2ms)`` / a mapping.

    With ``jitter=True`` a bare duration ``D`` means uniform in [0, D] (a timer's lateness).
    Mappings: ``{dist: constant, value: D}``, ``{dist: uniform, low: LO, high: HI}``,
    ``{dist: lognormal, median: M, p99: P}``.
    """
    if isinstance(v, Latency):
        return v
    if v is None:
        return ZERO
    if isinstance(v, Mapping):
        kind = str(v.get("dist", ""))
        keys = {"constant": ("value",), "uniform": ("low", "high"), "lognormal": ("median", "p99")}
        if kind not in keys:
            raise TransportError(f"{what}: a mapping needs dist: constant|uniform|lognormal, got {dict(v)!r}")
        extra = set(v) - set(keys[kind]) - {"dist"}
        missing = [k for k in keys[kind] if k not in v]
        if extra or missing:
            raise TransportError(f"{what}: dist {kind} takes keys {', '.join(keys[kind])}; "
                                 f"missing {missing or 'none'}, unknown {sorted(extra) or 'none'}")
        vals = [parse_duration(v[k], f"{what}.{k}") for k in keys[kind]]
        return Latency(kind, vals[0], vals[-1])
    m = _DIST.match(str(v)) if isinstance(v, str) else None
    if m:
        args = [s for s in m.group(2).split(",") if s.strip()]
        want = 1 if m.group(1) == "constant" else 2
        if len(args) != want:
            raise TransportError(f"{what}: {m.group(1)}() takes {want} duration(s), got {v!r}")
        vals = [parse_duration(s, what) for s in args]
        return Latency(m.group(1), vals[0], vals[-1])
    d = parse_duration(v, what)
    return Latency("uniform", 0, d) if jitter else Latency("constant", d, d)


def _probability(v: Any, what: str) -> float:
    try:
        p = float(v)
    except (TypeError, ValueError):
        raise TransportError(f"{what}: expected a probability in [0, 1), got {v!r}") from None
    if not 0.0 <= p < 1.0:
        raise TransportError(f"{what}: expected a probability in [0, 1), got {v!r}")
    return p


# -- the model ---------------------------------------------------------------------
@dataclass(frozen=True)
class TopicRule:
    """What happens to deliveries on topics whose resolved name matches ``match``."""

    match: str = "*"
    latency: Latency = ZERO
    drop: float = 0.0
    order: str | None = None  # None: keep for reliable/latched ports, stale for best effort

    def __post_init__(self) -> None:
        if self.order is not None and self.order not in ORDERS:
            raise TransportError(f"topic rule '{self.match}': order must be one of {', '.join(ORDERS)}, got {self.order!r}")
        _probability(self.drop, f"topic rule '{self.match}': drop")

    @property
    def is_zero(self) -> bool:
        return self.latency.is_zero and self.drop == 0.0


@dataclass(frozen=True)
class NodeRule:
    """Clock offset (ns, may be negative) and timer lateness of nodes whose name matches ``match``."""

    match: str = "*"
    clock_offset: int = 0
    timer_jitter: Latency = ZERO

    @property
    def is_zero(self) -> bool:
        return self.clock_offset == 0 and self.timer_jitter.is_zero


@dataclass(frozen=True)
class TransportModel:
    """A seeded transport: topic rules, node rules (first match wins in each list)."""

    topics: tuple[TopicRule, ...] = ()
    nodes: tuple[NodeRule, ...] = ()
    seed: int = 0

    @property
    def is_zero(self) -> bool:
        """True when the model changes nothing (the run is bit-for-bit the run without a model)."""
        return all(r.is_zero for r in self.topics) and all(r.is_zero for r in self.nodes)

    def topic_rule(self, name: str) -> TopicRule | None:
        for r in self.topics:
            if fnmatchcase(name, r.match):
                return r
        return None

    def node_rule(self, name: str) -> NodeRule | None:
        for r in self.nodes:
            if fnmatchcase(name, r.match):
                return r
        return None

    def to_dict(self) -> dict[str, Any]:
        """The model as plain data (durations in ns), for summaries."""
        return {
            "seed": self.seed,
            "topics": [{"match": r.match, "latency": r.latency.describe(), "drop": r.drop, "order": r.order or "default"}
                       for r in self.topics],
            "nodes": [{"match": r.match, "clock_offset_ns": r.clock_offset, "timer_jitter": r.timer_jitter.describe()}
                      for r in self.nodes],
        }

    # -- construction -----------------------------------------------------------
    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> "TransportModel":
        """From the YAML document's structure (see the module docstring)."""
        if not isinstance(doc, Mapping):
            raise TransportError(f"a transport model is a mapping with seed, topics, nodes; got {type(doc).__name__}")
        extra = set(doc) - {"seed", "topics", "nodes"}
        if extra:
            raise TransportError(f"unknown transport keys {sorted(extra)}; allowed: seed, topics, nodes")
        topics = []
        for i, t in enumerate(doc.get("topics") or ()):
            t = _rule_doc(t, f"topics[{i}]", {"match", "latency", "drop", "order"})
            topics.append(TopicRule(str(t["match"]), parse_latency(t.get("latency"), f"topics[{i}].latency"),
                                    _probability(t.get("drop", 0.0), f"topics[{i}].drop"), t.get("order")))
        nodes = []
        for i, n in enumerate(doc.get("nodes") or ()):
            n = _rule_doc(n, f"nodes[{i}]", {"match", "clock_offset", "timer_jitter"})
            nodes.append(NodeRule(str(n["match"]), parse_duration(n.get("clock_offset", 0), f"nodes[{i}].clock_offset"),
                                  parse_latency(n.get("timer_jitter"), f"nodes[{i}].timer_jitter", jitter=True)))
        seed = doc.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise TransportError(f"transport seed must be a non-negative integer, got {seed!r}")
        return cls(tuple(topics), tuple(nodes), int(seed))

    @classmethod
    def from_spec(cls, spec: str) -> "TransportModel":
        """From the compact one-line spec (see the module docstring)."""
        doc: dict[str, Any] = {"topics": [], "nodes": []}
        keys = {"topic": {"latency": "latency", "drop": "drop", "order": "order"},
                "node": {"offset": "clock_offset", "clock_offset": "clock_offset", "jitter": "timer_jitter",
                         "timer_jitter": "timer_jitter"}}
        for item in (s.strip() for s in spec.split(";")):
            if not item:
                continue
            toks = re.findall(r"[^\s(]+(?:\([^)]*\))?", item)
            if len(toks) == 1 and toks[0].startswith("seed="):
                try:
                    doc["seed"] = int(toks[0][5:])
                except ValueError:
                    raise TransportError(f"transport spec: seed wants an integer, got {toks[0]!r}") from None
                continue
            if toks[0] not in keys or len(toks) < 2 or "=" in toks[1]:
                raise TransportError(
                    f"transport spec item {item!r}: write 'seed=N', 'topic PATTERN key=value ...' or "
                    f"'node PATTERN key=value ...', items separated by ';'")
            rule: dict[str, Any] = {"match": toks[1]}
            for kv in toks[2:]:
                k, sep, val = kv.partition("=")
                if not sep or k not in keys[toks[0]]:
                    raise TransportError(f"transport spec item {item!r}: unknown or malformed {kv!r}; "
                                         f"{toks[0]} keys: {', '.join(keys[toks[0]])}")
                rule[keys[toks[0]][k]] = val
            doc["topics" if toks[0] == "topic" else "nodes"].append(rule)
        return cls.from_dict(doc)


def _rule_doc(r: Any, where: str, allowed: set[str]) -> Mapping[str, Any]:
    if not isinstance(r, Mapping) or "match" not in r:
        raise TransportError(f"{where}: a rule is a mapping with 'match' (a glob) and {', '.join(sorted(allowed - {'match'}))}")
    extra = set(r) - allowed
    if extra:
        raise TransportError(f"{where}: unknown keys {sorted(extra)}; allowed: {', '.join(sorted(allowed))}")
    return r


def load_transport(source: "str | Path | TransportModel | Mapping | None") -> TransportModel | None:
    """A model from a YAML file path, a compact spec string, a mapping, or a model (None stays None)."""
    if source is None or isinstance(source, TransportModel):
        return source
    if isinstance(source, Mapping):
        return TransportModel.from_dict(source)
    p = Path(str(source))
    text = str(source)
    if p.suffix in (".yaml", ".yml") or p.is_file():
        if not p.is_file():
            raise TransportError(f"transport model file {p} not found")
        import yaml

        try:
            doc = yaml.safe_load(p.read_text()) or {}
        except yaml.YAMLError as e:
            raise TransportError(f"transport model file {p} is not valid YAML: {e}") from None
        try:
            return TransportModel.from_dict(doc)
        except TransportError as e:
            raise TransportError(f"{p}: {e}") from None
    return TransportModel.from_spec(text)


# -- the model at run time -----------------------------------------------------------
def _stream(seed: int, *names: str) -> np.random.Generator:
    key = tuple(zlib.crc32(n.encode()) for n in names)
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed, spawn_key=key)))


class _Draws:
    """Buffered draws of one stream: (lost?, delay ns) per call."""

    __slots__ = ("rng", "lat", "p", "u", "d", "i")

    def __init__(self, rng: np.random.Generator, lat: Latency, p: float) -> None:
        self.rng, self.lat, self.p = rng, lat, p
        self.u: list[float] = []
        self.d: list[int] = []
        self.i = 0

    def next(self) -> tuple[bool, int]:
        if self.i >= len(self.d):
            self.u = self.rng.random(_BLOCK).tolist()
            self.d = self.lat.sample(self.rng, _BLOCK).tolist()
            self.i = 0
        i = self.i
        self.i = i + 1
        return self.u[i] < self.p, self.d[i]


class _TopicCounts:
    __slots__ = ("published", "sent", "delivered", "dropped", "stale", "delays")

    def __init__(self) -> None:
        self.published = self.sent = self.delivered = self.dropped = self.stale = 0
        self.delays: list[int] = []


class Link:
    """One publisher -> subscriber path on one topic: its draws, order state and counts."""

    __slots__ = ("draws", "order", "counts", "sent", "last_arrival", "inflight", "last_seq", "arrivals")

    def __init__(self, draws: _Draws, order: str, counts: _TopicCounts) -> None:
        self.draws, self.order, self.counts = draws, order, counts
        self.sent = 0  # sequence number of the last message sent on this link
        self.last_arrival = -(1 << 62)
        self.inflight = 0
        self.last_seq = 0  # last delivered sequence number

    def send(self, now: int) -> tuple[int, int] | None:
        """A message published at ``now``: (arrival time, sequence) or None when lost."""
        self.sent += 1
        self.counts.sent += 1
        lost, d = self.draws.next()
        if lost:
            self.counts.dropped += 1
            return None
        t = now + d
        if self.order == "keep" and t < self.last_arrival:
            t = self.last_arrival
        if t > self.last_arrival:
            self.last_arrival = t
        return t, self.sent

    def accept(self, seq: int, sent_at: int, now: int) -> bool:
        """At arrival: deliver (True) or discard a stale one (False); counts the outcome."""
        c = self.counts
        if self.order == "stale" and seq < self.last_seq:
            c.stale += 1
            return False
        if seq > self.last_seq:
            self.last_seq = seq
        c.delivered += 1
        c.delays.append(now - sent_at)
        return True


@dataclass
class _NodeTime:
    offset: int
    jitter: _Draws | None
    firings: int = 0
    skipped: int = 0
    lateness: list[int] = field(default_factory=list)


class TransportState:
    """A :class:`TransportModel` at run time: the links' and timers' streams and what they did."""

    def __init__(self, model: TransportModel) -> None:
        self.model = model
        self._counts: dict[str, _TopicCounts] = {}
        self._nodes: dict[str, _NodeTime] = {}

    # nodes ---------------------------------------------------------------------
    def node(self, name: str) -> _NodeTime:
        nt = self._nodes.get(name)
        if nt is None:
            r = self.model.node_rule(name)
            jit = None
            if r is not None and not r.timer_jitter.is_zero:
                jit = _Draws(_stream(self.model.seed, "timer", name), r.timer_jitter, 0.0)
            nt = self._nodes[name] = _NodeTime(r.clock_offset if r else 0, jit)
        return nt

    def offset(self, name: str) -> int:
        return self.node(name).offset

    def next_firing(self, name: str, due: int, period: int, now: int) -> tuple[int, int]:
        """The timer's next (due, firing time) after a firing at ``now`` that was due at ``due``.

        The due time advances by whole periods (skipping those already past, as rcl does); the
        firing is late by a jitter draw.
        """
        nt = self.node(name)
        nxt = due + period
        if nxt <= now:
            k = (now - nxt) // period + 1
            nt.skipped += k
            nxt += k * period
        return nxt, self.first_firing(name, nxt)

    def first_firing(self, name: str, due: int) -> int:
        nt = self.node(name)
        late = nt.jitter.next()[1] if nt.jitter is not None else 0
        nt.lateness.append(late)
        return due + late

    def fired(self, name: str) -> None:
        self.node(name).firings += 1

    # topics --------------------------------------------------------------------
    def link(self, topic: str, publisher: str, subscriber: str, qos: str) -> Link:
        """The link for a (topic, publisher, subscriber) triple (create it on first use)."""
        c = self._counts.get(topic)
        if c is None:
            c = self._counts[topic] = _TopicCounts()
        r = self.model.topic_rule(topic) or TopicRule(topic)
        order = r.order or ("stale" if qos == "sensor" else "keep")
        draws = _Draws(_stream(self.model.seed, "link", topic, publisher, subscriber), r.latency, r.drop)
        return Link(draws, order, c)

    def published(self, topic: str) -> None:
        c = self._counts.get(topic)
        if c is None:
            c = self._counts[topic] = _TopicCounts()
        c.published += 1

    # results -------------------------------------------------------------------
    def delays(self, topic: str) -> np.ndarray:
        """Delays (ns) of every delivered message on ``topic``, in delivery order."""
        c = self._counts.get(topic)
        return np.asarray(c.delays if c else [], dtype=np.int64)

    def summary(self) -> dict[str, Any]:
        """What the model did: per topic the counts and delay percentiles, per node the timers' lateness."""

        def pct(a: Sequence[int]) -> dict[str, float] | None:
            if not len(a):
                return None
            x = np.asarray(a, dtype=float) * 1e-3
            return {"p50": round(float(np.percentile(x, 50)), 3), "p99": round(float(np.percentile(x, 99)), 3),
                    "max": round(float(x.max()), 3), "mean": round(float(x.mean()), 3)}

        topics = {}
        for name in sorted(self._counts):
            c = self._counts[name]
            topics[name] = {"published": c.published, "deliveries": c.sent, "delivered": c.delivered,
                            "dropped": c.dropped, "stale": c.stale,
                            "in_flight": c.sent - c.delivered - c.dropped - c.stale, "delay_us": pct(c.delays)}
        nodes = {}
        for name in sorted(self._nodes):
            nt = self._nodes[name]
            if nt.offset or nt.firings or nt.jitter is not None:
                nodes[name] = {"clock_offset_us": nt.offset * 1e-3, "timer_firings": nt.firings,
                               "skipped_periods": nt.skipped, "timer_late_us": pct(nt.lateness)}
        tot = {k: sum(t[k] for t in topics.values()) for k in ("published", "deliveries", "delivered", "dropped", "stale", "in_flight")}
        return {"model": self.model.to_dict(), "totals": tot, "topics": topics, "nodes": nodes}
