"""``hubbeam resim BAG``: the run in a bag, re-simulated closed loop, with other parameters if asked.

``hubbeam replay`` feeds a bag's recorded inputs through one node, open loop: the plant does not
answer. Here the whole graph runs again on the embedded runtime against a *model* of the rig (the
nominal one, or the file ``hubbeam diagnose --save-model`` wrote, ``--model``), so that new gains
act on a plant that answers them:

- from the bag: the start (the hub angle of the first encoder reading, beams at rest; a simulated
  run's ``plant/truth`` where the bag has it: the encoder's count is 73 urad), the length,
  the target (``pointing/status``) and how the pointing began (the supervisor's first start request);
- the sensor noise: the strain gauges' and the PSD's RMS noise estimated from their readings
  (:func:`noise_lsb`: second differences), given to the drivers in a rig file of their own where
  it differs from the datasheet's by more than :data:`NOISE_AGREES`;
- the operator's ``point`` and ``stop`` calls, from the supervisor's stage requests
  (:func:`bag_calls`), made again at the same times (a bag whose pointing began with a ``point``
  call is re-simulated with ``autostart`` off); not from a bag: a ``reset_fault``.

Scored the same way for both runs, on what a bench bag has: the PSD's readings (in range) as the
spot, over the last ``hold_window`` of the run: time to spec, hold RMS and max; and the RMS of the
difference of the two spot traces where both are on the PSD. ``--plot`` draws both traces.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..blas import single_blas_thread
from ..errors import HubbeamError

__all__ = ["resim", "ResimError", "bag_start", "bag_noise", "bag_calls", "noise_lsb", "noise_draw"]


class ResimError(HubbeamError):
    """The bag cannot be re-simulated (what is missing, what to do)."""


def bag_start(bag: Any) -> dict[str, Any]:
    """What the re-simulation takes from a bag (``read_bag``): start angle, length, target, how it began."""
    enc = bag["encoder"]
    if len(enc) == 0:
        raise ResimError(f"{bag.path}: no encoder readings: the start angle is unknown")
    out = {"initial_angle": float(enc["position"][0]), "angle_from": "encoder",
           "duration": float(enc.t[-1] - enc.t[0] + bag_period(enc)),
           "target_x": 0.0, "start": "autostart", "t0_ns": int(enc.stamp_ns[0])}
    if "plant/truth" in bag and len(bag["plant/truth"]):  # a simulated run's bag: the exact start
        out["initial_angle"], out["angle_from"] = float(bag["plant/truth"]["hub_angle"][0]), "plant/truth"
    if "pointing/status" in bag and len(bag["pointing/status"]):
        tx = bag["pointing/status"]["target_x"]
        out["target_x"] = float(tx[np.isfinite(tx)][0]) if np.isfinite(tx).any() else 0.0
    if "pointing/stage_request" in bag and len(bag["pointing/stage_request"]):
        req = bag["pointing/stage_request"]
        first = [i for i, (a, s) in enumerate(zip(req["action"], req["stage"])) if a == "start" and s == "coarse"]
        if first:
            reason = str(req["reason"][first[0]])
            out["start"] = "autostart" if reason == "autostart" else f"{reason} at {req.t[first[0]]:.3f} s"
    return out


#: A sensor noise level estimated within this fraction of the datasheet's is taken as the datasheet's.
NOISE_AGREES = 0.05


def noise_lsb(x: np.ndarray, lsb: float) -> float | None:
    """A sensor's RMS noise in LSB from its readings: the second differences of a smooth signal are noise.

    A reading is ``quantise(signal + noise)``; at 1 kHz the beams' 1-7 Hz motion
    leaves ``(2 pi f dt)^2``, under 2e-3 of its amplitude, in a second
    difference, and white noise of variance ``s^2`` with a quantisation step
    ``q`` gives ``6 (s^2 + q^2 / 12)``. Returns ``s / q``, from the RMS of the
    second differences within 4 robust sigmas (the slips and steps that are
    not smooth fall outside); None when fewer than 1 000 readings are finite.
    """
    x = np.asarray(x, dtype=float)
    d2 = x[2:] - 2.0 * x[1:-1] + x[:-2]
    d2 = d2[np.isfinite(d2)]
    if d2.size < 1000:
        return None
    # quantised readings make the median absolute deviation a whole number of steps: it only sets the
    # cut for the outliers; the spread is the RMS of what stays inside it (the Gaussian inside +-4 sigma
    # keeps 99.94 % of its variance)
    rough = 1.4826 * float(np.median(np.abs(d2 - np.median(d2)))) + lsb
    inside = d2[np.abs(d2) <= 4.0 * rough]
    var = float(np.mean(inside**2)) / 6.0 - lsb**2 / 12.0
    return float(np.sqrt(max(var, 0.0)) / lsb)


def bag_noise(bag: Any, rig: Any) -> dict[str, float | None]:
    """The strain gauges' and the PSD's RMS noise (LSB) estimated from a bag's readings (:func:`noise_lsb`)."""
    st = bag["strain"]
    a = noise_lsb(st["strain_a"], rig.strain_lsb)
    b = noise_lsb(st["strain_b"], rig.strain_lsb)
    psd = bag["psd"]
    x = np.where(np.asarray(psd["in_range"], dtype=bool), np.asarray(psd["x"], dtype=float), np.nan)
    return {"strain_noise_lsb": None if a is None or b is None else 0.5 * (a + b),
            "psd_noise_lsb": noise_lsb(x, rig.psd_lsb)}


