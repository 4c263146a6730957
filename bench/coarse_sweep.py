"""Benchmark: the coarse stage across seeds, start angles and stand-in friction.

For each seed: the stand-in's hidden friction is drawn from the seed
(:func:`hubbeam_ros.rig.draw_friction`: break-away 1.1-1.6 x Coulomb,
presliding 3-30 urad), the start angle uniformly in +/-0.5 rad, and the
closed loop (:func:`hubbeam_ros.control.closed_loop.run_closed_loop`: sensor
chain, coarse stage, supervisor) runs until a little after the hand-over to
the fine stage. The fine stage here is the 0 V placeholder, so the figures
are the coarse stage's own. Printed per run:

* ``capture``: first time the true spot is within the PSD range (10 mm);
* ``stays``: time from which it stays within 10 mm to the end of the run;
* ``handover``: the supervisor's hand-over time, and ``|s|@ho`` the true
  spot error then;
* ``strain``: the largest |strain| at either gauge (true, not read) and
  ``|V|``: the largest command, both over the COARSE phase;
* ``ring``: the true spot's peak-to-peak over the 0.2 s before the
  hand-over (the motion the fine stage inherits).

Then medians and worst cases, and the same for a few runs on the stand-in
whose hub never sticks. Run: ``make bench`` or ``python bench/coarse_sweep.py
[--seeds N] [--no-stiction-seeds N] [--duration S] [--coarse-params JSON]``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from hubbeam_ros.control.closed_loop import ZeroFine, run_closed_loop
from hubbeam_ros.control.coarse import CoarseController
from hubbeam_ros.rig import draw_friction, load_rig, make_no_stiction_standin, make_standin


def one(rig, coarse, plant, seed: int, theta0: float, duration: float) -> dict:
    res = run_closed_loop(plant, rig, seed=seed, duration=duration, initial_angle=theta0, fine_factory=ZeroFine, coarse=coarse)
    t, s = res.t, res.true_spot
    inside = np.abs(s) <= rig.psd_radius
    out = np.flatnonzero(~inside)
    stays = None if inside.size == 0 or not inside[-1] else (float(t[out[-1] + 1]) if out.size else 0.0)
    coarse_mask = np.array([p == "coarse" for p in res.phase])
    ho = res.stats["handover_at"]
    ring = None
    if ho is not None:
        w = (t > ho - 0.2) & (t <= ho)
        ring = float(np.ptp(s[w])) if w.any() else None
    return {
        "seed": seed,
        "theta0": theta0,
        "capture": res.summary["captured_at"],
        "stays": stays,
        "handover": ho,
        "spot_ho": abs(res.stats["spot_at_handover"]) if ho is not None else None,
        "strain": float(np.max(np.abs(np.r_[res.strain_a[coarse_mask], res.strain_b[coarse_mask]]))),
        "volt": float(np.max(np.abs(res.voltage[coarse_mask]))),
        "ring": ring,
        "friction": draw_friction(rig, seed),
    }


def fmt(x, scale=1.0, spec="{:7.3f}") -> str:
    return spec.format(x * scale) if x is not None else "   none"


def table(rows: list[dict], title: str, show_friction: bool) -> None:
    print(title)
    head = f"{'seed':>4s} {'theta0':>7s} {'capture':>7s} {'stays':>7s} {'handover':>8s} {'|s|@ho':>7s} {'ring':>7s} {'strain':>7s} {'|V|':>6s}"
    if show_friction:
        head += f" {'F_s/F_c':>7s} {'presl.':>7s}"
    print(head)
    print(f"{'':4s} {'rad':>7s} {'s':>7s} {'s':>7s} {'s':>8s} {'mm':>7s} {'mm pp':>7s} {'ue':>7s} {'V':>6s}" + (f" {'':>7s} {'urad':>7s}" if show_friction else ""))
    for r in rows:
        line = (f"{r['seed']:4d} {r['theta0']:+7.3f} {fmt(r['capture'])} {fmt(r['stays'])} {fmt(r['handover'], spec='{:8.3f}')} "
                f"{fmt(r['spot_ho'], 1e3)} {fmt(r['ring'], 1e3)} {r['strain'] * 1e6:7.1f} {r['volt']:6.2f}")
        if show_friction:
            line += f" {r['friction']['breakaway_ratio']:7.2f} {r['friction']['presliding'] * 1e6:7.1f}"
        print(line)


def summary(rows: list[dict], label: str) -> None:
    def col(k, scale=1.0):
        v = [r[k] for r in rows]
        bad = sum(x is None for x in v)
        v = np.array([x for x in v if x is not None], dtype=float) * scale
        return v, bad

    cap, cap_none = col("capture")
    stay, stay_none = col("stays")
    ho, ho_none = col("handover")
    sho, _ = col("spot_ho", 1e3)
    ring, _ = col("ring", 1e3)
    strain, _ = col("strain", 1e6)
    volt, _ = col("volt")
    n = len(rows)
    print(f"summary {label} ({n} runs): capture (spot < 10 mm) median {np.median(cap):.2f} s, worst {cap.max():.2f} s"
          f" ({cap_none} never); stays within 10 mm from median {np.median(stay):.2f} s, worst {stay.max():.2f} s ({stay_none} not at the end)")
    print(f"summary {label}: hand-over median {np.median(ho):.2f} s, worst {ho.max():.2f} s ({ho_none} none);"
          f" |spot| at hand-over median {np.median(sho):.2f} mm, worst {sho.max():.2f} mm;"
          f" spot peak-to-peak over the 0.2 s before it median {np.median(ring):.2f} mm pp, worst {ring.max():.2f} mm pp")
    print(f"summary {label}: max |strain| median {np.median(strain):.1f} ue, worst {strain.max():.1f} ue (gauge full scale 200);"
          f" max |V| median {np.median(volt):.2f} V, worst {volt.max():.2f} V (limit 10)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--no-stiction-seeds", type=int, default=5)
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run")
    ap.add_argument("--coarse-params", default="", help="JSON overrides of config/coarse_controller.yaml")
    args = ap.parse_args()
    rig = load_rig()
    coarse = CoarseController(rig, json.loads(args.coarse_params) if args.coarse_params else None)
    angles = np.random.default_rng(np.random.SeedSequence([2026, 0xC0A5])).uniform(-0.5, 0.5, args.seeds + args.no_stiction_seeds)
    c0 = time.process_time()
    rows = [one(rig, coarse, make_standin(rig, s), s, float(angles[s]), args.duration) for s in range(args.seeds)]
    rows_ns = [one(rig, coarse, make_no_stiction_standin(rig, s), s, float(angles[args.seeds + s]), args.duration)
               for s in range(args.no_stiction_seeds)]
    cpu = time.process_time() - c0
    table(rows, "stand-in (LuGre stiction drawn per seed, 5 modes per beam):", True)
    print()
    if rows_ns:
        table(rows_ns, "no-stiction stand-in (nominal sliding law, 5 modes per beam):", False)
        print()
    summary(rows, "stiction")
    if rows_ns:
        summary(rows_ns, "no-stiction")
    print(f"cpu {cpu:.1f} s for {len(rows) + len(rows_ns)} runs of {args.duration:g} s")


if __name__ == "__main__":
    main()
