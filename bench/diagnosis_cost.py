"""What a diagnosis costs: CPU against bag length and the number of candidates (issue 10's budget: at
most 30 s of CPU for a 30 s fit bag with two validation bags, pairs included).

Usage (from the repository root)::

    PYTHONPATH=. .venv/bin/python bench/diagnosis_cost.py [--lengths 10,20,30] [--seed 1]

Three pointing runs of the stand-in (``hubbeam sim``, friction drawn by ``--seed``; from +0.3, -0.25 and
+0.15 rad) of the longest length are recorded once; each length's diagnosis takes the first L seconds
of each (the first as the fit bag, the other two as validation) with every candidate, then with the
hub's and the drive's only. CPU is the process's (all its threads), after the bags are read.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path


def _cut(rec, seconds: float):
    from dataclasses import replace

    n = min(rec.n, int(round(seconds / rec.dt)))
    return replace(rec, **{k: getattr(rec, k)[:n] for k in ("t", "voltage", "encoder", "strain_a", "strain_b",
                                                             "psd_x", "psd_valid")})


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lengths", default="10,20,30")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    lengths = [float(x) for x in a.lengths.split(",")]
    from hubbeam_ros.gap import diagnose, recording_from_bag
    from hubbeam_ros.gap.candidates import EFFECTS
    from hubbeam_ros.rig import load_rig
    from hubbeam_ros.runtime.sim import run_sim

    rig = load_rig()
    with tempfile.TemporaryDirectory() as tmp:
        recs = []
        for i, angle in enumerate((0.3, -0.25, 0.15)):
            out = Path(tmp) / f"b{i}"
            run_sim(seed=a.seed + i, duration=max(lengths), initial_angle=angle, out=out)
            recs.append(recording_from_bag(out))
    half = [e for e in EFFECTS if e in ("hub_stiction", "coulomb_friction", "viscous_friction", "motor_gain",
                                        "actuator_deadzone", "input_delay")]
    print("| bag length | candidates | verdict | CPU | wall |")
    print("| --- | --- | --- | --- | --- |")
    for L in lengths:
        fit, *val = (_cut(r, L) for r in recs)
        for label, eff in (("all", EFFECTS), ("hub and drive", half)):
            c0, w0 = time.process_time(), time.perf_counter()
            d = diagnose(fit, val, rig, effects=eff)
            c1, w1 = time.process_time(), time.perf_counter()
            print(f"| {L:.0f} s (+2 x {L:.0f} s) | {label} ({len(eff)}) | {d.doc['verdict']['effect']} | "
                  f"{c1 - c0:.1f} s | {w1 - w0:.1f} s |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
