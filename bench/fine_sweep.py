"""Benchmark: the fine stage, with the presliding-spring design and with the nominal one.

Two tables, each for ``design_model: spring`` (probe, micro-steps, stuck-hub
LQG hold, free-hub LQG when the hub does not stick) and for
``design_model: nominal`` (what a designer holding only the nominal
free-hub, tanh-friction model builds: the same free-hub LQG from hand-over
on). The stand-in's hidden friction is drawn per seed across the datasheet's
ranges (:func:`hubbeam_ros.rig.draw_friction`: break-away 1.1-1.6 x Coulomb,
presliding 3-30 urad); a few runs use the stand-in whose hub never sticks.

1. **Hand-over states** (the fine stage alone): the stand-in is put at a hub
   angle giving a spot of 1 to 6 mm (drawn per seed), either at rest, with
   the beam ringing from a short pulse pair 0.3 s before, or with the hub
   sliding from a kick 5 ms before (kind cycles with the seed); the fine
   stage runs at 1 kHz through the sensor chain (PSD with a seeded noise
   stream, encoder, DAC, zero-order hold). Times are from the start of fine.
2. **Full runs** (:func:`hubbeam_ros.control.closed_loop.run_closed_loop`:
   coarse stage, supervisor, fine stage) from rest at a hub angle drawn in
   +/-0.5 rad (the same draw as ``bench/coarse_sweep.py``). ``in_spec`` is
   from the start of the run (the contract's ``in_spec_at``), ``from ho``
   from the (first) hand-over.

Scored on the *true* spot (``plant.true_spot()``): ``in_spec`` is the
earliest time after which it stays within ``rig.fine_bound`` (50 um) of the
target to the end; ``rms``/``max`` are over the last ``rig.hold_window``
(5 s). A run passes when it is in spec at the end.

Run: ``make bench`` or ``python bench/fine_sweep.py [--seeds N]
[--no-stiction-seeds N] [--duration S] [--full-duration S] [--no-full]
[--no-handover] [--designs spring,nominal]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hubbeam_ros.control.closed_loop import run_closed_loop, summarize
from hubbeam_ros.control.coarse import CoarseController
from hubbeam_ros.control.fine import FineController
from hubbeam_ros.rig import Dac, Encoder, Psd, draw_friction, load_rig, make_no_stiction_standin, make_standin
from hubbeam_ros.rig.friction import NominalFriction

KINDS = ("rest", "ring", "slide")


def handover_state(plant, rig, seed: int) -> tuple[float, str, float]:
    """Put ``plant`` in a seeded hand-over state; returns ``(theta0, kind, u_applied)``."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xF1E5]))
    spot = rng.uniform(1e-3, 6e-3) * rng.choice([-1.0, 1.0])
    theta0 = spot / rig.D
    kind = KINDS[seed % len(KINDS)]
    plant.reset(theta0)
    dt = rig.dt
    free = isinstance(plant.friction, NominalFriction)
    toward = -np.sign(theta0)
    if kind == "ring":  # a +/- pulse pair 0.3 s before: the beams ring, the hub ends near where it was
        a = 1.2
        for k in range(300):
            plant.advance(a if k < 3 else (-a if k < 6 else 0.0), dt)
    elif kind == "slide":  # a kick 5 ms before: the hub is still sliding at hand-over
        a = 0.15 if free else 1.0  # a free hub moves far on a stuck hub's kick
        for k in range(7):
            plant.advance(a * toward if k < 2 else 0.0, dt)
    return float(theta0), kind, 0.0


def run_handover(rig, plant, fine: FineController, seed: int, duration: float) -> dict:
    """The fine stage alone from a seeded hand-over state; scored like the contract."""
    theta0, kind, u0 = handover_state(plant, rig, seed)
    noise = np.random.default_rng(np.random.SeedSequence([int(seed), 3]))
    psd, enc, dac = Psd.from_rig(rig, noise), Encoder.from_rig(rig), Dac.from_rig(rig)
    fine.reset()
    fine.start(0.0, u0, float(enc.read(plant.outputs()["hub_angle"])))
    n = int(round(duration / rig.dt))
    t = np.arange(n) * rig.dt
    spot = np.empty(n)
    for k in range(n):
        o = plant.outputs()
        x, _, ok = psd.read(o["spot_x"], o["spot_y"])
        u = dac(fine.step(float(t[k]), x, ok, float(enc.read(o["hub_angle"]))))
        fine.track(u)
        spot[k] = plant.true_spot()
        plant.advance(u, rig.dt)
    sm = summarize(t, spot, [fine.mode] * n, rig, target_x=fine.target_x)
    st = fine.status()
    return {"seed": seed, "kind": kind, "spot0": theta0 * rig.D, "in_spec": sm["in_spec_at"], "rms": sm["hold_rms_m"],
            "max": sm["hold_max_m"], "mode": st["mode"], "pairs": st["pairs"], "k_id": st["k_identified"]}


def run_full(rig, plant, coarse, seed: int, theta0: float, duration: float, design: str) -> dict:
    res = run_closed_loop(plant, rig, seed=seed, duration=duration, initial_angle=theta0, coarse=coarse,
                          fine_params={"design_model": design}, record=False)
    sm, st = res.summary, res.stats
    ho = st["handover_at"]
    return {"seed": seed, "theta0": theta0, "in_spec": sm["in_spec_at"], "ho": ho,
            "from_ho": (sm["in_spec_at"] - ho) if (sm["in_spec_at"] is not None and ho is not None) else None,
            "rms": sm["hold_rms_m"], "max": sm["hold_max_m"], "phase": sm["final_phase"], "handovers": st["handovers"],
            "mode": st["final_fine_mode"]}