def bag_calls(bag: Any, t0_ns: int) -> list[tuple[float, str, float | None]]:
    """The operator's ``point``/``stop`` calls behind a bag's stage requests: ``(t_s, service, target_x)``.

    The supervisor answers ``point(x)`` and ``stop()`` with a stage request of that reason at the next
    sample (and resends a start the stage has not acted on): one call per run of equal requests, made
    half a sample before the first one, ``t_s`` on the re-simulation's clock (its first sample at 1 ms,
    as the bag's first encoder reading). Not recoverable from a bag: a ``reset_fault`` (no stage request).
    """
    if "pointing/stage_request" not in bag or not len(bag["pointing/stage_request"]):
        return []
    req = bag["pointing/stage_request"]
    out: list[tuple[float, str, float | None]] = []
    last = None
    for stamp, action, reason, tx in zip(req.stamp_ns, req["action"], req["reason"], req["target_x"]):
        reason = str(reason)
        key = None
        if action == "start" and reason.startswith("point("):
            key = ("point", float(tx))
        elif action == "stop" and reason == "stop()":
            key = ("stop", None)
        if key is None or (last is not None and last[1] == key and stamp - last[0] < 100_000_000):
            if key is not None:
                last = (int(stamp), key)
            continue
        last = (int(stamp), key)
        out.append(((int(stamp) - t0_ns) * 1e-9 + 1e-3 - 5e-4, key[0], key[1]))
    return out


def bag_period(topic: Any) -> float:
    t = np.asarray(topic.t)
    return float(np.median(np.diff(t))) if t.size > 1 else 1e-3


def _psd_score(bag: Any, rig: Any, target_x: float) -> dict[str, Any]:
    psd = bag["psd"]
    t = np.asarray(psd.t, dtype=float)
    x = np.where(np.asarray(psd["in_range"], dtype=bool), np.asarray(psd["x"], dtype=float), np.nan)
    err = np.abs(x - target_x)
    ok = np.isfinite(err) & (err <= rig.fine_bound)
    bad = np.flatnonzero(~ok)
    in_spec = None if (bad.size and bad[-1] == len(ok) - 1) else (float(t[bad[-1] + 1]) if bad.size else float(t[0]))
    tail = err[t >= t[-1] - rig.hold_window]
    tail = tail[np.isfinite(tail)]
    return {"t": t, "x": x, "in_spec_at": in_spec,
            "hold_rms_m": float(np.sqrt(np.mean(tail**2))) if tail.size else None,
            "hold_max_m": float(tail.max()) if tail.size else None,
            "captured_at": float(t[np.flatnonzero(np.isfinite(x))[0]]) if np.isfinite(x).any() else None}


def noise_draw(job: tuple) -> dict[str, Any]:
    """One run of the graph with the sensor drivers seeded ``seed`` (a process pool's job): its PSD scores.

    ``job``: ``(node overrides, duration, initial angle, operator calls (t, service, target_x), target_x,
    seed)``; the run itself has seed 0 unless the overrides give plant_sim another."""
    import tempfile

    from ..nodes import messages as M
    from ..rig import load_rig
    from .bag import read_bag
    from .sim import DRIVERS, run_sim

    ov, duration, angle, calls, target_x, seed = job
    ov = {k: dict(v) for k, v in ov.items()}
    for d in DRIVERS:
        ov.setdefault(d, {})["seed"] = int(seed)
    sim_calls = [(t, "supervisor", srv, M.point_request(x) if srv == "point" else M.trigger_request())
                 for t, srv, x in calls]
    with tempfile.TemporaryDirectory(prefix="hubbeam_resim_draw_") as tmp:
        run_sim(seed=0, duration=duration, initial_angle=angle, out=Path(tmp) / "bag", node_overrides=ov,
                calls=sim_calls)
        sc = _psd_score(read_bag(Path(tmp) / "bag", topics=["psd"]), load_rig(), target_x)
    return {"seed": int(seed), **{k: sc[k] for k in ("captured_at", "in_spec_at", "hold_rms_m", "hold_max_m")}}


