"""Benchmark (issue 3 acceptance): the whole node graph on the embedded runtime, 20 seeded runs.

For each seed 0..N-1: the initial angle is drawn uniformly in +/-0.5 rad, the
stand-in's friction (break-away ratio, presliding angle) across the
datasheet's ranges (``draw_friction``), and ``hubbeam sim`` runs the graph
for ``--duration`` seconds. Prints per-run results and, per fine-stage design
model (the presliding-spring design, then the nominal free-hub design), the
median and worst captured_at, in_spec_at, hold RMS and hold max, and how many
runs captured, reached the spec and held it. Then one profiled run: the
real-time ratio with every topic recorded, and each node's per-callback cost.

    python bench/graph_sweep.py [--runs 20] [--duration 30] [--designs spring,nominal]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time

import numpy as np

from hubbeam_ros.rig import draw_friction, load_rig
from hubbeam_ros.runtime.sim import run_sim


def initial_angle(seed: int) -> float:
    return float(np.random.default_rng(np.random.SeedSequence([seed, 0xA11])).uniform(-0.5, 0.5))


def fmt(v, scale=1.0, nd=2):
    return "   never" if v is None else f"{v * scale:8.{nd}f}"


def table(rows, name):
    cap = [r["captured_at"] for r in rows]
    ins = [r["in_spec_at"] for r in rows]
    ok = [r for r in rows if r["captured_at"] is not None and r["in_spec_at"] is not None and r["final_phase"] == "hold"]
    print(f"\n== fine design '{name}': {len(ok)}/{len(rows)} runs captured, reached 50 um and held it to the end "
          f"(final phase hold) ==")
    def stat(vals, scale=1.0):
        good = [v for v in vals if v is not None]
        if len(good) < len(vals):
            return f"median {'n/a' if not good else f'{np.median(good) * scale:.2f}'}   worst never ({len(vals) - len(good)} runs)"
        return f"median {np.median(good) * scale:8.2f}   worst {max(good) * scale:8.2f}"
    print(f"  captured_at (s)   {stat(cap)}")
    print(f"  in_spec_at  (s)   {stat(ins)}")
    print(f"  hold_rms   (um)   {stat([r['hold_rms_m'] for r in rows], 1e6)}")
    print(f"  hold_max   (um)   {stat([r['hold_max_m'] for r in rows], 1e6)}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--designs", default="spring,nominal")
    a = ap.parse_args(argv)
    rig = load_rig()
    for design in a.designs.split(","):
        rows = []
        print(f"\nseed  start(rad)  break-away  presliding(urad)  captured(s)  in_spec(s)  hold_rms(um)  hold_max(um)  final")
        for seed in range(a.runs):
            fr = draw_friction(rig, seed)
            th0 = initial_angle(seed)
            res = run_sim(seed=seed, duration=a.duration, initial_angle=th0, out=None,
                          node_overrides={"fine_controller": {"design_model": design}})
            s = res.summary
            rows.append(s)
            print(f"{seed:4d}  {th0:+10.4f}  {fr['breakaway_ratio']:10.3f}  {fr['presliding'] * 1e6:16.1f}  "
                  f"{fmt(s['captured_at'])}     {fmt(s['in_spec_at'])}    {fmt(s['hold_rms_m'], 1e6)}      "
                  f"{fmt(s['hold_max_m'], 1e6)}  {s['final_phase']}", flush=True)
        table(rows, design)
    with tempfile.TemporaryDirectory() as tmp:
        res = run_sim(seed=0, duration=a.duration, initial_angle=initial_angle(0), out=f"{tmp}/bag", profile=True)
    print(f"\n== profiled run (seed 0, {a.duration:.0f} s, every topic recorded to MCAP) ==")
    print(f"  real-time ratio {res.realtime_ratio:.2f} (simulated s per CPU s, profiling on), {res.summary['messages']} messages")
    print(f"  {'node':18s} {'callback':34s} {'calls':>7s} {'median us':>10s} {'p99 us':>9s}")
    for node, kinds in res.stats.items():
        for kind, st in kinds.items():
            print(f"  {node:18s} {kind:34s} {st['calls']:7d} {st['median_us']:10.1f} {st['p99_us']:9.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
