"""``hubbeam gap-benchmark``: the diagnosis against the plant stand-in, one hidden effect per case.

Each case draws one label of the vocabulary -- an effect of the library, or
``none`` (the datasheet rig), or ``unexplained`` (an effect outside the
library: the beams' bending stiffness) -- with a magnitude from a realistic
range (:data:`RANGES`), builds
the stand-in with it (5 modes per beam, exact line of sight; the hysteretic
LuGre law for ``hub_stiction``, the datasheet's sliding law otherwise; the
stand-in's own effect code), runs it on three excitations -- a fit bag of
pulses and two validation bags of another shape (steps; a closed-loop slew
through :func:`hubbeam_ros.control.closed_loop.run_closed_loop` when that
exists, else slow sweeps that keep the spot on the PSD) -- passes the
outputs through the sensor chain, writes real rosbag2 bags through
:mod:`hubbeam_ros.runtime.bag`, reads them back and diagnoses them without the
label. It reports the confusion matrix, the accuracy, the median shrink on
the validation bags of the cases whose effect is in the library, and the
time per case.
"""

from __future__ import annotations

import math
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..rig.params import load_rig, load_rig_dict, with_overrides
from ..rig.plant import simulate
from ..rig.sensors import Dac
from ..rig.standin import draw_friction, standin_from_settings
from ..plugins import load_factory
from .candidates import VOCABULARY
from .diagnosis import diagnose
from .recording import Recording, recording_from_bag, recording_from_outputs, write_bag

__all__ = ["CLASSES", "PAIR_CLASSES", "RANGES", "draw_case", "excitation", "run_benchmark", "format_report"]

#: Benchmark labels: every vocabulary entry. An 'unexplained' case hides an effect that is not
#: in the library (the beams' bending stiffness), so no candidate should close its gap.
CLASSES = tuple(VOCABULARY)

#: Magnitude ranges of the hidden effects (relative factors are drawn on either side of 1).
RANGES = {
    "hub_stiction": "LuGre, break-away ratio U[1.1, 1.6], presliding log-U[3, 30] urad (datasheet ranges)",
    "coulomb_friction": "coulomb x U[0.6, 0.8] or x U[1.25, 1.6]",
    "viscous_friction": "viscous U[0.025, 0.06] N m s/rad (datasheet 0.010)",
    "tip_mass": "point mass x U[0.7, 0.85] or x U[1.2, 1.5]",
    "modal_damping": "both damping ratios x U[0.4, 0.6] or x U[1.8, 3.0]",
    "motor_gain": "gain U[0.8, 0.92] or U[1.08, 1.2]",
    "actuator_deadzone": "dead band U[0.15, 0.5] V",
    "input_delay": "delay U[2, 10] ms",
    "strain_gain": "gauge factor U[0.9, 0.96] or U[1.04, 1.1]",
    "psd_tilt": "tilt U[8, 20] deg",
    "none": "the datasheet rig (5 modes, exact line of sight)",
    "unexplained": "an effect outside the library: Young's modulus x U[0.75, 0.85] or x U[1.2, 1.35]",
}


def _two_sided(rng, lo_band, hi_band) -> float:
    return float(rng.uniform(*lo_band) if rng.random() < 0.5 else rng.uniform(*hi_band))


#: Cases from generators that share no model code with the candidates: label -> (plant plug-in
#: ``MODULE:FACTORY``, the right verdict). The one-mode Rayleigh-Ritz plant of ``examples/`` is
#: another beam model, whose gap no vocabulary effect should claim.
INDEPENDENT = {
    "ritz_plant": ("examples.rayleigh_ritz_plant:make_plant", "unexplained"),
}

#: The first seed of the held-out cases (``--held-out``): fixed on 2026-12-18, before any of its
#: cases was run, and never to be used while the method is developed (or changed: a new set of
#: held-out seeds needs a new constant, and the old results stay comparable).
HELD_OUT_SEED = 880_000
#: The first seed of a second held-out set (``--seed 990000``): fixed on 2026-12-21, before any of its cases
#: was run, because the first set's misses had been looked at while the method was developed (the rule
#: that an explanation pinned on its search bound is stretched, not found, was prompted by one of them,
#: 880045); the same rules as the first set's apply to it.
HELD_OUT_SEED_2 = 990_000


