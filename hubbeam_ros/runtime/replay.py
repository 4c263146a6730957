"""Bag replay for offline tuning: recorded inputs through a node, with other parameters.

``hubbeam replay BAG --node fine_controller --set fine_controller.hold_rolloff_hz=4.0``
feeds the messages a node subscribes to, as recorded in the bag (in record
order, on the bag's clock), into a fresh instance of that node with the
given parameter overrides, and compares what it publishes with what the
recorded node published: per output topic, the number of messages, and for
command topics the RMS and largest difference of the voltage. This is
open-loop replay: the recorded plant does not react to the new commands, so
it answers "what would this tuning have commanded on that data" (estimator
and filter tuning, thresholds, mode logic), not the closed-loop result;
for that, run ``hubbeam sim`` with the same ``--set``.

The replayed outputs can be written to a new bag (inputs and new outputs,
the latter under ``/replay``) for plotting next to the original.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..blas import single_blas_thread
from ..nodes.base import REPLAYED
from ..nodes.graph import GRAPH, component_class
from .embedded import EmbeddedRuntime, GraphError

__all__ = ["ReplayResult", "replay"]


@dataclass
class ReplayResult:
    node: str
    inputs: dict[str, int]  # topic -> messages fed
    outputs: dict[str, dict[str, Any]] = field(default_factory=dict)  # topic -> comparison

    def as_dict(self) -> dict[str, Any]:
        return {"node": self.node, "inputs": self.inputs, "outputs": self.outputs}


def _voltage(msg: Any) -> float | None:
    v = getattr(msg, "voltage", None)
    return float(v) if v is not None else None


@single_blas_thread
def replay(bag: str | Path, node: str, overrides: Mapping[str, Any] | None = None, *, namespace: str | None = None,
           out: str | Path | None = None, overwrite: bool = False) -> ReplayResult:
    """Replay ``bag``'s recorded inputs of ``node`` through a new instance with ``overrides``."""
    from .bag import BagWriter, read_bag

    names = {n.name: n for n in GRAPH}
    if node not in names:
        raise GraphError(f"no node '{node}' in the graph; nodes: {', '.join(names)}")
    comp = component_class(names[node])(dict(overrides or {}))
    data0 = read_bag(bag, topics=[], namespace=namespace)
    ns = data0.namespace
    rt_probe = EmbeddedRuntime(namespace=ns)
    ins = [rt_probe.resolve(p.topic) for p in comp.subscribes]
    outs = [rt_probe.resolve(p.topic) for p in comp.publishes]
    have_in = [t for t in ins if t in data0.available]
    missing = [t for t in ins if t not in data0.available]
    if not have_in:
        raise GraphError(f"the bag has none of the topics node '{node}' subscribes to ({', '.join(ins)}); "
                         f"it has: {', '.join(sorted(data0.available))}")
    data = read_bag(bag, topics=have_in + [t for t in outs if t in data0.available], namespace=ns)
    events: list[tuple[int, int, str, Any]] = []
    for i, topic in enumerate(have_in):
        td = data.topics[topic]
        for rec, msg in zip(td.record_ns.tolist(), td.messages()):
            events.append((int(rec), i, topic, msg))
    events.sort(key=lambda e: (e[0], e[1]))
    writer = None
    if out is not None:
        writer = BagWriter(out, overwrite=overwrite, custom_data={"hubbeam.tool": "hubbeam replay", "hubbeam.source": str(bag)})
        writer.open()
    rt = EmbeddedRuntime(namespace=ns, remap={t: "/replay" + t for t in outs}, recorder=writer)
    got: dict[str, list[tuple[int, Any]]] = {t: [] for t in outs}
    try:
        rt.add(comp, node)
        for t in outs:
            rt.tap("/replay" + t, lambda m, now, _t=t: got[_t].append((now, m)))
        if writer is not None:
            for topic in have_in:
                writer.add_topic(topic, data.available[topic], qos="sensor")
        start = events[0][0] if events else 0
        rt.now = start
        for rec, _, topic, msg in events:
            if writer is not None:
                writer.write(topic, msg, rec)
            rt.inject(topic, msg, rec, publisher=REPLAYED)
    except BaseException:
        if writer is not None:
            writer.abort()
        raise
    if writer is not None:
        writer.close()
    res = ReplayResult(node, {t: len(data.topics[t]) for t in have_in})
    for t in outs:
        new = got[t]
        entry: dict[str, Any] = {"replayed": len(new)}
        if t in data.topics:
            old = data.topics[t].messages()
            entry["recorded"] = len(old)
            ov = {m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec: _voltage(m) for m in old if hasattr(m, "header")}
            diffs = []
            for _, m in new:
                if not hasattr(m, "header"):
                    continue
                k = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
                a, b = _voltage(m), ov.get(k)
                if a is not None and b is not None and math.isfinite(a) and math.isfinite(b):
                    diffs.append(a - b)
            if diffs:
                d = np.asarray(diffs)
                entry.update({"compared": len(d), "voltage_rms_diff": float(np.sqrt(np.mean(d**2))),
                              "voltage_max_diff": float(np.max(np.abs(d)))})
        res.outputs[t] = entry
    if missing:
        res.outputs["_missing_inputs"] = {"topics": missing}
    return res
