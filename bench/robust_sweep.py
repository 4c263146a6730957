"""Benchmark (issue 8 acceptance): the whole graph on imperfect rigs, alone and two at a time.

Run ``seed`` (0..N-1) uses the plug-in plant
``hubbeam_ros.rig.standin:make_imperfect_standin`` with that seed: the
stand-in's friction drawn across the datasheet (as the default stand-in),
plus the imperfections ``IMPERFECTION_SETS[seed % 10]`` (an amplifier dead
band 0.05-0.5 V, an input delay 1-12 ms, a motor gain 0.65-1.35, beam B's
stiffness 0.9-1.1 of beam A's, alone and in pairs), magnitudes uniform in
their ranges; the start angle is drawn in
+/-0.5 rad. The graph runs on the embedded runtime (``run_sim``), scored on
the true spot over the last 5 s. Prints each run, then per imperfection set
and overall: runs held, time to spec (median / worst), hold RMS and max.

The controllers are those of the datasheet rig; nothing here is tuned to
the draws (the imperfections are the stand-in's hidden settings, which the
graph never reads).

    nice -n 10 python bench/robust_sweep.py [--runs 40] [--duration 40] [--jobs 2]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import sys
import time

import numpy as np

from hubbeam_ros.rig.standin import IMPERFECTION_SETS, draw_imperfections
from hubbeam_ros.runtime.sim import run_sim

PLANT = "hubbeam_ros.rig.standin:make_imperfect_standin"


def initial_angle(seed: int) -> float:
    return float(np.random.default_rng(np.random.SeedSequence([seed, 0x2B57])).uniform(-0.5, 0.5))


def one_run(seed: int, duration: float, overrides: dict | None = None) -> dict:
    w0 = time.perf_counter()
    try:
        s = dict(run_sim(seed=seed, duration=duration, initial_angle=initial_angle(seed), plant=PLANT,
                         node_overrides=overrides).summary)
    except Exception as e:  # a run that raises is reported as such; the others go on
        return {"seed": seed, "error": f"{type(e).__name__}: {e}"}
    s["wall_s"] = time.perf_counter() - w0
    s["effects"] = draw_imperfections(seed)
    return s


def held(s: dict) -> bool:
    return "error" not in s and s["in_spec_at"] is not None and s["final_phase"] == "hold"


def _fmt(v, scale=1.0, nd=2):
    return "never" if v is None else f"{v * scale:.{nd}f}"


def _stats(rows: list[dict]) -> str:
    ok = [r for r in rows if held(r)]
    ts = [r["in_spec_at"] for r in ok]
    rms = [r["hold_rms_m"] * 1e6 for r in ok]
    mx = [r["hold_max_m"] * 1e6 for r in ok]
    if not ok:
        return f"{len(ok):2d}/{len(rows):2d} held"
    return (f"{len(ok):2d}/{len(rows):2d} held; to spec {np.median(ts):6.2f} / {max(ts):6.2f} s; "
            f"hold RMS {np.median(rms):7.2f} / {max(rms):7.2f} um; max {np.median(mx):7.2f} / {max(mx):7.2f} um")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="a node parameter for every run (repeatable), as hubbeam sim --set")
    a = ap.parse_args(argv)
    from hubbeam_ros.cli import _parse_sets

    overrides = _parse_sets(a.set)
    print(f"robust sweep: {a.runs} runs x {a.duration:g} s of the whole graph on {PLANT}, {a.jobs} processes"
          + (f"; parameters {overrides}" if overrides else ""), flush=True)
    print("\nseed  start(rad)  imperfections                              in_spec(s)  hold_rms(um)  hold_max(um)  final", flush=True)
    rows: list[dict] = []
    w0 = time.perf_counter()
    with cf.ProcessPoolExecutor(max_workers=a.jobs) as ex:
        for s in ex.map(one_run, range(a.runs), [a.duration] * a.runs, [overrides] * a.runs):
            rows.append(s)
            if "error" in s:
                print(f"{s['seed']:4d}  raised {s['error']}", flush=True)
                continue
            eff = ", ".join(f"{k} {v * (1e3 if k == 'input_delay' else 1):.3g}{' ms' if k == 'input_delay' else ' V' if k == 'deadzone' else ''}"
                            for k, v in s["effects"].items())
            print(f"{s['seed']:4d}  {s['initial_angle']:+10.4f}  {eff:40s}  {_fmt(s['in_spec_at']):>10s}  "
                  f"{_fmt(s['hold_rms_m'], 1e6):>12s}  {_fmt(s['hold_max_m'], 1e6):>12s}  {s['final_phase']}", flush=True)
    print(f"\n== {sum(held(r) for r in rows)}/{len(rows)} runs reached 50 um and held it to the end; "
          f"{time.perf_counter() - w0:.0f} s wall ==")
    for i, names in enumerate(IMPERFECTION_SETS):
        sub = [r for r in rows if r["seed"] % len(IMPERFECTION_SETS) == i]
        print(f"  {' + '.join(names):24s} {_stats(sub)}")
    print(f"  {'all':24s} {_stats(rows)}")
    return 0 if all(held(r) for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