def all_labels() -> tuple[str, ...]:
    """The default cycle: every vocabulary entry, the two-effect labels, the independent generators."""
    return CLASSES + PAIR_CLASSES + tuple(INDEPENDENT)


def expected_verdict(label: str) -> str:
    """The right verdict for a benchmark label (an independent generator's is its own)."""
    return INDEPENDENT[label][1] if label in INDEPENDENT else label


#: Two-effect labels (``a+b``, alphabetical, as the verdict names them): counted right only when both are.
PAIR_CLASSES = (
    "actuator_deadzone+motor_gain",
    "hub_stiction+strain_gain",
    "input_delay+tip_mass",
    "modal_damping+motor_gain",
)


def draw_case(label: str, seed: int) -> tuple[dict, dict, dict]:
    """(rig overrides, stand-in settings, truth) for one case; ``a+b`` draws both effects (independently)."""
    if "+" in label:
        over: dict = {}
        settings: dict = {"friction": {"law": "nominal"}, "effects": {}}
        truth: dict = {}
        for k, part in enumerate(sorted(label.split("+"))):
            o, st, tr = _draw_one(part, seed * 7 + 101 * (k + 1))
            over.update(o)
            if part in ("hub_stiction", "coulomb_friction", "viscous_friction"):  # the hub's friction settings
                settings["friction"] = dict(st["friction"])
            settings["effects"].update(st["effects"])
            truth[part] = tr
        return over, settings, truth
    return _draw_one(label, seed)


def _draw_one(label: str, seed: int) -> tuple[dict, dict, dict]:
    rig = load_rig()
    rng = np.random.default_rng([int(seed), 0xB3])
    over: dict = {}
    settings: dict = {"friction": {"law": "nominal"}, "effects": {}}
    truth: dict = {}
    if label == "hub_stiction":
        fr = draw_friction(rig, seed)
        settings["friction"] = dict(fr)  # the stand-in's own hysteretic law (LuGre)
        truth = dict(fr)
    elif label == "coulomb_friction":
        v = rig.coulomb * _two_sided(rng, (0.6, 0.8), (1.25, 1.6))
        settings["friction"]["coulomb"] = v
        truth = {"coulomb": v}
    elif label == "viscous_friction":
        v = float(rng.uniform(0.025, 0.06))
        settings["friction"]["viscous"] = v
        truth = {"viscous": v}
    elif label == "tip_mass":
        v = rig.m_d * _two_sided(rng, (0.7, 0.85), (1.2, 1.5))
        over["beam.point_mass"] = v
        truth = {"point_mass": v}
    elif label == "modal_damping":
        lo = rng.random() < 0.5
        f1, f2 = (rng.uniform(0.4, 0.6, 2) if lo else rng.uniform(1.8, 3.0, 2))
        z = [rig.zeta[0] * f1, rig.zeta[1] * f2]
        over["beam.damping_ratio"] = [float(z[0]), float(z[1])]
        truth = {"zeta_1": float(z[0]), "zeta_2": float(z[1])}
    elif label == "motor_gain":
        v = _two_sided(rng, (0.8, 0.92), (1.08, 1.2))
        settings["effects"]["motor_gain"] = v
        truth = {"gain": v}
    elif label == "actuator_deadzone":
        v = float(rng.uniform(0.15, 0.5))
        settings["effects"]["deadzone"] = v
        truth = {"deadzone": v}
    elif label == "input_delay":
        v = float(rng.uniform(0.002, 0.010))
        settings["effects"]["input_delay"] = v
        truth = {"delay": v}
    elif label == "strain_gain":
        v = _two_sided(rng, (0.9, 0.96), (1.04, 1.1))
        settings["effects"]["strain_gain"] = v
        truth = {"strain_gain": v}
    elif label == "psd_tilt":
        v = math.radians(float(rng.uniform(8.0, 20.0)))
        settings["effects"]["psd_tilt"] = v
        truth = {"tilt": v}
    elif label == "unexplained":
        v = rig.E * _two_sided(rng, (0.75, 0.85), (1.2, 1.35))
        over["beam.youngs_modulus"] = v
        truth = {"youngs_modulus": v}
    elif label != "none":
        raise ValueError(f"unknown benchmark label {label!r}")
    return over, settings, truth


