"""The cases a new user tried in issue 10, diagnosed as the benchmark would (one seed, printed).

Usage (from the repository root)::

    PYTHONPATH=. .venv/bin/python bench/gap_cases.py [pair] [ritz] [tilt] [-v]

Each case: a 30 s fit bag of pulses, two 30 s validation bags (steps; a
closed-loop pointing run with the nominal rig's controllers, holding the
readings the loop used), seed 5:

- ``pair``: a motor gain of 1.1 with a 0.2 V dead band (stand-in);
- ``ritz``: the one-mode Rayleigh-Ritz plant of ``examples/``, no effect added
  (written apart from this package's physics: the right verdict is
  ``unexplained``);
- ``tilt``: a PSD tilted by 15 degrees (stand-in).

Prints the verdict, its parameters, the ranking's head, the best pairs, the
reason, what the bags' rests say of the PSD tilt (``identifiability``) and the
CPU time of the diagnosis. ``-v`` shows the diagnosis's progress.
"""

from __future__ import annotations

import math
import sys
import time

import numpy as np

from hubbeam_ros.gap import diagnose, recording_from_outputs
from hubbeam_ros.gap.benchmark import closed_loop_recording, excitation
from hubbeam_ros.rig import load_rig, load_rig_dict, simulate, standin_from_settings

RIG = load_rig()
SEED = 5


def bags(make_plant, seed: int = SEED) -> list:
    out = []
    for role, kind in (("fit", "pulses"), ("val1", "steps")):
        rng = np.random.default_rng([seed, {"fit": 11, "val1": 12}[role]])
        volt, th0 = excitation(kind, seed, 30.0)
        outs = simulate(make_plant(), volt, RIG.dt, hub_angle=th0)
        out.append(recording_from_outputs(RIG, outs, volt, rng, source=role))
    out.append(closed_loop_recording(make_plant(), seed * 7 + 13, 30.0, "val2"))
    return out


def run(name: str, make_plant, verbose: bool) -> None:
    fit, v1, v2 = bags(make_plant)
    c0 = time.process_time()
    d = diagnose(fit, [v1, v2], progress=print if verbose else None)
    v = d.doc["verdict"]
    print(f"{name}: verdict {v['effect']} (effects {v['effects']}), gap {v['gap_before']:.2f} -> {v['gap_after']:.2f} "
          f"floor {v['floor']:.2f}, shrink {v['shrink']:.0%}; params {v['params']}; "
          f"diagnosis {time.process_time() - c0:.1f} s CPU")
    print("   ranking:", [(r["effect"], r["gap_after"]) for r in d.doc["ranking"][:4]])
    print("   pairs:", [(p["effect"], p["gap_after"]) for p in d.doc.get("pairs", [])[:3]])
    print("   reason:", v["reason"])
    print("   PSD tilt from the rests:", d.doc["identifiability"]["psd_tilt"]["reason"])


def main(argv: list[str]) -> int:
    verbose = "-v" in argv
    which = [a for a in argv if a != "-v"] or ["pair", "ritz", "tilt"]
    unknown = set(which) - {"pair", "ritz", "tilt"}
    if unknown:
        print(f"gap_cases: unknown case(s) {', '.join(sorted(unknown))}; cases: pair, ritz, tilt", file=sys.stderr)
        return 2
    if "pair" in which:
        run("gain 1.1 + dead band 0.2 V",
            lambda: standin_from_settings(RIG, {"friction": {"law": "nominal"}, "effects": {"motor_gain": 1.1, "deadzone": 0.2}}),
            verbose)
    if "ritz" in which:
        from examples.rayleigh_ritz_plant import make_plant

        run("Rayleigh-Ritz plant, no effect", lambda: make_plant(load_rig_dict(), 0), verbose)
    if "tilt" in which:
        run("PSD tilt 15 deg",
            lambda: standin_from_settings(RIG, {"friction": {"law": "nominal"}, "effects": {"psd_tilt": math.radians(15)}}),
            verbose)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
