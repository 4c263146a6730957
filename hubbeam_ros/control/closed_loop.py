"""A ROS-free closed-loop runner, and the one scoring of a run.

:func:`run_closed_loop` closes the loop plant -> sensor chain -> coarse and
fine stages -> supervisor -> plant at the sensor rate, without ROS, for
design, tests and benchmarks. The sample order is that of the node graph:

1. the plant's noise-free outputs at ``t_k`` go through the datasheet sensor
   chain (:class:`~hubbeam_ros.rig.sensors.Encoder`,
   :class:`~hubbeam_ros.rig.sensors.StrainGauges`,
   :class:`~hubbeam_ros.rig.sensors.Psd`; noise seeded from ``seed`` with the
   sensor drivers' own stream tags, so a run here and ``hubbeam sim`` with the
   same seed draw the same noise);
2. both stages compute their command from those readings;
3. the supervisor picks, saturates and DAC-quantises the command
   (:class:`~hubbeam_ros.control.supervisor.Supervisor`) and issues its stage
   requests, which are dispatched at once (``start``/``stop``);
4. both stages are told the applied command (``track``);
5. the plant is advanced by one period with it (zero-order hold over
   ``[t_k, t_k+1)``).

:func:`summarize` turns a run's true spot and phases into the contract's JSON
keys (``captured_at``, ``in_spec_at``, ``hold_rms_m``, ``hold_max_m``,
``final_phase``); the embedded runtime's ``hubbeam sim`` uses the same function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..blas import single_blas_thread
from ..rig.params import Rig, load_rig
from ..rig.sensors import SENSOR_SEED_TAGS, Encoder, Psd, StrainGauges, sensor_rng
from .coarse import CoarseController
from .supervisor import Phase, StageRequest, Supervisor

__all__ = ["run_closed_loop", "summarize", "RunResult", "ZeroFine", "default_fine_factory"]



# ---------------------------------------------------------------------------------
# scoring
# ---------------------------------------------------------------------------------
def summarize(t: Sequence[float], true_spot: Sequence[float], phases: Sequence[str], rig: Rig, *, target_x: float = 0.0) -> dict[str, Any]:
    """Score a run: the contract's summary keys from arrays (pure: arrays in, dict out).

    Parameters
    ----------
    t : array (n,)
        Sample times, s, increasing.
    true_spot : array (n,)
        The true spot position at those times (m, not a sensor reading).
    phases : sequence of str (n,)
        The supervisor's phase (lower-case name) at each sample.
    rig : Rig
        Gives the PSD range (``psd_radius``), the fine bound and the hold window.
    target_x : float
        The spot target on the PSD (m); the contract's runs use 0.

    Returns
    -------
    dict
        ``captured_at``: first time |spot| <= the PSD range radius, or None;
        ``in_spec_at``: earliest time after which |spot - target| <= rig.fine_bound
        to the end of the run, or None; ``hold_rms_m``, ``hold_max_m``: RMS and
        max of |spot - target| over the last ``rig.hold_window`` s (the whole run
        if shorter), or None for an empty run; ``final_phase``: the last phase,
        or ``'idle'`` for an empty run.
    """
    tt = np.asarray(t, dtype=float).ravel()
    s = np.asarray(true_spot, dtype=float).ravel()
    if tt.shape != s.shape:
        raise ValueError(f"t and true_spot must have the same length ({tt.size} != {s.size})")
    ph = list(phases)
    if ph and len(ph) != tt.size:
        raise ValueError(f"phases must have one entry per sample ({len(ph)} != {tt.size})")
    final_phase = str(ph[-1]) if ph else "idle"
    if tt.size == 0:
        return {"captured_at": None, "in_spec_at": None, "hold_rms_m": None, "hold_max_m": None, "final_phase": final_phase}
    inside = np.abs(s) <= rig.psd_radius
    captured_at = float(tt[np.argmax(inside)]) if inside.any() else None
    err = np.abs(s - float(target_x))
    ok = err <= rig.fine_bound  # NaN counts as out
    if ok[-1]:
        bad = np.flatnonzero(~ok)
        in_spec_at = float(tt[bad[-1] + 1]) if bad.size else float(tt[0])
    else:
        in_spec_at = None
    win = tt >= tt[-1] - rig.hold_window + 1e-9
    e = err[win]
    return {
        "captured_at": captured_at,
        "in_spec_at": in_spec_at,
        "hold_rms_m": float(np.sqrt(np.mean(e**2))),
        "hold_max_m": float(np.max(e)),
        "final_phase": final_phase,
    }


# ---------------------------------------------------------------------------------
# a run without a fine stage (coarse-only studies); never a fallback
# ---------------------------------------------------------------------------------
class ZeroFine:
    """A fine stage that outputs 0 V always: for coarse-only runs, asked for by name (``fine_factory=ZeroFine``).

    It has the fine controller's surface (``start``, ``step``, ``stop``,
    ``track``, ``mode``, ``target_x``). The runner never substitutes it for
    the real fine stage: if :mod:`hubbeam_ros.control.fine` fails to import,
    the run fails with that error.
    """

    def __init__(self, rig: Rig | None = None, params: Mapping[str, Any] | None = None) -> None:
        self.mode = "idle"
        self.target_x = 0.0
        self.started_at: float | None = None
        self.u_start: float | None = None

    def start(self, t: float, u_applied: float, hub_angle: float) -> None:
        self.mode = "zero"
        self.started_at = float(t)
        self.u_start = float(u_applied)

    def stop(self) -> None:
        self.mode = "idle"

    def track(self, u_applied: float) -> None:
        pass

    def step(self, t: float, psd_x: float, psd_valid: bool, hub_angle: float) -> float:
        return 0.0


def default_fine_factory() -> Callable[[Rig, Mapping[str, Any] | None], Any]:
    """:class:`hubbeam_ros.control.fine.FineController` (an import error propagates: no placeholder)."""
    from .fine import FineController  # noqa: PLC0415 - imported when a run needs it

    return FineController


# ---------------------------------------------------------------------------------
# the runner
# ---------------------------------------------------------------------------------
@dataclass
class RunResult:
    """One closed-loop run. Arrays have one entry per sample (times ``t``).

    Attributes
    ----------
    t : sample times, s
    voltage : command applied over ``[t_k, t_k+1)``, V (the supervisor's output)
    hub_angle, strain_a, strain_b, spot_x : the plant's noise-free outputs at ``t_k``
    true_spot : the true spot (``plant.true_spot()`` if the plant has it, else ``spot_x``)
    encoder, strain_a_meas, strain_b_meas, psd_x, psd_valid : the sensor readings
    coarse_cmd, fine_cmd : the stages' commands
    phase : the supervisor's phase after each sample (lower-case names)
    fine_mode : the fine stage's mode after each sample
    transitions : the supervisor's ``(t, from, to, reason)``
    summary : :func:`summarize` of the run
    stats : scalar figures (max |V|, max |strain|, hand-over time and spot error, ...)

    With ``record=False`` only ``t``, ``true_spot``, ``phase``, ``summary``,
    ``stats`` and ``transitions`` are kept.
    """

    t: np.ndarray
    true_spot: np.ndarray
    phase: list[str]
    summary: dict[str, Any]
    stats: dict[str, Any]
    transitions: list[tuple[float, Phase, Phase, str]]
    seed: int
    initial_angle: float
    voltage: np.ndarray | None = None
    hub_angle: np.ndarray | None = None
    strain_a: np.ndarray | None = None
    strain_b: np.ndarray | None = None
    spot_x: np.ndarray | None = None
    encoder: np.ndarray | None = None
    strain_a_meas: np.ndarray | None = None
    strain_b_meas: np.ndarray | None = None
    psd_x: np.ndarray | None = None
    psd_valid: np.ndarray | None = None
    coarse_cmd: np.ndarray | None = None
    fine_cmd: np.ndarray | None = None
    fine_mode: list[str] = field(default_factory=list)

    def __getitem__(self, key: str) -> Any:  # res['voltage'] as well as res.voltage
        return getattr(self, key)


@single_blas_thread
def run_closed_loop(
    plant: Any,
    rig: Rig | Mapping[str, Any] | None,
    *,
    seed: int,
    duration: float,
    initial_angle: float,
    fine_factory: Callable[[Rig, Mapping[str, Any] | None], Any] | None = None,
    coarse_params: Mapping[str, Any] | None = None,
    supervisor_params: Mapping[str, Any] | None = None,
    fine_params: Mapping[str, Any] | None = None,
    record: bool = True,
    coarse: CoarseController | None = None,
    commands: Sequence[tuple[float, str, Any]] = (),
    input_delay: int = 0,
) -> RunResult:
    """Run the pointing loop on ``plant`` for ``duration`` seconds from rest at ``initial_angle``.

    Parameters
    ----------
    plant : object
        Any plant of the plug-in contract (``reset``, ``advance``, ``outputs``);
        e.g. ``make_standin(rig, seed)``.
    rig : Rig, dict or None
        The rig the *controllers and sensors* are built for (default ``load_rig()``).
    seed : int
        Seeds the sensor noise.
    duration : float
        Simulated time, s.
    initial_angle : float
        Hub angle at rest at ``t = 0``, rad.
    fine_factory : callable, optional
        ``fine_factory(rig, params)`` returns the fine stage. Default:
        :func:`default_fine_factory`, the fine controller (``ZeroFine`` only
        when asked for: a coarse-only run).
    coarse_params, supervisor_params, fine_params : mapping, optional
        Overrides of the nodes' parameter files.
    record : bool
        Keep every signal (else only what the summary needs).
    coarse : CoarseController, optional
        Reuse an already built coarse controller (it is reset first); saves its
        design time in sweeps. ``coarse_params`` is then ignored.
    commands : sequence of (t, name, arg)
        Operator commands to the supervisor at given times: ``('point', x)``,
        ``('stop', None)``, ``('reset_fault', None)``.
    input_delay : int
        Samples between a command and the period it acts over: the command
        of sample k acts over ``[t_(k+d), t_(k+d+1))`` (the loop's latency,
        e.g. DDS hops and an amplifier playout). The stages are told what
        was applied per sample (the coarse stage by its sample time), as the
        graph's ``motor/cmd`` tells them.

    Returns
    -------
    RunResult
    """
    r = rig if isinstance(rig, Rig) else load_rig(rig)
    dt = r.dt
    n = int(round(float(duration) / dt))
    if n < 1:
        raise ValueError(f"duration {duration} s is shorter than one sample")
    ss = {k: sensor_rng(seed, k) for k in SENSOR_SEED_TAGS}
    enc = Encoder.from_rig(r)
    gauges = StrainGauges.from_rig(r, ss["strain"])
    psd = Psd.from_rig(r, ss["psd"])
    if coarse is None:
        coarse = CoarseController(r, coarse_params)
    else:
        coarse.reset()
    factory = fine_factory if fine_factory is not None else default_fine_factory()
    fine = factory(r, fine_params)
    sup = Supervisor(r, supervisor_params)
    plant.reset(float(initial_angle))
    has_true = hasattr(plant, "true_spot")
    cmds = sorted(commands, key=lambda c: c[0])
    ci = 0

    t_arr = np.arange(n) * dt
    true_spot = np.empty(n)
    phases: list[str] = []
    rec = record
    if rec:
        cols = {k: np.empty(n) for k in ("voltage", "hub_angle", "strain_a", "strain_b", "spot_x", "encoder",
                                         "strain_a_meas", "strain_b_meas", "psd_x", "coarse_cmd", "fine_cmd")}
        valid = np.empty(n, dtype=bool)
        modes: list[str] = []
    max_v = 0.0
    max_strain = 0.0
    max_jump = 0.0
    u_prev = 0.0
    handover: list[tuple[float, float, float]] = []  # (t, true spot, applied command)
    nan = float("nan")
    if input_delay < 0:
        raise ValueError(f"input_delay must be >= 0 samples, got {input_delay}")
    from collections import deque

    pipe: deque = deque([(None, 0.0)] * input_delay)  # (sample time, command) sent, not yet acting

    for k in range(n):
        t = float(t_arr[k])
        while ci < len(cmds) and cmds[ci][0] <= t + 1e-12:
            _, name, arg = cmds[ci]
            ci += 1
            if name == "point":
                sup.point(arg)
            elif name == "stop":
                sup.stop()
            elif name == "reset_fault":
                sup.reset_fault()
            else:
                raise ValueError(f"unknown supervisor command {name!r}")
        o = plant.outputs()
        s_true = float(plant.true_spot()) if has_true else float(o["spot_x"])
        th = float(enc.read(o["hub_angle"]))
        sa, sb = gauges.read((o["strain_a"], o["strain_b"])).tolist()
        px, _, ok = psd.read(o["spot_x"], o.get("spot_y", 0.0))
        cc = coarse.step(t, th, sa, sb)
        fc = fine.step(t, px if ok else nan, ok, th)
        u = sup.step(t, psd_valid=ok, psd_x=px if ok else None, hub_angle=th, strain_a=sa, strain_b=sb,
                     coarse_cmd=cc, fine_cmd=fc, fine_fallback=(getattr(fine, "mode", "") == "fallback"),
                     coarse_done=coarse.slew_done)
        for rq in sup.take_requests():
            _dispatch(rq, coarse, fine, t)
            if rq.stage == "fine" and rq.action == "start":
                handover.append((t, s_true, rq.u_applied))
        if input_delay:
            # the applied command comes back to the stages as it starts to act (motor/cmd over the
            # same hops): the coarse stage is told its sample, the fine stage takes it as the newest
            pipe.append((t, u))
            t_act, u_act = pipe.popleft()
            if t_act is not None:
                coarse.track(u_act, t_act)
        else:
            coarse.track(u)
            u_act = u
        if hasattr(fine, "track"):
            fine.track(u_act)  # what acts over the present period
        true_spot[k] = s_true
        phases.append(sup.phase.value)
        au = abs(u)
        if au > max_v:
            max_v = au
        st = max(abs(o["strain_a"]), abs(o["strain_b"]))
        if st > max_strain:
            max_strain = st
        if k and abs(u - u_prev) > max_jump:
            max_jump = abs(u - u_prev)
        u_prev = u
        if rec:
            cols["voltage"][k] = u
            cols["hub_angle"][k] = o["hub_angle"]
            cols["strain_a"][k] = o["strain_a"]
            cols["strain_b"][k] = o["strain_b"]
            cols["spot_x"][k] = o["spot_x"]
            cols["encoder"][k] = th
            cols["strain_a_meas"][k] = sa
            cols["strain_b_meas"][k] = sb
            cols["psd_x"][k] = px
            valid[k] = ok
            cols["coarse_cmd"][k] = cc
            cols["fine_cmd"][k] = fc
            modes.append(str(getattr(fine, "mode", "")))
        plant.advance(u_act, dt)

    summary = summarize(t_arr, true_spot, phases, r)
    stats: dict[str, Any] = {
        "max_abs_command": max_v,
        "max_abs_strain": max_strain,
        "max_command_step": max_jump,
        "handover_at": handover[0][0] if handover else None,
        "spot_at_handover": handover[0][1] if handover else None,
        "command_at_handover": handover[0][2] if handover else None,
        "handovers": len(handover),
        "final_fine_mode": str(getattr(fine, "mode", "")),
        "fine_stage": type(fine).__name__,
    }
    res = RunResult(t_arr, true_spot, phases, summary, stats, list(sup.transitions), int(seed), float(initial_angle))
    if rec:
        for key, arr in cols.items():
            setattr(res, key, arr)
        res.psd_valid = valid
        res.fine_mode = modes
    return res


def _dispatch(rq: StageRequest, coarse: CoarseController, fine: Any, t: float) -> None:
    """Carry out one supervisor request on the stages."""
    if rq.stage == "coarse":
        if rq.action == "start":
            coarse.start(rq.t, rq.hub_angle, rq.target_angle)
        else:
            coarse.stop()
    else:
        if rq.action == "start":
            if hasattr(fine, "target_x"):
                fine.target_x = rq.target_x
            fine.start(rq.t, rq.u_applied, rq.hub_angle)
        else:
            fine.stop()