def excitation(kind: str, seed: int, duration: float = 30.0, dt: float = 1e-3) -> tuple[np.ndarray, float]:
    """(command, initial hub angle) of an open-loop excitation; DAC-quantised.

    ``pulses``: first 10 s of ``sweeps`` (the spot on the PSD), then
    alternating pulses of 1-4 V for 80-300 ms with 2.5-4 s of rest (beams
    ring with the hub stopped), and micro-pulses of a few ms.
    ``sweeps``: slow raised-cosine commands of a few mV (near the friction's
    low-speed slope), signed to keep a nominal hub near the PSD centre, so that
    the spot travels millimetres across the PSD without ringing the beams.
    ``steps``: held steps of 0.4-2.5 V for 0.3-1 s, then 2-3 s of rest.
    ``doublets``: micro-doublets (+V then -V, a few to 40 ms) near the PSD
    centre, so that the spot stays in range for long.
    """
    rng = np.random.default_rng([int(seed), {"pulses": 1, "steps": 2, "doublets": 3, "sweeps": 4}[kind]])
    n = int(round(duration / dt))
    v = np.zeros(n)
    k = int(0.5 / dt)
    sign = 1.0
    theta0 = 0.0
    if kind in ("sweeps", "pulses"):
        theta0 = float(rng.uniform(-2e-4, 2e-4))
        th = theta0
        stop = n - int(0.5 / dt) if kind == "sweeps" else int(10.0 / dt)
        slope = 0.2 / 1.17  # hub rate per volt of a nominal hub at low speed, rad/s/V
        while k < stop - int(2.0 / dt):
            d = int(rng.uniform(0.5, 1.5) / dt)
            a = rng.uniform(3e-3, 10e-3)
            sgn = -np.sign(th) if abs(th) > 2e-4 else (1.0 if rng.random() < 0.5 else -1.0)
            shape = 0.5 * (1 - np.cos(2 * np.pi * np.arange(d) / d))
            v[k : k + d] = sgn * a * shape
            th += sgn * a * 0.5 * d * dt * slope
            k += d + int(rng.uniform(0.5, 1.5) / dt)
        k = max(k, stop)
    if kind == "pulses":
        while k < n - int(1.0 / dt):
            if rng.random() < 0.3:
                a, d = rng.uniform(2.0, 4.0), int(rng.uniform(3, 8))
            else:
                a, d = rng.uniform(1.0, 4.0), int(rng.uniform(0.08, 0.3) / dt)
            v[k : k + d] = sign * a
            sign = -sign
            k += d + int(rng.uniform(2.5, 4.0) / dt)
    elif kind == "steps":
        while k < n - int(1.0 / dt):
            a, d = rng.uniform(0.4, 2.5), int(rng.uniform(0.3, 1.0) / dt)
            v[k : k + d] = sign * a
            sign = -sign
            k += d + int(rng.uniform(2.0, 3.0) / dt)
    elif kind == "doublets":
        theta0 = float(rng.uniform(-3e-4, 3e-4))
        while k < n - int(1.0 / dt):
            a, d = rng.uniform(0.6, 3.0), int(rng.uniform(3, 40))
            v[k : k + d] = sign * a
            v[k + d : k + 2 * d] = -sign * a
            if rng.random() < 0.5:
                sign = -sign
            k += 2 * d + int(rng.uniform(1.5, 3.0) / dt)
    elif kind != "sweeps":
        raise ValueError(f"unknown excitation {kind!r}")
    rig = load_rig()
    return np.asarray(Dac.from_rig(rig)(v)), theta0


