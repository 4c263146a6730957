"""``hubbeam tune``: the graph's gains and thresholds searched against scenarios, in parallel.

Each evaluation is one closed-loop run of the whole graph on the embedded runtime
(:func:`~hubbeam_ros.runtime.sim.run_sim`, no bag), so a parameter file this
writes gives the same figures in ``hubbeam sim --params FILE`` (same graph, same
seeds) and loads in ``ros2 run ... --ros-args --params-file FILE``.

- **Scenarios** (a YAML file, ``examples/tune_scenarios.yaml``; or built from a
  bag and a diagnosed model with :func:`scenarios_from_bag`): start angle, seed
  (the stand-in's friction draw and the sensor noise), the plant (a factory or a
  ``hubbeam diagnose --save-model`` file), split into ``train`` (the search sees
  them) and ``held_out`` (scored only for the chosen and the starting
  parameters, reported apart: an overfit shows there).
- **Cost** of a run: time to spec (s; a run that never gets there counts
  ``2 x duration + 50``, dearer than any that does) plus the hold RMS in um (1 um weighs as 1 s; at most
  50 um, one fine bound, counted); a run whose
  largest command exceeds ``command_limit`` or that ends in ``fault`` is
  infeasible and costs ``4 x duration + 100``. A parameter set's cost is the mean
  over the scenarios.
- **Search**: a Latin hypercube over the knobs' box (log scale where a knob
  says so), then a second hypercube in a box a quarter of the width around the
  best so far. The starting parameters (``config/``) are always evaluated: the
  result is never worse on the training scenarios than where it began.
- **Parallel**: the (parameter set, scenario) runs go to a
  :class:`concurrent.futures.ProcessPoolExecutor` (``workers``) or to a Dask
  distributed cluster (``cluster``: an address, or ``local`` for a
  ``LocalCluster`` of ``workers`` processes). Dask rather than Ray: a pure
  Python wheel that installs beside the bench's numpy 1.26 and Python 3.12, no
  object store or extra daemons, and its ``LocalCluster`` is the same API as a
  lab cluster. No scheduler of our own: either engine's futures and
  ``as_completed``.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
import yaml

from ..errors import HubbeamError

__all__ = ["Knob", "Scenario", "TuneSetup", "TuneError", "DEFAULT_KNOBS", "load_setup", "scenarios_from_bag",
           "evaluate", "run_cost", "tune"]


class TuneError(HubbeamError):
    """A scenario file, knob or engine the tuner cannot use (what was wrong, what to do)."""


@dataclass(frozen=True)
class Knob:
    """One searched parameter: ``node.param`` in ``[low, high]`` (log scale if ``log``)."""

    key: str
    low: float
    high: float
    log: bool = False
    integer: bool = False

    @property
    def node(self) -> str:
        return self.key.split(".", 1)[0]

    @property
    def param(self) -> str:
        return self.key.split(".", 1)[1]

    def value(self, u: float) -> float | int:
        """The knob's value at ``u`` in [0, 1] of its box."""
        u = min(1.0, max(0.0, float(u)))
        if self.log:
            v = math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        else:
            v = self.low + u * (self.high - self.low)
        return int(round(v)) if self.integer else float(v)

    def unit(self, v: float) -> float:
        """Where value ``v`` sits in [0, 1] of the box (outside it: clipped)."""
        if self.log:
            u = (math.log(v) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        else:
            u = (v - self.low) / (self.high - self.low)
        return min(1.0, max(0.0, u))


#: The default search: the coarse stage's reference and LQR weight, the supervisor's hand-over
#: threshold, the hold LQG's weights, integral action and input-noise model.
DEFAULT_KNOBS: tuple[Knob, ...] = (
    Knob("coarse_controller.slew_time", 2.0, 5.0),
    Knob("coarse_controller.lqr_spot_tol", 0.003, 0.03, log=True),
    Knob("supervisor.handoff_samples", 100, 300, integer=True),
    Knob("fine_controller.hold_spot_tol", 3e-6, 3e-5, log=True),
    Knob("fine_controller.hold_volt_tol", 0.005, 0.08, log=True),
    Knob("fine_controller.hold_integral_hz", 0.05, 0.5, log=True),
    Knob("fine_controller.hold_input_noise", 3e-4, 3e-3, log=True),
)


@dataclass(frozen=True)
class Scenario:
    """One closed-loop run: seed, start angle, length, and plant_sim settings (plant, model_file)."""

    name: str
    seed: int
    initial_angle: float
    duration: float
    plant_sim: Mapping[str, Any] = field(default_factory=dict)


@dataclass
class TuneSetup:
    train: list[Scenario]
    held_out: list[Scenario]
    knobs: tuple[Knob, ...] = DEFAULT_KNOBS
    budget: tuple[int, int] = (12, 6)
    command_limit: float = 8.0


def _known(d: Mapping, known: Sequence[str], what: str) -> None:
    unknown = sorted(set(d) - set(known))
    if unknown:
        raise TuneError(f"{what} unknown key(s) {', '.join(map(str, unknown))} (known: {', '.join(known)})")


def _scenario(d: Any, i: int, kind: str, duration: float, where: str) -> Scenario:
    if not isinstance(d, Mapping):
        raise TuneError(f"{where}: {kind}[{i}] must be a mapping like {{seed: 1, initial_angle: 0.3}}, got {d!r}")
    _known(d, ("name", "seed", "initial_angle", "duration", "plant", "model_file"), f"{where}: {kind}[{i}] has")
    try:
        seed, angle, dur = int(d.get("seed", i)), float(d.get("initial_angle", 0.3)), float(d.get("duration", duration))
    except (TypeError, ValueError) as e:
        raise TuneError(f"{where}: {kind}[{i}]: {e}") from None
    if not (abs(angle) <= 3.2 and dur > 0 and math.isfinite(dur)):
        raise TuneError(f"{where}: {kind}[{i}]: initial_angle must be in [-3.2, 3.2] rad and duration > 0 s")
    ps = {k: str(d[k]) for k in ("plant", "model_file") if d.get(k)}
    if "model_file" in ps:
        mf = Path(ps["model_file"])
        if not mf.is_absolute():
            mf = (Path(where).parent / mf) if Path(where).is_file() else mf
        if not mf.is_file():
            raise TuneError(f"{where}: {kind}[{i}]: model_file {mf} not found (hubbeam diagnose BAG --save-model FILE)")
        ps["model_file"] = str(mf.resolve())
    return Scenario(str(d.get("name", f"{kind}{i}")), seed, angle, dur, ps)


def load_setup(path: str | Path | None = None, *, extra: TuneSetup | None = None) -> TuneSetup:
    """Read a scenario file (see ``examples/tune_scenarios.yaml``); ``extra`` adds scenarios built elsewhere."""
    if path is None:
        if extra is None:
            raise TuneError("no scenarios: give --scenarios FILE or --from-bag BAG --model FILE")
        return extra
    where = str(path)
    try:
        doc = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
    except OSError as e:
        raise TuneError(f"cannot read the scenario file {path}: {e}") from e
    except yaml.YAMLError as e:
        raise TuneError(f"scenario file {path} is not valid YAML: {e}") from e
    if not isinstance(doc, Mapping):
        raise TuneError(f"{where}: the top level must be a mapping (duration, train, held_out, search, budget)")
    _known(doc, ("duration", "train", "held_out", "search", "budget", "command_limit"), f"{where}:")
    duration = float(doc.get("duration", 16.0))
    train = [_scenario(d, i, "train", duration, where) for i, d in enumerate(doc.get("train") or [])]
    held = [_scenario(d, i, "held_out", duration, where) for i, d in enumerate(doc.get("held_out") or [])]
    knobs = DEFAULT_KNOBS
    if doc.get("search"):
        knobs = tuple(_knob(k, v, where) for k, v in doc["search"].items())
    budget = tuple(int(b) for b in doc.get("budget", (12, 6)))
    if len(budget) != 2 or budget[0] < 1 or budget[1] < 0:
        raise TuneError(f"{where}: budget must be [N1, N2]: N1 >= 1 hypercube candidates, then N2 >= 0 refined ones")
    setup = TuneSetup(train, held, knobs, budget, float(doc.get("command_limit", 8.0)))  # type: ignore[arg-type]
    if extra is not None:
        setup.train += extra.train
        setup.held_out += extra.held_out
    if not setup.train:
        raise TuneError(f"{where}: no train scenarios")
    return setup


def _knob(key: str, spec: Any, where: str) -> Knob:
    if "." not in key:
        raise TuneError(f"{where}: search key {key!r} must be NODE.PARAM (e.g. coarse_controller.slew_time)")
    if isinstance(spec, Mapping):
        lo, hi, log, integer = spec.get("low"), spec.get("high"), bool(spec.get("log", False)), bool(spec.get("integer", False))
    elif isinstance(spec, (list, tuple)) and len(spec) == 2:
        lo, hi, log, integer = spec[0], spec[1], False, False
    else:
        raise TuneError(f"{where}: search.{key} must be {{low: A, high: B[, log: true][, integer: true]}} or [A, B]")
    try:
        lo, hi = float(lo), float(hi)
    except (TypeError, ValueError):
        raise TuneError(f"{where}: search.{key}: low and high must be numbers") from None
    if not (hi > lo) or (log and lo <= 0):
        raise TuneError(f"{where}: search.{key}: need low < high (and low > 0 on a log scale), got [{lo}, {hi}]")
    return Knob(key, lo, hi, log, integer)


def scenarios_from_bag(bag: str | Path, model: str | Path | None, *, n_train: int = 6, n_held: int = 4,
                       spread: float = 0.15, duration: float | None = None) -> TuneSetup:
    """Scenarios about the run in ``bag``: its start angle +- ``spread`` rad, fresh noise seeds, on ``model``.

    The plant is the diagnosed model (``hubbeam diagnose --save-model``), or the
    nominal model without one. The train and held-out seeds and angles are drawn
    apart (fixed draws: the same bag gives the same scenarios).
    """
    from .bag import read_bag
    from .resim import bag_start

    rec = read_bag(bag, topics=["encoder"])
    if rec.resolve("plant/truth") in rec.available:
        rec.topics.update(read_bag(bag, topics=["plant/truth"]).topics)
    st = bag_start(rec)
    if model is not None and not Path(model).is_file():
        raise TuneError(f"--model {model}: no such file (write one with hubbeam diagnose BAG --save-model FILE)")
    ps = ({"model_file": str(Path(model).resolve())} if model
          else {"plant": "hubbeam_ros.gap.model_file:nominal_plant"})
    dur = float(duration or min(st["duration"], 20.0))
    rng = np.random.default_rng(0x7E5E)
    a0 = st["initial_angle"]

    def draw(kind: str, n: int, seed0: int) -> list[Scenario]:
        angles = a0 + rng.uniform(-spread, spread, n)
        return [Scenario(f"{kind}{i}", seed0 + i, float(np.clip(a, -0.6, 0.6)), dur, dict(ps)) for i, a in enumerate(angles)]

    return TuneSetup(draw("bag_train", n_train, 1), draw("bag_held", n_held, 1001))


def run_cost(summary: Mapping[str, Any], duration: float, command_limit: float) -> dict[str, Any]:
    """The cost of one run from its summary (see the module text), with what it is made of."""
    t = summary.get("in_spec_at")
    rms = summary.get("hold_rms_m")
    feasible = summary.get("final_phase") != "fault" and float(summary.get("max_command_v", 0.0)) <= command_limit
    t_cost = float(t) if t is not None else 2.0 * duration + 50.0  # dearer than any run that gets there
    # the hold RMS is the contract's (the last hold_window s): in a run that reaches the bound late it
    # includes the approach; capped at one fine bound (50 um), so that a late arrival is priced by its time
    rms_um = min(float(rms) * 1e6, 50.0) if rms is not None and t is not None else 0.0
    cost = t_cost + rms_um if feasible else 4.0 * duration + 100.0
    return {"cost": cost, "in_spec_at": t, "hold_rms_um": rms_um if t is not None else None,
            "hold_max_um": float(summary["hold_max_m"]) * 1e6 if t is not None and summary.get("hold_max_m") is not None else None,
            "feasible": bool(feasible), "max_command_v": float(summary.get("max_command_v", 0.0)),
            "final_phase": summary.get("final_phase")}


def evaluate(params: Mapping[str, Mapping[str, Any]], sc: Scenario, command_limit: float) -> dict[str, Any]:
    """One run of the graph with ``params`` on scenario ``sc`` (a module-level function: it goes to workers)."""
    from .sim import run_sim

    ov = {n: dict(v) for n, v in params.items()}
    if sc.plant_sim:
        ov.setdefault("plant_sim", {}).update(sc.plant_sim)
    w0 = time.perf_counter()
    try:
        s = run_sim(seed=sc.seed, duration=sc.duration, initial_angle=sc.initial_angle, node_overrides=ov).summary
    except Exception as e:  # a parameter set that breaks a node is infeasible, not the end of the search
        return {"cost": 4.0 * sc.duration + 100.0, "feasible": False, "error": f"{type(e).__name__}: {e}",
                "in_spec_at": None, "hold_rms_um": None, "hold_max_um": None, "wall_s": time.perf_counter() - w0}
    out = run_cost(s, sc.duration, command_limit)
    out["wall_s"] = time.perf_counter() - w0
    return out


# -- engines: the standard library's process pool, or Dask distributed ------------------------------

class _Inline:
    """One worker: runs in this process (no spawn cost)."""

    name = "inline"

    def submit(self, fn: Callable, *a: Any) -> cf.Future:
        f: cf.Future = cf.Future()
        try:
            f.set_result(fn(*a))
        except BaseException as e:  # noqa: BLE001 - handed to the caller through the future
            f.set_exception(e)
        return f

    def as_completed(self, fs: Iterable[Any]) -> Iterable[Any]:
        return iter(list(fs))

    def close(self) -> None:
        pass


class _Pool:
    def __init__(self, workers: int) -> None:
        import multiprocessing as mp

        self.name = f"process pool, {workers} workers"
        self._ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))

    def submit(self, fn: Callable, *a: Any) -> Any:
        return self._ex.submit(fn, *a)

    def as_completed(self, fs: Iterable[Any]) -> Iterable[Any]:
        return cf.as_completed(list(fs))

    def close(self) -> None:
        self._ex.shutdown(cancel_futures=True)