def _spread(draws: list[dict[str, Any]], recorded: dict[str, Any]) -> dict[str, Any]:
    """Each score's range and median over the noise draws, and how many draws came out below the
    recorded run's (a run that never reached the bound counts as later than any that did)."""
    out: dict[str, Any] = {"n": len(draws), "seeds": [d["seed"] for d in draws]}
    for k in ("in_spec_at", "hold_rms_m", "hold_max_m"):
        vals = [d[k] for d in draws]
        got = sorted(v for v in vals if v is not None)
        r = recorded.get(k)
        out[k] = {"values": vals, "never": sum(v is None for v in vals),
                  "min": got[0] if got else None, "median": float(np.median(got)) if got else None,
                  "max": got[-1] if got else None,
                  "below_recorded": None if r is None else sum(1 for v in got if v < r)}
    return out


@single_blas_thread
def resim(bag_path: str | Path, *, model: str | Path | None = None, sets: Mapping[str, Mapping[str, Any]] | None = None,
          out: str | Path | None = None, overwrite: bool = False, plot: str | Path | None = None,
          progress: Any = None, noise_draws: int = 0, workers: int = 1, structure: str = "converged") -> dict[str, Any]:
    """Re-simulate the run in ``bag_path``; returns the recorded and re-simulated figures side by side.

    ``noise_draws``: as many more re-simulations, the sensor drivers seeded 1, 2, ... (the bag's own
    noise is one draw no model can repeat): ``noise_draws`` in the result gives each score's range
    over them and where the recorded run falls in it (``workers`` processes run them).

    ``structure``: the beams the model is simulated on (:data:`hubbeam_ros.gap.model_file.STRUCTURES`):
    ``converged`` (default; the datasheet's rig converged, 8 modes, exact line of sight: what the
    diagnosis takes for the rig up to its floor) or ``fitted`` (the two modes and first-order line of
    sight the effect was fitted on, the controllers' design model)."""
    from ..gap.model_file import STRUCTURES

    if structure not in STRUCTURES:
        raise ResimError(f"--structure {structure!r}: one of {', '.join(STRUCTURES)}")
    from ..rig import load_rig
    from .bag import read_bag
    from .sim import run_sim

    if out is None:
        raise ResimError("resim needs an output bag (--out): the re-simulated run is scored like the recorded one")
    rec = read_bag(bag_path, topics=["encoder", "psd", "strain"])  # what every pointing bag has (a clear error if not)
    optional = [t for t in ("pointing/status", "pointing/stage_request", "plant/truth") if rec.resolve(t) in rec.available]
    if optional:
        rec.topics.update(read_bag(bag_path, topics=optional).topics)
    st = bag_start(rec)
    calls = bag_calls(rec, st["t0_ns"])
    if st["start"] != "autostart" and not any(c[1] == "point" for c in calls):
        raise ResimError(f"{bag_path}: the pointing began with '{st['start']}', which is neither autostart nor "
                         "an operator's point call; it cannot be re-simulated")
    if model is not None and not Path(model).is_file():
        raise ResimError(f"--model {model}: no such file (write one with hubbeam diagnose BAG --save-model FILE)")
    ov: dict[str, dict[str, Any]] = {"plant_sim": {"model_file": str(Path(model).resolve()) if model else "",
                                                   "model_structure": structure}}
    if not model:
        ov["plant_sim"]["plant"] = ("hubbeam_ros.gap.model_file:nominal_plant" if structure == "fitted"
                                    else "hubbeam_ros.gap.model_file:nominal_converged_plant")
    rig = load_rig()
    # the sensor noise the bag shows, not the datasheet's: the drivers read a rig file with it
    noise = bag_noise(rec, rig)
    import tempfile

    import yaml

    from ..rig.params import load_rig_dict, with_overrides

    # a level within NOISE_AGREES of the datasheet's is the datasheet's (the estimate's own scatter over
    # 30 s bags is about 1 %): a bag of the datasheet rig is then re-simulated with its own noise exactly
    ds = {"strain_noise_lsb": rig.strain_noise_lsb, "psd_noise_lsb": rig.psd_noise_lsb}
    found = {f"sensors.{k}": round(v, 4) for k, v in noise.items()
             if v is not None and abs(v - ds[k]) > NOISE_AGREES * ds[k]}
    rig_file = None
    if found:
        fd, rig_file = tempfile.mkstemp(prefix="hubbeam_resim_rig_", suffix=".yaml")
        with open(fd, "w") as f:
            yaml.safe_dump(with_overrides(load_rig_dict(), found), f, sort_keys=False)
        for d in ("strain_driver", "psd_driver"):
            ov.setdefault(d, {})["rig_file"] = rig_file
    from ..nodes import messages as M

    if st["start"] != "autostart":  # begun by an operator: the same calls at the same times
        ov.setdefault("supervisor", {})["autostart"] = False
    sim_calls = [(t, "supervisor", srv, M.point_request(x) if srv == "point" else M.trigger_request())
                 for t, srv, x in calls]
    for node, vals in (sets or {}).items():
        ov.setdefault(node, {}).update(vals)
    res = run_sim(seed=0, duration=st["duration"], initial_angle=st["initial_angle"], out=out, overwrite=overwrite,
                  node_overrides=ov, progress=progress, calls=sim_calls)
    draws: list[dict[str, Any]] = []
    if noise_draws > 0:
        jobs = [(ov, st["duration"], st["initial_angle"], calls, st["target_x"], k) for k in range(1, noise_draws + 1)]
        if workers > 1:
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(max_workers=workers) as ex:
                for d in ex.map(noise_draw, jobs):
                    draws.append(d)
                    _draw_progress(progress, d, noise_draws)
        else:
            for j in jobs:
                draws.append(noise_draw(j))
                _draw_progress(progress, draws[-1], noise_draws)
    if rig_file:
        Path(rig_file).unlink(missing_ok=True)
    new = read_bag(out, topics=["psd"])
    a, b = _psd_score(rec, rig, st["target_x"]), _psd_score(new, rig, st["target_x"])
    # the two traces on a common time base (the recorded stamps relative to the run's start)
    ta = a["t"] - a["t"][0]
    tb = b["t"] - b["t"][0]
    xb = np.interp(ta, tb, np.nan_to_num(b["x"], nan=np.inf), left=np.nan, right=np.nan)
    both = np.isfinite(a["x"]) & np.isfinite(xb)
    diff = float(np.sqrt(np.mean((a["x"][both] - xb[both]) ** 2))) if both.any() else None
    keys = ("captured_at", "in_spec_at", "hold_rms_m", "hold_max_m")
    doc = {"bag": str(bag_path), "model": str(model) if model else "nominal", "structure": structure, "start": st,
           "recorded": {k: a[k] for k in keys}, "resimulated": {k: b[k] for k in keys},
           "resimulated_true_spot": {k: res.summary.get(k) for k in keys + ("final_phase",)},
           "trace_rms_difference_m": diff, "trace_compared_samples": int(both.sum()), "out": str(out),
           "sets": {k: dict(v) for k, v in (sets or {}).items()},
           "operator_calls": [{"t": round(t, 4), "service": srv, "target_x": x} for t, srv, x in calls],
           "sensor_noise_lsb": {"from_bag": noise,
                                "datasheet": ds, "used": {k: (found.get(f"sensors.{k}", ds[k])) for k in ds}}}
    if draws:
        doc["noise_draws"] = _spread(draws, doc["recorded"])
    if plot:
        _plot(plot, ta, a["x"], tb, b["x"], rig, doc)
    return doc


def _draw_progress(progress: Any, d: dict[str, Any], n: int) -> None:
    if progress is None:
        return
    import sys

    t = d["in_spec_at"]
    print(f"hubbeam resim: noise draw {d['seed']}/{n}: in 50 um from "
          f"{'never' if t is None else f'{t:.3f} s'}", file=sys.stderr)


def _plot(path: str | Path, ta, xa, tb, xb, rig, doc) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.5))
    ax.semilogy(ta, np.abs(xa), lw=0.8, label="recorded (PSD)")
    ax.semilogy(tb, np.abs(xb), lw=0.8, label=f"re-simulated, {doc['model']} model (PSD)")
    ax.axhline(rig.fine_bound, color="k", ls="--", lw=0.7, label="50 um")
    ax.set_xlabel("time since the first sample, s")
    ax.set_ylabel("|spot| on the PSD, m")
    d = doc["trace_rms_difference_m"]
    ax.set_title(f"hubbeam resim {Path(doc['bag']).name}: trace RMS difference "
                 f"{'n/a' if d is None else f'{d * 1e6:.1f} um'}")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)