def _closed_loop(plant, rig, seed: int, duration: float):
    """A closed-loop slew through the control layer's :func:`run_closed_loop` (its errors propagate: a
    closed-loop bag that cannot be made is a failed case, never a silent switch to open-loop sweeps)."""
    from ..control.closed_loop import run_closed_loop

    res = run_closed_loop(plant, rig, seed=seed, duration=duration, initial_angle=0.05)
    volt = np.asarray(res.voltage, dtype=float)
    outs = {k: np.asarray(getattr(res, k), dtype=float) for k in ("hub_angle", "strain_a", "strain_b", "spot_x")}
    return volt, outs


def closed_loop_recording(plant, seed: int, duration: float, source: str) -> Recording:
    """A pointing run as the lab records one: the loop's controllers and sensors built from the *nominal*
    rig (what the lab has), and the bag holding the readings the loop used, so that the command is
    correlated with the recorded sensor noise, as on the bench (never re-sensed after the run)."""
    from ..control.closed_loop import run_closed_loop

    rig = load_rig()
    res = run_closed_loop(plant, rig, seed=seed, duration=duration, initial_angle=0.05)
    return Recording(
        t=np.arange(len(res.voltage)) * rig.dt,
        voltage=np.asarray(res.voltage, dtype=float),
        encoder=np.asarray(res.encoder, dtype=float),
        strain_a=np.asarray(res.strain_a_meas, dtype=float),
        strain_b=np.asarray(res.strain_b_meas, dtype=float),
        psd_x=np.asarray(res.psd_x, dtype=float),
        psd_valid=np.asarray(res.psd_valid, dtype=bool),
        source=source,
    )


def make_case_bags(label: str, seed: int, out: Path, duration: float = 30.0, storage: str = "mcap") -> dict:
    """Simulate one case on its three excitations and write its bags under ``out``."""
    if label in INDEPENDENT:
        spec = INDEPENDENT[label][0]
        factory = load_factory(spec, "benchmark generator")
        over, settings, truth = {}, {}, {"generator": spec}
        rig_d = load_rig_dict()
        rig_true = load_rig(rig_d)

        def new_plant():
            return factory(load_rig_dict(), int(seed))
    else:
        over, settings, truth = draw_case(label, seed)
        rig_d = with_overrides(load_rig_dict(), over) if over else load_rig_dict()
        rig_true = load_rig(rig_d)

        def new_plant():
            return standin_from_settings(rig_true, settings)
    sensor_rig = load_rig()
    bags = {}
    for role, kind in (("fit", "pulses"), ("val1", "steps"), ("val2", "closed_loop")):
        rng = np.random.default_rng([int(seed), {'fit': 11, 'val1': 12, 'val2': 13}[role]])
        src = f"{label}-{seed}-{role}"
        if kind == "closed_loop":
            rec = closed_loop_recording(new_plant(), int(seed) * 7 + 13, duration, src)
        else:
            volt, th0 = excitation(kind, seed, duration)
            outs = simulate(new_plant(), volt, rig_true.dt, hub_angle=th0)
            rec = recording_from_outputs(sensor_rig, outs, volt, rng, source=src)
        path = out / f"case{seed:03d}_{label}_{role}"
        write_bag(rec, path, storage=storage if role != "val1" else "sqlite3")
        bags[role] = {"path": str(path), "excitation": kind}
    return {"label": label, "seed": seed, "truth": truth, "rig_overrides": over, "settings": settings, "bags": bags}