class _Dask:
    def __init__(self, address: str, workers: int) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise TuneError("--cluster needs Dask distributed: pip install 'distributed>=2024.1' "
                            "(requirements.txt lists it)") from None
        self._cluster = None
        if address == "local":
            self._cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                         dashboard_address=None, silence_logs=40)
            self._client = Client(self._cluster)
            self.name = f"Dask LocalCluster, {workers} worker processes"
        else:
            try:
                self._client = Client(address, timeout=30)
            except OSError as e:
                raise TuneError(f"--cluster {address}: cannot reach the Dask scheduler ({e}); start one with "
                                "'dask scheduler' and 'dask worker ADDRESS', or use --cluster local") from None
            self.name = f"Dask cluster at {address}"

    def submit(self, fn: Callable, *a: Any) -> Any:
        return self._client.submit(fn, *a, pure=False)

    def as_completed(self, fs: Iterable[Any]) -> Iterable[Any]:
        from distributed import as_completed

        return as_completed(list(fs))

    def close(self) -> None:
        self._client.close()
        if self._cluster is not None:
            self._cluster.close()


def _engine(workers: int, cluster: str | None) -> Any:
    if workers < 1:
        raise TuneError(f"--workers must be at least 1, got {workers}")
    if cluster:
        return _Dask(cluster, workers)
    return _Inline() if workers == 1 else _Pool(workers)