def k_true(rig, seed: int) -> float:
    f = draw_friction(rig, seed)
    return f["breakaway_ratio"] * rig.coulomb / f["presliding"]


def f_(x, scale=1.0, spec="{:7.2f}") -> str:
    return spec.format(x * scale) if x is not None else "   none"


def summary_line(rows: list[dict], label: str, from_key: str = "in_spec") -> str:
    ok = [r for r in rows if r["in_spec"] is not None]
    n = len(rows)
    if not ok:
        return f"{label}: 0/{n} in spec at the end"
    tin = np.array([r[from_key] for r in ok], dtype=float)
    rms = np.array([r["rms"] for r in ok]) * 1e6
    mx = np.array([r["max"] for r in ok]) * 1e6
    worst_all = max(r["max"] for r in rows) * 1e6
    return (f"{label}: {len(ok)}/{n} in spec at the end; in_spec_at median {np.median(tin):.2f} s, worst {tin.max():.2f} s;"
            f" hold rms median {np.median(rms):.2f} um, worst {rms.max():.2f} um; hold max median {np.median(mx):.2f} um,"
            f" worst {mx.max():.2f} um (worst of all runs {worst_all:.0f} um)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--no-stiction-seeds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=15.0, help="simulated seconds per hand-over run")
    ap.add_argument("--full-duration", type=float, default=25.0, help="simulated seconds per full run")
    ap.add_argument("--no-full", action="store_true", help="skip the full closed-loop runs")
    ap.add_argument("--no-handover", action="store_true", help="skip the hand-over runs")
    ap.add_argument("--designs", default="spring,nominal")
    args = ap.parse_args()
    rig = load_rig()
    designs = [d.strip() for d in args.designs.split(",") if d.strip()]
    c0 = time.process_time()
    lines: list[str] = []
    if not args.no_handover:
        for design in designs:
            fine = FineController(rig, {"design_model": design})
            rows = [run_handover(rig, make_standin(rig, s), fine, s, args.duration) for s in range(args.seeds)]
            rows_ns = [run_handover(rig, make_no_stiction_standin(rig, s), fine, 1000 + s, args.duration) for s in range(args.no_stiction_seeds)]
            print(f"hand-over states, design_model={design} (times from the start of fine; {args.duration:g} s runs)")
            print(f"{'seed':>5s} {'kind':>5s} {'spot0':>6s} {'k_p':>6s} {'k_id':>6s} {'in_spec':>7s} {'rms':>6s} {'max':>7s} {'mode':>8s} {'pairs':>5s}")
            print(f"{'':5s} {'':5s} {'mm':>6s} {'kN m':>6s} {'kN m':>6s} {'s':>7s} {'um':>6s} {'um':>7s}")
            for r, ns in [(r, False) for r in rows] + [(r, True) for r in rows_ns]:
                kt = "  free" if ns else f"{k_true(rig, r['seed']) / 1e3:6.2f}"
                print(f"{r['seed']:5d} {r['kind']:>5s} {r['spot0'] * 1e3:+6.2f} {kt} {f_(r['k_id'], 1e-3, '{:6.2f}')} {f_(r['in_spec'])}"
                      f" {f_(r['rms'], 1e6, '{:6.2f}')} {f_(r['max'], 1e6, '{:7.1f}')} {r['mode']:>8s} {r['pairs']:5d}")
            lines.append(summary_line(rows, f"hand-over {design:7s} stiction   ({args.seeds:2d})"))
            if rows_ns:
                lines.append(summary_line(rows_ns, f"hand-over {design:7s} no-stiction ({args.no_stiction_seeds:2d})"))
            print()
    if not args.no_full:
        coarse = CoarseController(rig)
        angles = np.random.default_rng(np.random.SeedSequence([2026, 0xC0A5])).uniform(-0.5, 0.5, args.seeds + args.no_stiction_seeds)
        for design in designs:
            rows = [run_full(rig, make_standin(rig, s), coarse, s, float(angles[s]), args.full_duration, design) for s in range(args.seeds)]
            rows_ns = [run_full(rig, make_no_stiction_standin(rig, s), coarse, s, float(angles[args.seeds + s]), args.full_duration, design)
                       for s in range(args.no_stiction_seeds)]
            print(f"full runs (coarse + supervisor + fine), design_model={design} ({args.full_duration:g} s runs)")
            print(f"{'seed':>5s} {'theta0':>7s} {'k_p':>6s} {'handover':>8s} {'in_spec':>7s} {'from ho':>7s} {'rms':>6s} {'max':>9s} {'phase':>6s} {'h.o.':>4s} {'mode':>8s}")
            print(f"{'':5s} {'rad':>7s} {'kN m':>6s} {'s':>8s} {'s':>7s} {'s':>7s} {'um':>6s} {'um':>9s}")
            for r, ns in [(r, False) for r in rows] + [(r, True) for r in rows_ns]:
                kt = "  free" if ns else f"{k_true(rig, r['seed']) / 1e3:6.2f}"
                print(f"{r['seed']:5d} {r['theta0']:+7.3f} {kt} {f_(r['ho'], 1.0, '{:8.3f}')} {f_(r['in_spec'])} {f_(r['from_ho'])}"
                      f" {f_(r['rms'], 1e6, '{:6.2f}')} {f_(r['max'], 1e6, '{:9.1f}')} {r['phase']:>6s} {r['handovers']:4d} {r['mode']:>8s}")
            lines.append(summary_line(rows, f"full      {design:7s} stiction   ({args.seeds:2d})"))
            if rows_ns:
                lines.append(summary_line(rows_ns, f"full      {design:7s} no-stiction ({args.no_stiction_seeds:2d})"))
            print()
    for ln in lines:
        print(ln)
    print(f"cpu {time.process_time() - c0:.1f} s")


if __name__ == "__main__":
    main()
