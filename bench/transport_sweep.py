"""Benchmark (issue 7 acceptance): the whole graph on the embedded runtime through a bench-like transport.

For each seed 0..N-1 (N = 20 by default): the start angle is drawn uniformly in
+/-0.5 rad (the same draw as ``bench/graph_sweep.py``), the stand-in's and the
sensor noise's seed is the run's seed, and the graph runs for ``--duration``
seconds through a transport model seeded with the run's seed:

* every topic: per-hop latency uniform 0.3..1.5 ms, 1 % of deliveries lost
  (per subscriber); order per publisher as DDS gives it (reliable topics wait
  behind earlier messages; best-effort sensor topics discard a message a newer
  one overtook, counted as ``stale``; ``--order`` to change);
* every node: each timer firing late by uniform 0..0.2 ms (no drift);
* the sensor drivers (``encoder_driver``, ``strain_driver``, ``psd_driver``): a
  clock offset drawn per run uniformly in +/-``--offset`` ms (default 3 ms)
  per node;
* ``amplifier/applied`` is the DAC's wire, not a DDS hop (on the bench the
  amplifier driver writes the DAC through its sink, a function call): it is
  delivered as it is written; the amplifier driver's clock is the
  acquisition's (the DAC and the ADC are one card);
* the loop's timing designed in (``--latency``, default 6 ms: four hops of
  at most 1.5 ms, truth -> drivers -> stages -> supervisor -> amplifier):
  the amplifier driver writes the command of sample t_k at t_k + latency
  (``playout_latency``), and the coarse stage is designed for that latency
  (``loop_latency``); ``--latency 0`` runs the graph as it is configured
  for one process (each command written as it arrives, no latency in the
  designs).

Prints per run captured_at, in_spec_at, hold RMS/max (last 5 s, true spot),
final phase, and what the transport did (deliveries lost, stale, delay
p50/p99); for a run that did not hold, its phase timeline and the topics that
lost most. Then the median/worst table. Runs are independent and spread over
``--jobs`` processes (default 2, the machine's cores).

    nice -n 10 python bench/transport_sweep.py [--runs 20] [--duration 30] [--jobs 2]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import sys
import time

import numpy as np

from hubbeam_ros.launch_support import loop_timing_overrides
from hubbeam_ros.nodes.graph import graph_nodes
from hubbeam_ros.runtime.sim import run_sim
from hubbeam_ros.runtime.transport import Latency, NodeRule, TopicRule, TransportModel

MS = 1_000_000


def initial_angle(seed: int) -> float:
    return float(np.random.default_rng(np.random.SeedSequence([seed, 0xA11])).uniform(-0.5, 0.5))


def bench_model(seed: int, offset_ms: float = 3.0, order: str | None = None, drop: float = 0.01,
                lat_ms: tuple[float, float] = (0.3, 1.5), jitter_ms: float = 0.2) -> TransportModel:
    """The bench conditions of issue 7 for run ``seed``."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x7A5]))
    drivers = [n.name for n in graph_nodes(simulated=True) if n.name.endswith("_driver") and n.name != "amplifier_driver"]
    jit = Latency("uniform", 0, int(round(jitter_ms * MS)))
    nodes = tuple(NodeRule(d, int(round(rng.uniform(-offset_ms, offset_ms) * MS)), jit) for d in drivers)
    nodes += (NodeRule("*", 0, jit),)
    topics = (TopicRule("/hubbeam/amplifier/applied"),  # the DAC's wire: ideal
              TopicRule("*", Latency("uniform", int(round(lat_ms[0] * MS)), int(round(lat_ms[1] * MS))), drop, order))
    return TransportModel(topics, nodes, seed)