# -- the search ---------------------------------------------------------------------------------------

def _baseline(knobs: Sequence[Knob]) -> dict[str, dict[str, Any]]:
    from ..parameters import load_param_file, param_file

    out: dict[str, dict[str, Any]] = {}
    for k in knobs:
        vals = load_param_file(param_file(k.node), k.node)
        if k.param not in vals:
            raise TuneError(f"knob {k.key}: node {k.node} has no parameter {k.param} in config/{k.node}.yaml")
        out.setdefault(k.node, {})[k.param] = vals[k.param]
    return out


def _params(knobs: Sequence[Knob], u: np.ndarray) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for k, x in zip(knobs, u):
        out.setdefault(k.node, {})[k.param] = k.value(x)
    return out


def _score(engine: Any, cands: list[dict], scenarios: Sequence[Scenario], limit: float,
           progress: Callable[[str], None] | None, label: str, done0: int, total: int,
           best: float = math.inf) -> list[dict]:
    """Every candidate on every scenario; returns per candidate its runs (scenario order) and mean cost."""
    futs = {}
    for ci, c in enumerate(cands):
        for si, sc in enumerate(scenarios):
            futs[engine.submit(evaluate, c, sc, limit)] = (ci, si)
    runs: list[list[Any]] = [[None] * len(scenarios) for _ in cands]
    done = done0
    t0 = time.perf_counter()
    for f in engine.as_completed(list(futs)):
        ci, si = futs[f]
        runs[ci][si] = f.result()
        done += 1
        if all(r is not None for r in runs[ci]):
            best = min(best, float(np.mean([r["cost"] for r in runs[ci]])))
        if progress:
            so_far = f"best mean cost so far {best:.2f}" if math.isfinite(best) else "no candidate complete yet"
            progress(f"{label}: {done}/{total} runs, {so_far}, {time.perf_counter() - t0:.0f} s")
    return [{"params": c, "runs": r, "cost": float(np.mean([x["cost"] for x in r]))} for c, r in zip(cands, runs)]


