"""How closely does ``hubbeam resim`` on a diagnosed model repeat a stand-in run? Side by side with
how closely the stand-in repeats itself.

Usage (from the repository root)::

    PYTHONPATH=. .venv/bin/python bench/resim_spread.py [--seed 1] [--angle 0.3] [--draws 6] [--workers 2]

1. ``hubbeam sim`` on the stand-in (friction drawn by ``--seed``), from ``--angle``, 30 s: the "recorded"
   run; a second run (seed + 1, the opposite side, -0.8 x the angle) as validation;
2. ``hubbeam diagnose`` on them, ``--save-model``;
3. ``hubbeam resim`` of the recorded run on that model with ``--noise-draws N`` (and ``--structure``):
   the model's spread;
4. the stand-in itself (the same rig: the same seed's friction, the same start) with the sensor drivers
   seeded 1..N: the rig's own spread under sensor noise alone.

A time to spec comes from a sequence of micro-step slips, each set off by readings a few LSB apart, so
one run is one draw: the comparison is of the two spreads, not of one run with another. The diagnosis
sees only the bags; the stand-in's settings are read here only to run the stand-in again.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

def _fmt(vals, scale=1.0, unit=""):
    got = sorted(v for v in vals if v is not None)
    never = len(vals) - len(got)
    if not got:
        return "never"
    s = f"{got[0] * scale:.2f} / {statistics.median(got) * scale:.2f} / {got[-1] * scale:.2f}{unit}"
    return s + (f" ({never} never)" if never else "")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--angle", type=float, default=0.3)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--draws", type=int, default=6)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--structure", choices=("converged", "fitted"), default="converged",
                    help="the model's beams in the re-simulation (hubbeam resim --structure)")
    a = ap.parse_args(argv)
    from hubbeam_ros.cli import main as cli
    from hubbeam_ros.runtime.resim import noise_draw, resim

    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        for args in (["sim", "--seed", str(a.seed), "--duration", str(a.duration), "--initial-angle", str(a.angle),
                      "--out", str(t / "rec"), "--quiet"],
                     ["sim", "--seed", str(a.seed + 1), "--duration", str(a.duration), "--initial-angle",
                      str(-0.8 * a.angle), "--out", str(t / "val"), "--quiet"],
                     ["diagnose", str(t / "rec"), "--validate", str(t / "val"), "--save-model", str(t / "model.yaml"),
                      "--quiet"]):
            if cli(args) != 0:
                print(f"resim_spread: hubbeam {' '.join(args)} failed", file=sys.stderr)
                return 1
        import yaml

        m = yaml.safe_load((t / "model.yaml").read_text())
        print(f"diagnosed: {m['effect']} {m['params']}", file=sys.stderr)
        doc = resim(t / "rec", model=t / "model.yaml", out=t / "re", noise_draws=a.draws, workers=a.workers,
                    structure=a.structure)
        with ProcessPoolExecutor(max_workers=a.workers) as ex:
            # the stand-in itself, its friction drawn by --seed, its drivers seeded 1..N
            rig_draws = list(ex.map(noise_draw, [({"plant_sim": {"seed": a.seed}}, a.duration, a.angle, [], 0.0, k)
                                                 for k in range(1, a.draws + 1)]))
    nd = doc["noise_draws"]
    rec = doc["recorded"]
    print(f"stand-in seed {a.seed} from {a.angle:+.2f} rad, {a.duration:.0f} s; diagnosed {m['effect']}, "
          f"re-simulated on the {a.structure} beams; "
          f"{a.draws} sensor-noise draws each (PSD readings; min / median / max)")
    print("| run | in 50 um from | hold RMS, last 5 s | hold max, last 5 s |")
    print("| --- | --- | --- | --- |")
    print(f"| recorded (stand-in, drivers' seed {a.seed}) | {rec['in_spec_at']:.2f} s | {rec['hold_rms_m'] * 1e6:.2f} um "
          f"| {rec['hold_max_m'] * 1e6:.2f} um |")
    print(f"| stand-in again, drivers seeded 1..{a.draws} | {_fmt([d['in_spec_at'] for d in rig_draws], 1, ' s')} "
          f"| {_fmt([d['hold_rms_m'] for d in rig_draws], 1e6, ' um')} | {_fmt([d['hold_max_m'] for d in rig_draws], 1e6, ' um')} |")
    r0 = doc["resimulated"]
    print(f"| resim on the model, drivers' seed 0 | {r0['in_spec_at']:.2f} s | {r0['hold_rms_m'] * 1e6:.2f} um "
          f"| {r0['hold_max_m'] * 1e6:.2f} um |")
    print(f"| resim on the model, seeded 1..{a.draws} | {_fmt(nd['in_spec_at']['values'], 1, ' s')} "
          f"| {_fmt(nd['hold_rms_m']['values'], 1e6, ' um')} | {_fmt(nd['hold_max_m']['values'], 1e6, ' um')} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