def one_run(seed: int, duration: float, offset_ms: float, order: str | None, latency_s: float = 0.006) -> dict:
    try:
        return _one_run(seed, duration, offset_ms, order, latency_s)
    except Exception as e:  # a run that raises is reported as such; the others go on
        import traceback

        return {"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}


def _one_run(seed: int, duration: float, offset_ms: float, order: str | None, latency_s: float) -> dict:
    model = bench_model(seed, offset_ms, order)
    th0 = initial_angle(seed)
    w0 = time.perf_counter()
    res = run_sim(seed=seed, duration=duration, initial_angle=th0, out=None, transport=model,
                  node_overrides=loop_timing_overrides(latency_s))
    s = dict(res.summary)
    s["wall_s"] = time.perf_counter() - w0
    s["offsets_ms"] = {r.match: r.clock_offset / MS for r in model.nodes if r.match != "*"}
    return s


def held(s: dict) -> bool:
    return s["captured_at"] is not None and s["in_spec_at"] is not None and s["final_phase"] == "hold"


def fmt(v, scale=1.0, nd=2, w=8):
    return f"{'never':>{w}}" if v is None else f"{v * scale:{w}.{nd}f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--offset", type=float, default=3.0, help="driver clock offsets drawn in +/- this many ms")
    ap.add_argument("--order", choices=("keep", "stale", "any"), default=None,
                    help="order policy on every topic (default: keep for reliable, stale for best effort)")
    ap.add_argument("--latency", type=float, default=0.006,
                    help="loop latency designed in, s (amplifier playout and coarse design); 0: none")
    a = ap.parse_args(argv)
    print(f"transport: every topic latency uniform(0.3,1.5) ms, 1 % drops, order {a.order or 'DDS default'}; "
          f"every timer late by uniform(0,0.2) ms; driver clock offsets in +/-{a.offset:g} ms; "
          f"{a.runs} runs x {a.duration:g} s on {a.jobs} processes; "
          f"loop latency designed in: {a.latency * 1e3:g} ms", flush=True)
    rows: dict[int, dict] = {}
    w0 = time.perf_counter()
    print(f"\nseed  start(rad)  captured(s)  in_spec(s)  hold_rms(um)  hold_max(um)  final    lost  stale  "
          f"delay p50/p99(us)  wall(s)", flush=True)
    with cf.ProcessPoolExecutor(max_workers=a.jobs) as ex:
        futs = {ex.submit(one_run, seed, a.duration, a.offset, a.order, a.latency): seed for seed in range(a.runs)}
        for f in cf.as_completed(futs):
            seed = futs[f]
            s = f.result()
            if "error" in s:
                print(f"{seed:4d}  raised {s['error']}\n{s['traceback']}", flush=True)
                continue
            s = rows[seed] = s
            tt = s["transport"]["totals"]
            d = [t["delay_us"] for t in s["transport"]["topics"].values() if t["delay_us"]]
            p50 = np.median([x["p50"] for x in d])
            p99 = max(x["p99"] for x in d)
            print(f"{seed:4d}  {s['initial_angle']:+10.4f}  {fmt(s['captured_at'])}     {fmt(s['in_spec_at'])}    "
                  f"{fmt(s['hold_rms_m'], 1e6)}      {fmt(s['hold_max_m'], 1e6)}  {s['final_phase']:7s} "
                  f"{tt['dropped'] / max(tt['deliveries'], 1) * 100:5.2f}% {tt['stale'] / max(tt['deliveries'], 1) * 100:5.2f}%"
                  f"  {p50:7.0f} / {p99:5.0f}    {s['wall_s']:6.1f}", flush=True)
    ok = [s for s in rows.values() if held(s)]
    if len(rows) < a.runs:
        print(f"\n!! {a.runs - len(rows)} runs raised (above); the table covers the {len(rows)} that finished")
    print(f"\n== {len(ok)}/{len(rows)} runs captured, reached 50 um and held it to the end (final phase hold); "
          f"{time.perf_counter() - w0:.0f} s wall ==")

    def stat(key, scale=1.0):
        vals = [rows[k][key] for k in sorted(rows)]
        good = [v for v in vals if v is not None]
        if len(good) < len(vals):
            med = "n/a" if not good else f"{np.median(good) * scale:.2f}"
            return f"median {med:>8s}   worst never ({len(vals) - len(good)} runs)"
        return f"median {np.median(good) * scale:8.2f}   worst {max(good) * scale:8.2f}"

    print(f"  captured_at (s)   {stat('captured_at')}")
    print(f"  in_spec_at  (s)   {stat('in_spec_at')}")
    print(f"  hold_rms   (um)   {stat('hold_rms_m', 1e6)}")
    print(f"  hold_max   (um)   {stat('hold_max_m', 1e6)}")
    # per topic over all runs: what the transport did
    agg: dict[str, list] = {}
    for s in rows.values():
        for name, t in s["transport"]["topics"].items():
            a_ = agg.setdefault(name, [0, 0, 0, [], []])
            a_[0] += t["deliveries"]
            a_[1] += t["dropped"]
            a_[2] += t["stale"]
            if t["delay_us"]:
                a_[3].append(t["delay_us"]["p50"])
                a_[4].append(t["delay_us"]["p99"])
    print(f"\n  {'topic':32s} {'deliveries':>10s} {'dropped':>8s} {'stale':>7s} {'p50 us':>7s} {'p99 us':>7s}")
    for name in sorted(agg):
        n, dr, st, p50, p99 = agg[name]
        print(f"  {name:32s} {n:10d} {dr / max(n, 1) * 100:7.2f}% {st / max(n, 1) * 100:6.2f}% "
              f"{np.median(p50) if p50 else float('nan'):7.0f} {max(p99) if p99 else float('nan'):7.0f}")
    for seed in sorted(rows):
        s = rows[seed]
        if held(s):
            continue
        print(f"\n-- seed {seed} did not hold (final phase {s['final_phase']}); driver offsets (ms) {s['offsets_ms']}")
        for e in s["phase_timeline"]:
            print(f"   {e['t']:8.3f} s  {e['phase']:7s} {e['detail']}")
    return 0 if len(ok) == len(rows) == a.runs else 1


if __name__ == "__main__":
    sys.exit(main())
