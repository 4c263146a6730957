"""The identification experiment over several hidden PSD tilts: does the 95 % interval hold the truth?

Usage (from the repository root)::

    PYTHONPATH=. .venv/bin/python bench/identify_sweep.py [--seeds 10-15] [--workers 2] [--json FILE]

For each seed: the whole graph on the embedded runtime (``hubbeam sim``), on
the stand-in with a PSD tilt drawn from the seed (``make_tilted_standin``:
8 to 20 deg, uniform) and its friction drawn as usual, started at +/-0.25 rad,
the supervisor's ``excite`` called at 12 s, 200 s in all; then
``hubbeam identify`` on the bag (which reads no hidden setting). Printed per
seed: the hidden tilt and the one found with its 95 % interval, and the
presliding stiffness found against the hub's true compliance (the bag's
``/plant/truth`` hub angle against the motor torque, which the estimator
never reads) and the stand-in's LuGre ``sigma0``. At the end: how many
intervals held the truth.

The seeds 10-15 were first run when this script was written (the test's seeds
3 and 4, and 7, were used while the experiment was developed).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

EXCITE_AT = 12.0
DURATION = 200.0


def one(seed: int, root: str) -> dict:
    from hubbeam_ros.gap.identify import identify_bags
    from hubbeam_ros.gap.truth import probe_compliance
    from hubbeam_ros.nodes.messages import trigger_request
    from hubbeam_ros.rig import load_rig
    from hubbeam_ros.rig.standin import draw_friction, draw_tilt
    from hubbeam_ros.runtime.sim import run_sim

    rig = load_rig()
    out = Path(root) / f"seed{seed}"
    c0 = time.process_time()
    res = run_sim(seed=seed, duration=DURATION, initial_angle=0.25 if seed % 2 else -0.25,
                  plant="hubbeam_ros.rig.standin:make_tilted_standin", out=out,
                  calls=[(EXCITE_AT, "supervisor", "excite", trigger_request())])
    c1 = time.process_time()
    doc = identify_bags([out], rig)
    c2 = time.process_time()
    k_true = probe_compliance(out, rig)  # the truth, which identify never reads
    f = draw_friction(rig, seed)
    done = any(e["detail"].startswith("excite: done") for e in res.summary["phase_timeline"])
    return {"seed": seed, "done": done, "tilt_true": math.degrees(draw_tilt(seed)), "psd_scale": doc["psd_scale"],
            "presliding": doc["presliding"][0], "k_true": k_true,
            "sigma0": f["breakaway_ratio"] * rig.coulomb / f["presliding"], "cpu_sim_s": c1 - c0,
            "cpu_identify_s": c2 - c1}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="10-15", help="first-last (default 10-15)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    lo, hi = (int(v) for v in a.seeds.split("-"))
    seeds = list(range(lo, hi + 1))
    t0 = time.time()
    with tempfile.TemporaryDirectory() as root, ProcessPoolExecutor(a.workers) as ex:
        rows = list(ex.map(one, seeds, [root] * len(seeds)))
    print("| seed | tilt hidden | tilt found, 95 % | holds | k_p found, 95 % (N m/rad) | hub's true | sigma0 | holds true |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    held_t = held_k = 0
    for r in rows:
        e, p = r["psd_scale"], r["presliding"]
        tlo, thi = e["tilt_deg_95"] if e["tilt_deg_95"] else (float("nan"), float("nan"))
        ht = tlo <= r["tilt_true"] <= thi
        held_t += ht
        if p["k_p"] is not None:
            klo, khi = p["k_p_95"]
            hk = klo <= r["k_true"] <= khi
            held_k += hk
            ktxt = f"{p['k_p']:.0f} [{klo:.0f}, {khi:.0f}]"
        else:
            hk, ktxt = False, p["reason"]
        print(f"| {r['seed']} | {r['tilt_true']:.2f} | {e['tilt_deg']:.2f} [{tlo:.2f}, {thi:.2f}] | {'yes' if ht else 'NO'} "
              f"| {ktxt} | {r['k_true']:.0f} | {r['sigma0']:.0f} | {'yes' if hk else 'NO'} |")
    n = len(rows)
    print(f"\ntilt intervals holding the hidden tilt: {held_t}/{n}; stiffness intervals holding the hub's true "
          f"compliance: {held_k}/{n}; experiments run to their end: {sum(r['done'] for r in rows)}/{n}")
    ratios = [r["presliding"]["k_p"] / r["sigma0"] for r in rows if r["presliding"]["k_p"]]
    if ratios:
        print(f"k_p / sigma0: {min(ratios):.3f} to {max(ratios):.3f} (median {np.median(ratios):.3f})")
    print(f"CPU per seed: simulation {np.median([r['cpu_sim_s'] for r in rows]):.1f} s, identify "
          f"{np.median([r['cpu_identify_s'] for r in rows]):.1f} s (median); wall {time.time() - t0:.0f} s")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