def run_benchmark(
    cases: int = 51,
    seed: int = 0,
    out: str | Path | None = None,
    duration: float = 30.0,
    progress: Callable[[str], None] | None = None,
    labels: tuple[str, ...] | None = None,
) -> dict:
    """Generate ``cases`` cases (labels cycling through :data:`CLASSES`, or ``labels``), diagnose each, summarise."""
    cycle = tuple(labels) if labels else all_labels()
    known = all_labels()
    unknown = set(cycle) - set(known)
    if unknown:
        raise ValueError(f"unknown benchmark label(s) {', '.join(sorted(unknown))}; labels: {', '.join(known)}")
    tmp = None
    if out is None:
        tmp = tempfile.mkdtemp(prefix="hubbeam-gap-bench-")
        out_dir = Path(tmp)
    else:
        out_dir = Path(out)
        out_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    try:
        for i in range(cases):
            label = cycle[i % len(cycle)]
            cs = seed + i
            t0 = time.perf_counter()
            case = make_case_bags(label, cs, out_dir, duration)
            t_gen = time.perf_counter() - t0
            t1 = time.perf_counter()
            c1 = time.process_time()
            fit = recording_from_bag(case["bags"]["fit"]["path"])
            vals = [recording_from_bag(case["bags"][r]["path"]) for r in ("val1", "val2")]
            d = diagnose(fit, vals)
            t_diag = time.perf_counter() - t1
            c_diag = time.process_time() - c1
            v = d.doc["verdict"]
            row = {
                "case": i,
                "seed": cs,
                "label": label,
                "truth": case["truth"],
                "verdict": v["effect"],
                "expected": expected_verdict(label),
                "correct": v["effect"] == expected_verdict(label),
                "gap_before": v["gap_before"],
                "gap_after": v["gap_after"],
                "floor": v["floor"],
                "shrink": v["shrink"],
                "params": v["params"],
                "effects": v.get("effects"),
                "param_sigma": v.get("param_sigma"),
                "param_interval_95": v.get("param_interval_95"),
                "form": v.get("form"),
                "best_form": d.doc["ranking"][0].get("form"),
                "best_pair": (d.doc.get("pairs") or [None])[0],
                "consistency_z": {k: c.get("max_z") for k, c in (d.doc.get("consistency") or {}).items()},
                "runner_up": d.doc["ranking"][1]["effect"] if len(d.doc["ranking"]) > 1 else None,
                "best": d.doc["ranking"][0]["effect"],
                "best_gap": d.doc["ranking"][0]["gap_after"],
                "t_generate_s": round(t_gen, 2),
                "t_diagnose_s": round(t_diag, 2),
                "cpu_diagnose_s": round(c_diag, 2),
                "excitations": {k: b["excitation"] for k, b in case["bags"].items()},
            }
            rows.append(row)
            if progress:
                progress(
                    f"case {i + 1}/{cases} {label:<18} -> {v['effect']:<18} {'ok ' if row['correct'] else 'BAD'} "
                    f"gap {v['gap_before']:.2f} -> {v['gap_after']:.2f} (floor {v['floor']:.2f}, shrink {v['shrink']:.0%}) "
                    f"diagnosis {t_diag:.1f} s wall / {c_diag:.1f} s CPU, bags {t_gen:.1f} s"
                )
            if out is None:
                for b in case["bags"].values():
                    shutil.rmtree(b["path"], ignore_errors=True)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return summarise(rows)


def _truth_values(truth: dict) -> dict:
    """The truth's parameter values by name (a pair's truth is one dict per effect)."""
    out = {}
    for k, v in truth.items():
        if isinstance(v, dict):
            out.update(_truth_values(v))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[k] = float(v)
    return out


def coverage(rows: list[dict], z: float = 1.96) -> dict:
    """Per parameter, over the right verdicts: how often the verdict's 95 % interval (its
    ``param_interval_95``; for rows without one, ``value +- z sigma``) holds the truth, with the number of
    intervals; a parameter without an interval or a sigma is counted apart."""
    out: dict[str, dict] = {}
    for r in rows:
        if not r["correct"]:
            continue
        truth = _truth_values(r.get("truth") or {})
        intervals = r.get("param_interval_95")
        for name, val in (r.get("params") or {}).items():
            if name not in truth:
                continue
            c = out.setdefault(name, {"intervals": 0, "covered": 0, "no_sigma": 0})
            if intervals is not None:
                iv = intervals.get(name)
                if iv is None:
                    c["no_sigma"] += 1
                    continue
                c["intervals"] += 1
                c["covered"] += int(iv[0] <= truth[name] <= iv[1])
                continue
            sg = (r.get("param_sigma") or {}).get(name)
            if sg is None or not math.isfinite(sg):
                c["no_sigma"] += 1
                continue
            c["intervals"] += 1
            c["covered"] += int(abs(val - truth[name]) <= z * sg)
    for c in out.values():
        c["rate"] = round(c["covered"] / c["intervals"], 3) if c["intervals"] else None
    return out