def _summary(runs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    t = [r["in_spec_at"] for r in runs]
    reached = [x for x in t if x is not None]
    rms = [r["hold_rms_um"] for r in runs if r.get("hold_rms_um") is not None]
    mx = [r["hold_max_um"] for r in runs if r.get("hold_max_um") is not None]
    return {"cost": float(np.mean([r["cost"] for r in runs])), "reached": f"{len(reached)}/{len(runs)}",
            "in_spec_mean_s": float(np.mean(reached)) if reached else None,
            "in_spec_worst_s": float(max(reached)) if len(reached) == len(runs) and reached else None,
            "hold_rms_mean_um": float(np.mean(rms)) if rms else None,
            "hold_max_worst_um": float(max(mx)) if mx else None,
            "feasible": all(r["feasible"] for r in runs)}


def tune(setup: TuneSetup, *, workers: int = 1, cluster: str | None = None, seed: int = 0,
         progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Search ``setup.knobs`` on ``setup.train``; score the start and the choice on both sets."""
    from scipy.stats import qmc

    knobs = setup.knobs
    base = _baseline(knobs)
    u0 = np.array([k.unit(base[k.node][k.param]) for k in knobs])
    n1, n2 = setup.budget
    ntr = len(setup.train)
    total = (1 + n1 + n2) * ntr + 2 * len(setup.held_out)
    engine = _engine(workers, cluster)
    w0 = time.perf_counter()
    try:
        cands = [base] + [_params(knobs, u) for u in qmc.LatinHypercube(d=len(knobs), seed=seed).random(n1)]
        scored = _score(engine, cands, setup.train, setup.command_limit, progress, "search", 0, total)
        if n2:
            best_u = np.array([k.unit(min(scored, key=lambda s: s["cost"])["params"][k.node][k.param]) for k in knobs])
            lo = np.clip(best_u - 0.125, 0.0, 0.75)
            box = lo + qmc.LatinHypercube(d=len(knobs), seed=seed + 1).random(n2) * 0.25
            refine = [_params(knobs, u) for u in box]
            scored += _score(engine, refine, setup.train, setup.command_limit, progress, "refine",
                             (1 + n1) * ntr, total, min(s["cost"] for s in scored))
        best = min(scored, key=lambda s: s["cost"])
        held: dict[str, Any] = {}
        if setup.held_out:
            h = _score(engine, [base, best["params"]], setup.held_out, setup.command_limit, progress, "held-out",
                       (1 + n1 + n2) * ntr, total)
            held = {"before": h[0], "after": h[1]}
    finally:
        engine.close()
    wall = time.perf_counter() - w0
    doc = {
        "engine": engine.name, "workers": workers, "wall_s": wall, "runs": total,
        "knobs": [{"key": k.key, "low": k.low, "high": k.high, "log": k.log, "start": base[k.node][k.param],
                   "chosen": best["params"][k.node][k.param]} for k in knobs],
        "start_unit": u0.tolist(),
        "train": {"scenarios": [s.__dict__ | {"plant_sim": dict(s.plant_sim)} for s in setup.train],
                  "before": _summary(scored[0]["runs"]), "after": _summary(best["runs"])},
        "held_out": ({"scenarios": [s.__dict__ | {"plant_sim": dict(s.plant_sim)} for s in setup.held_out],
                      "before": _summary(held["before"]["runs"]), "after": _summary(held["after"]["runs"]),
                      "before_runs": held["before"]["runs"], "after_runs": held["after"]["runs"]} if held else None),
        "candidates": [{"params": s["params"], "cost": s["cost"]} for s in scored],
        "chosen": best["params"], "chosen_is_start": best is scored[0],
        "budget": list(setup.budget), "command_limit": setup.command_limit,
    }
    return doc


def table(doc: Mapping[str, Any]) -> str:
    """The before/after table (Markdown), train and held-out apart."""
    f = lambda v, nd=2: "-" if v is None else f"{v:.{nd}f}"  # noqa: E731
    lines = ["| scenarios | parameters | reached spec | to spec, mean / worst | hold RMS mean | hold max worst | cost |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for name in ("train", "held_out"):
        part = doc.get(name)
        if not part:
            continue
        for when in ("before", "after"):
            s = part[when]
            lines.append(f"| {name.replace('_', '-')} ({len(part['scenarios'])}) | {'start' if when == 'before' else 'tuned'} | "
                         f"{s['reached']} | {f(s['in_spec_mean_s'])} / {f(s['in_spec_worst_s'])} s | "
                         f"{f(s['hold_rms_mean_um'])} um | {f(s['hold_max_worst_um'])} um | {s['cost']:.2f} |")
    return "\n".join(lines)