def summarise(rows: list[dict]) -> dict:
    extra = sorted({r["label"] for r in rows if "+" in r["label"] or r["label"] in INDEPENDENT})
    labels = list(CLASSES) + extra
    verdicts = list(VOCABULARY) + sorted({r["verdict"] for r in rows if "+" in r["verdict"]} | set(extra))
    conf = {a: {b: 0 for b in verdicts} for a in labels}
    for r in rows:
        conf[r["label"]][r["verdict"]] += 1
    # the shrink is scored on the cases whose effect is in the library: 'none' has nothing to
    # shrink, and for 'unexplained' the right answer is to add nothing (shrink 0 by design)
    scored = [r for r in rows if expected_verdict(r["label"]) not in ("none", "unexplained")]
    eff = [r["shrink"] for r in scored if r["correct"]]
    eff_all = [r["shrink"] for r in scored]
    times = [r["t_diagnose_s"] for r in rows]
    cpu = [r["cpu_diagnose_s"] for r in rows]
    return {
        "cases": len(rows),
        "accuracy": round(sum(r["correct"] for r in rows) / max(len(rows), 1), 4),
        "median_shrink_effect_cases": round(float(np.median(eff_all)), 4) if eff_all else None,
        "median_shrink_correct_effect_cases": round(float(np.median(eff)), 4) if eff else None,
        "time_per_case_s": {
            "median": round(float(np.median(times)), 2),
            "max": round(float(np.max(times)), 2),
            "cpu_median": round(float(np.median(cpu)), 2),
            "cpu_max": round(float(np.max(cpu)), 2),
        } if times else None,
        "coverage_95": coverage(rows),
        "confusion": conf,
        "ranges": RANGES,
        "rows": rows,
    }


def format_report(summary: dict) -> str:
    labels = [a for a in summary["confusion"] if any(summary["confusion"][a].values())] or list(summary["confusion"])
    every = list(next(iter(summary["confusion"].values())))
    cols = [c for c in every if any(summary["confusion"][a][c] for a in labels) or c in labels]

    def abbrev(c: str) -> str:
        one = lambda e: e.replace("_friction", "_fr").replace("actuator_", "").replace("modal_", "m_")  # noqa: E731
        return "+".join(one(e)[:4] for e in c.split("+")) if "+" in c else one(c)[:9]

    short = {c: abbrev(c) for c in cols}
    w = max(19, *(len(a) + 1 for a in labels))
    lines = ["confusion matrix (rows: hidden effect, columns: verdict)"]
    lines.append(" " * w + " ".join(f"{short[c]:>9}" for c in cols))
    for a in labels:
        lines.append(f"{a:<{w}}" + " ".join(f"{summary['confusion'][a][c] or '.':>9}" for c in cols))
    lines.append(
        f"accuracy {summary['accuracy']:.1%} over {summary['cases']} cases; median shrink on validation bags "
        f"(cases with a library effect) {summary['median_shrink_effect_cases']:.1%}; "
        f"time per case (diagnosis of 3 bags, read from disk) median {summary['time_per_case_s']['median']:.1f} s wall / "
        f"{summary['time_per_case_s']['cpu_median']:.1f} s CPU, max {summary['time_per_case_s']['max']:.1f} s wall / "
        f"{summary['time_per_case_s']['cpu_max']:.1f} s CPU"
    )
    if summary.get("seeds"):
        lines.append(f"seeds: {summary['seeds']}")
    cov = summary.get("coverage_95") or {}
    if cov:
        lines.append("95 % intervals holding the truth (right verdicts): " + "; ".join(
            f"{k} {c['covered']}/{c['intervals']}" + (f" (+{c['no_sigma']} without sigma)" if c["no_sigma"] else "")
            for k, c in sorted(cov.items())))
    return "\n".join(lines)
