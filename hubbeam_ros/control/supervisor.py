"""The supervisor: which stage drives the motor, hand-over between them, and faults.

The supervisor is the only source of the motor command (``/hubbeam/motor/cmd``).
Every sample it receives the sensor readings and both stages' commands, decides
the phase, and returns the one command actually sent: the active stage's,
saturated at the amplifier limit and put on a DAC level
(:class:`hubbeam_ros.rig.sensors.Dac`), or 0 V.

Phases (:class:`Phase`)::

    IDLE --point()/autostart--> COARSE --spot captured and rig quiet--> FINE
    FINE/HOLD --point() with the spot on the PSD--> FINE (fine stage restarted, new target)
    FINE --PSD reading within rig.fine_bound for hold_settle_time--> HOLD
    HOLD --reading outside the bound for hold_exit_samples--> FINE
    FINE/HOLD --spot lost for lost_samples (or the fine stage falls back)--> COARSE
    any --non-finite command, hub travel beyond its limit, the encoder silent
          for sensor_timeout, coarse timeout--> FAULT (0 V)
    COARSE/FINE/HOLD --the gauges silent for sensor_timeout, or either gauge
          beyond fault_strain (a knock), or the coarse stage's commands
          silent while it drives--> BRAKE (below); at rest, COARSE again once
          the cause is gone, else FAULT
    FINE/HOLD --the fine stage's commands silent for sensor_timeout--> COARSE
    a non-finite reading is no reading (the silence rules above decide)
    the PSD silent for sensor_timeout: no fault; the spot counts as not seen
          (in FINE/HOLD the spot-lost rule hands back to COARSE; in COARSE the
          capture waits, and the coarse timeout ends it)
    COARSE/FINE/HOLD --fewer than loop_min_rate of the samples over loop_window
          (the loop cannot keep its rate)--> BRAKE: the hub brought to rest by
          encoder rate feedback (collocated, so stable at any loop rate); once at
          rest for brake_rest_time: COARSE again when the loop keeps
          loop_recover_rate of its samples (at most loop_recoveries times a
          run), else FAULT (0 V, latched) after loop_recover_timeout at rest
    FAULT --reset_fault()--> IDLE;  any but FAULT --stop()--> IDLE
    HOLD --excite() (armed from COARSE/FINE: once HOLD is reached)--> EXCITE: the identification
          experiment (:mod:`hubbeam_ros.control.experiment`): the fine stage stopped, the holding
          command unloaded to 0 V and a slow probe sine, then moves of the fine stage across the PSD, each
          segment a transition EXCITE -> EXCITE; done --> FINE at the target it began at
    EXCITE --the spot more than excite_guard off during unload/probe--> FINE (restarted, original target)
    EXCITE --spot lost for lost_samples, or the fine stage falls back--> COARSE (original target)

Hand-off COARSE -> FINE has hysteresis: it needs ``handoff_samples``
consecutive samples with the PSD in range, ``|x| <= capture_radius -
handoff_margin``, the encoder's span over those samples within
``handoff_max_hub_motion`` and both gauges within ``handoff_max_strain`` (the
hub at rest, the beams quiet), and, when the caller passes it, the coarse
stage's slew over (``coarse_done``); it falls back only when the spot has been
lost for ``lost_samples`` consecutive samples.

Handshake with the stages
-------------------------
A transition into COARSE or FINE at sample ``k`` (time ``t_k``) does three
things:

1. :attr:`active` names the stage that drives from the *next* sample on
   (``'coarse'``, ``'fine'`` or ``None``); for FINE, :attr:`handover_at` is
   ``t_k``.
2. The command returned for sample ``k`` is the command applied over the
   previous sample, held (the new stage has not seen this sample yet), or
   0 V when entering IDLE or FAULT.
3. A :class:`StageRequest` is queued: ``('start', 'coarse', t_k, ...)`` with
   the target angle, or ``('start', 'fine', t_k, ...)`` with ``u_applied``
   (the held command, i.e. what the fine stage must start from to be
   bumpless) and the hub angle; leaving a stage queues ``('stop', stage)``.
   The caller takes them with :meth:`take_requests` right after
   :meth:`step` and calls ``coarse.start(t, hub_angle, target_angle)`` /
   ``fine.start(t, u_applied, hub_angle)`` / ``stop()``; a callback
   ``on_request`` given to the constructor is called with each request as it
   is made. :attr:`fine_start_request` is the latest fine start not yet taken.

From sample ``k + 1`` on, the new stage's command is used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any, Callable, Mapping

from ..parameters import ParamSpec, check_params, node_defaults
from ..rig.params import Rig, load_rig
from ..rig.sensors import Dac
from .experiment import ExcitationError, Experiment, Segment

__all__ = ["Phase", "Supervisor", "StageRequest", "PARAMS", "NODE_NAME"]

#: The ROS node (and parameter file ``config/supervisor.yaml``) of this component.
NODE_NAME = "supervisor"


class Phase(str, Enum):
    """The supervisor's phase; ``.value`` is the lower-case name used in status and JSON."""

    IDLE = "idle"
    COARSE = "coarse"
    FINE = "fine"
    HOLD = "hold"
    BRAKE = "brake"
    FAULT = "fault"
    EXCITE = "excite"

    def __str__(self) -> str:  # "coarse", not "Phase.COARSE"
        return self.value


#: The supervisor's tunables; their values live in ``config/supervisor.yaml``.
PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("autostart", "bool", "Enter COARSE at the first sample (else wait for point())"),
    ParamSpec("target_x", "float", "Initial spot target on the PSD (x)", -0.01, 0.01, unit="m"),
    ParamSpec("handoff_margin", "float", "Hand-off to FINE needs |x| <= capture radius - this margin", 0.0, 0.01, unit="m"),
    ParamSpec("handoff_samples", "int", "Consecutive qualifying samples before the hand-off to FINE", 1, 100000),
    ParamSpec("handoff_max_hub_motion", "float", "Hand-off: largest encoder span over those samples (hub at rest)", 0.0, 1.0, unit="rad"),
    ParamSpec("handoff_max_strain", "float", "Hand-off: largest |strain| of either gauge over those samples (beams quiet)", 0.0, 1e-3),
    ParamSpec("lost_samples", "int", "Consecutive samples without a PSD reading before FINE/HOLD falls back to COARSE", 1, 100000),
    ParamSpec("hold_settle_time", "float", "FINE -> HOLD after the PSD reading stays within rig.fine_bound of the target this long", 0.0, 60.0, unit="s"),
    ParamSpec("hold_exit_samples", "int", "HOLD -> FINE after this many consecutive readings outside the bound", 1, 100000),
    ParamSpec("fault_strain", "float", "BRAKE when either gauge reads beyond this |strain| (the beams at risk)", 1e-6, 1e-2),
    ParamSpec("fault_hub_travel", "float", "FAULT when |hub angle| exceeds this", 0.01, 10.0, unit="rad"),
    ParamSpec("sensor_timeout", "float", "A sensor with no fresh sample for this long is silent (encoder: FAULT; gauges: BRAKE; PSD: spot not seen)", 0.001, 10.0, unit="s"),
    ParamSpec("coarse_timeout", "float", "FAULT when COARSE has not handed off after this long (0: never)", 0.0, 600.0, unit="s"),
    ParamSpec("loop_window", "float", "The loop's sample rate is judged over this window", 0.05, 10.0, unit="s"),
    ParamSpec("loop_min_rate", "float", "BRAKE when fewer than this fraction of the window's samples arrive "
              "(the loop cannot keep its rate)", 0.0, 1.0),
    ParamSpec("brake_gain", "float", "BRAKE: command per unit of hub rate (encoder), opposing it", 0.0, 100.0, unit="V s/rad"),
    ParamSpec("brake_max_voltage", "float", "BRAKE: largest |command|", 0.0, 10.0, unit="V"),
    ParamSpec("brake_rest_rate", "float", "BRAKE: the hub is at rest below this |rate|", 0.0, 1.0, unit="rad/s"),
    ParamSpec("brake_rest_time", "float", "BRAKE: the hub counts as brought to rest after this long below brake_rest_rate", 0.0, 60.0, unit="s"),
    ParamSpec("loop_recover_rate", "float", "BRAKE -> COARSE (pointing again, no operator) once at rest and the loop keeps "
              "at least this fraction of its samples over loop_window", 0.0, 1.0),
    ParamSpec("loop_recoveries", "int", "most such recoveries in a run; the next brake ends in FAULT (0: every brake does)", 0, 1000),
    ParamSpec("loop_recover_timeout", "float", "BRAKE -> FAULT (0 V, latched) when the loop has not recovered this long "
              "after the hub came to rest", 0.0, 600.0, unit="s"),
    ParamSpec("excite_unload_time", "float", "excite(): the holding command ramped to 0 V over this before the probe",
              0.1, 60.0, unit="s"),
    ParamSpec("excite_probe_voltage", "float", "excite(): amplitude of the probe's sine about 0 V (far below "
              "break-away)", 0.0, 1.0, unit="V"),
    ParamSpec("excite_probe_period", "float", "excite(): period of the probe's sine (beams follow: >> 1 s)", 1.0, 120.0,
              unit="s"),
    ParamSpec("excite_probe_cycles", "int", "excite(): cycles of the probe (0: no probe)", 0, 100),
    ParamSpec("excite_guard", "float", "excite(): end the probe when the spot moves this far from where it began "
              "(the hub slipped)", 1e-5, 5e-3, unit="m"),
    ParamSpec("excite_clusters", "float_array", "excite(): centres of the clusters of rests across the PSD",
              -0.01, 0.01, unit="m"),
    ParamSpec("excite_cluster_half", "float", "excite(): a cluster's first two rests at its centre +/- this (a little "
              "more than half an encoder count of spot)", 1e-5, 2e-3, unit="m"),
    ParamSpec("excite_bisections", "int", "excite(): rests per cluster closing in on its count boundary", 0, 30),
    ParamSpec("excite_settle_time", "float", "excite(): a move ends once the spot is held there this long", 0.0, 60.0,
              unit="s"),
    ParamSpec("excite_move_time", "float", "excite(): longest time for one move", 1.0, 600.0, unit="s"),
)


@dataclass(frozen=True)
class StageRequest:
    """What the supervisor asks of a stage at a transition (see the module docstring).

    ``action`` is ``'start'`` or ``'stop'``; ``stage`` is ``'coarse'`` or
    ``'fine'``; ``t`` the sample time of the transition. For a coarse start,
    ``target_angle`` (rad, ``target_x / D``); for a fine start, ``u_applied``
    (V, the command held over this sample: start from it to be bumpless).
    ``hub_angle`` is the encoder reading at ``t``.
    """

    action: str
    stage: str
    t: float
    reason: str
    hub_angle: float = float("nan")
    u_applied: float = 0.0
    target_x: float = 0.0
    target_angle: float = 0.0


def _params(params: Mapping[str, Any] | None) -> dict[str, Any]:
    base = node_defaults(NODE_NAME, PARAMS, subset=True)
    if params:
        base.update(check_params(NODE_NAME, PARAMS, params))
    return base


def _finite(x: Any) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


#: the phases in which the rig is being pointed (the brakes and the silence rules apply)
_POINTING = (Phase.COARSE, Phase.FINE, Phase.HOLD, Phase.EXCITE)


class Supervisor:
    """The pointing state machine and the one source of the motor command.

    Parameters
    ----------
    rig : Rig or dict
        The rig; the capture radius, fine bound, amplifier limit and DAC come from it.
    params : mapping, optional
        Values overriding ``config/supervisor.yaml`` (names and ranges: :data:`PARAMS`).
    on_request : callable, optional
        Called with each :class:`StageRequest` as it is made (inside :meth:`step`
        or a command); requests are queued for :meth:`take_requests` as well.
    """

    def __init__(
        self,
        rig: Rig | Mapping[str, Any],
        params: Mapping[str, Any] | None = None,
        *,
        on_request: Callable[[StageRequest], None] | None = None,
    ) -> None:
        self.rig = rig if isinstance(rig, Rig) else load_rig(rig)
        self.params = _params(params)
        p = self.params
        r = self.rig
        if p["handoff_margin"] >= r.capture_radius:
            raise ValueError("handoff_margin must be below the capture radius")
        self._dac = Dac.from_rig(r)
        self._on_request = on_request
        self._requests: list[StageRequest] = []
        self.transitions: list[tuple[float, Phase, Phase, str]] = []
        self._phase = Phase.IDLE
        self._detail = "waiting for point()"
        self._since = 0.0
        self._t: float | None = None
        self._target = float(p["target_x"])
        self._u_last = 0.0
        self._handover_at: float | None = None
        self._fault_reason = ""
        self._started = False
        # sensor freshness
        self._fresh = {"encoder": None, "strain": None, "psd": None}
        # loop health: times of the recent samples; encoder history for the brake's rate estimate
        from collections import deque

        self._steps: deque[float] = deque()
        self._enc_hist: deque[tuple[float, float]] = deque()
        self._rest_since: float | None = None
        #: times the pointing resumed by itself after a brake (see loop_recoveries)
        self.recoveries = 0
        self.loop_rate = float("nan")
        #: why the present BRAKE: 'loop' (too few samples), 'strain' (gauges silent), 'strain_limit' (beyond
        #: fault_strain) or 'coarse_silent' (the driving coarse stage's commands stopped)
        self._brake_cause = "loop"
        #: brakes because the strain gauges fell silent / read beyond fault_strain
        self.strain_brakes = 0
        self.strain_limit_brakes = 0
        #: a driving stage's commands silent for sensor_timeout (coarse: brake; fine: back to coarse)
        self.stage_silent_events = 0
        #: non-finite readings, per input (each is no reading)
        self.nonfinite = {"encoder": 0, "strain": 0}
        self._stage_fresh: dict[str, float | None] = {"coarse": None, "fine": None}
        self._stage_cmd = {"coarse": 0.0, "fine": 0.0}
        # counters
        self._cap_n = 0
        self._cap_lo = math.inf
        self._cap_hi = -math.inf
        self._lost_n = 0
        self._in_since: float | None = None
        self._out_n = 0
        self._psd_x = float("nan")
        self._psd_valid = False
        #: PSD readings "in range" without a finite position (each one treated as lost)
        self.psd_invalid = 0
        self._hub = float("nan")
        self._pending_cmd: tuple[str, Any] | None = None
        # the identification experiment (excite): armed until HOLD; its segments, the one running, where it began
        self._exc_armed = False
        self._exc_plan: Experiment | None = None
        self._exc_i = -1
        self._exc_seg: Segment | None = None
        self._exc_home = 0.0
        self._exc_u0 = 0.0
        self._exc_x0 = float("nan")
        self._stage_driving: str | None = None
        #: experiments run to their end / ended early (with why)
        self.experiments_done = 0
        self.experiments_aborted: list[str] = []

    # -- read-only state ---------------------------------------------------------
    @property
    def phase(self) -> Phase:
        return self._phase

    @property
    def active(self) -> str | None:
        """The stage whose command is sent from the next sample on: 'coarse', 'fine' or None."""
        if self._phase is Phase.COARSE:
            return "coarse"
        if self._phase in (Phase.FINE, Phase.HOLD):
            return "fine"
        if self._phase is Phase.EXCITE:
            return "fine" if self._exc_seg is not None and self._exc_seg.kind == "move" else None  # else the supervisor
        return None

    @property
    def handover_at(self) -> float | None:
        """Time of the latest hand-over to the fine stage, or None."""
        return self._handover_at

    @property
    def target_x(self) -> float:
        """The spot target on the PSD, m."""
        return self._target

    @property
    def target_angle(self) -> float:
        """The hub angle that puts the spot on target with straight beams, rad (first order)."""
        return self._target / self.rig.D

    @property
    def last_command(self) -> float:
        """The command returned by the latest :meth:`step`, V."""
        return self._u_last

    @property
    def fine_start_request(self) -> StageRequest | None:
        """The latest fine-stage start request not yet taken by :meth:`take_requests`."""
        for rq in reversed(self._requests):
            if rq.stage == "fine" and rq.action == "start":
                return rq
        return None

    def take_requests(self) -> list[StageRequest]:
        """The stage requests made since the last call, oldest first (and clears them)."""
        out, self._requests = self._requests, []
        return out

    def status(self) -> dict[str, Any]:
        """Phase, detail, time in phase, in_spec (from the PSD reading), and more; plain values."""
        t = self._t if self._t is not None else 0.0
        in_spec = bool(self._psd_valid and _finite(self._psd_x) and abs(self._psd_x - self._target) <= self.rig.fine_bound)
        return {
            "phase": self._phase.value,
            "detail": self._detail,
            "time_in_phase": max(0.0, t - self._since),
            "in_spec": in_spec,
            "active": self.active,
            "target_x": self._target,
            "psd_x": self._psd_x if self._psd_valid else None,
            "psd_valid": self._psd_valid,
            "handover_at": self._handover_at,
            "last_command": self._u_last,
            "fault_reason": self._fault_reason,
            "n_transitions": len(self.transitions),
            "excite": ("armed" if self._exc_armed else
                       f"{self._exc_i + 1}/{len(self._exc_plan)}" if self._exc_plan is not None else ""),
        }

    # -- commands -------------------------------------------------------------------
    def point(self, target_x: float) -> tuple[bool, str]:
        """Point the spot at ``target_x`` (m on the PSD).

        From IDLE or COARSE: the coarse stage is (re)started towards the new
        target (a slew in progress is retargeted). From FINE or HOLD with the
        spot on the PSD: the fine stage is restarted with the new target (it
        moves the spot itself; it falls back to COARSE if it cannot). Rejected
        in FAULT (reset it first) and for a target outside the hand-off circle
        (``capture_radius - handoff_margin``). Takes effect at the next
        :meth:`step`.
        """
        if self._phase is Phase.FAULT:
            return False, f"in fault ({self._fault_reason}): reset_fault() first"
        lim = self.rig.capture_radius - self.params["handoff_margin"]
        if not _finite(target_x) or abs(float(target_x)) > lim:
            return False, f"target_x {target_x!r} must be finite and within +/-{lim:g} m"
        self._pending_cmd = ("point", float(target_x))
        return True, f"pointing at x = {float(target_x):.6g} m"

    def excite(self) -> tuple[bool, str]:
        """Run the identification experiment (:mod:`hubbeam_ros.control.experiment`) once the spot is held.

        From HOLD it starts at the next :meth:`step`; from COARSE or FINE it is armed and starts when HOLD
        is reached (a point() or stop() disarms it). Rejected in IDLE, BRAKE, FAULT and EXCITE, and when the
        parameters would take the spot off the PSD or the command beyond the amplifier's limit.
        """
        if self._phase in (Phase.IDLE, Phase.BRAKE, Phase.FAULT, Phase.EXCITE):
            return False, (f"excite() needs the pointing running (phase {self._phase.value}): "
                           + ("reset_fault() and point() first" if self._phase is Phase.FAULT else
                              "wait for it to end" if self._phase is Phase.EXCITE else "point() first"))
        try:
            plan = self._plan(self._target)
        except ExcitationError as exc:
            return False, str(exc)
        self._exc_armed = True
        when = "now" if self._phase is Phase.HOLD else "once the spot is held (HOLD)"
        return True, (f"identification experiment armed, starts {when}: {plan.describe()} "
                      f"({len(plan)} segments, at most {plan.longest:.0f} s)")

    def _plan(self, home: float) -> Experiment:
        lim = self.rig.capture_radius - self.params["handoff_margin"]
        return Experiment(self.params, self.rig, home, target_limit=lim)

    def stop(self) -> tuple[bool, str]:
        """Stop pointing: IDLE, 0 V (at the next :meth:`step`). In FAULT the fault stays latched."""
        if self._phase is Phase.FAULT:
            return True, "fault latched: output is already 0 V; reset_fault() to clear"
        self._pending_cmd = ("stop", None)
        return True, "stopping: IDLE, 0 V"

    def reset_fault(self) -> tuple[bool, str]:
        """Clear a fault: FAULT -> IDLE (immediately). Rejected when not in FAULT."""
        if self._phase is not Phase.FAULT:
            return False, f"not in fault (phase {self._phase.value})"
        t = self._t if self._t is not None else 0.0
        reason = self._fault_reason
        self._fault_reason = ""
        self.recoveries = 0  # the operator has looked: a new run's allowance
        self._go(t, Phase.IDLE, f"fault reset (was: {reason})")
        self._reset_freshness(t)
        return True, "fault cleared: IDLE"

    # -- the sample -------------------------------------------------------------------
    def step(
        self,
        t: float,
        *,
        psd_valid: bool | None,
        psd_x: float | None,
        hub_angle: float | None,
        strain_a: float | None,
        strain_b: float | None,
        coarse_cmd: float | None,
        fine_cmd: float | None,
        fine_fallback: bool = False,
        coarse_done: bool | None = None,
    ) -> float:
        """One sample: decide the phase and return the command to send (V, on a DAC level).

        Parameters
        ----------
        t : float
            Sample time, s.
        psd_valid : bool or None
            PSD in range; None when no fresh PSD sample arrived this period.
        psd_x : float or None
            PSD x reading, m (NaN or None when not in range).
        hub_angle, strain_a, strain_b : float or None
            Encoder (rad) and gauge readings; None when no fresh sample arrived.
        coarse_cmd, fine_cmd : float or None
            The stages' commands for this sample, V; None when it did not
            arrive (the stage's last one is held; silent for sensor_timeout
            while it drives: see the phases).
        fine_fallback : bool
            The fine stage asks to hand back (its ``status()['fallback']``).
        coarse_done : bool or None
            The coarse stage's slew is over (:attr:`CoarseController.slew_done`);
            when given, the hand-off to FINE also waits for it (a short slew can
            look quiet to the sensors before its end). None: not checked.
        """
        t = float(t)
        if self._t is None:
            self._reset_freshness(t)
            self._first_t = t
        self._t = t
        p = self.params
        r = self.rig
        # --- a non-finite reading is no reading (one policy per input: the silence rules decide)
        if hub_angle is not None and not _finite(hub_angle):
            self.nonfinite["encoder"] += 1
            hub_angle = None
        if strain_a is not None and strain_b is not None and not (_finite(strain_a) and _finite(strain_b)):
            self.nonfinite["strain"] += 1
            strain_a = strain_b = None
        # --- the stages' commands: a lost one holds the stage's last
        for stage, cmd in (("coarse", coarse_cmd), ("fine", fine_cmd)):
            if cmd is not None:
                self._stage_fresh[stage] = t
                self._stage_cmd[stage] = float(cmd)
        coarse_cmd, fine_cmd = self._stage_cmd["coarse"], self._stage_cmd["fine"]
        # --- sensor bookkeeping
        if hub_angle is not None:
            self._fresh["encoder"] = t
            self._hub = float(hub_angle)
        if strain_a is not None and strain_b is not None:
            self._fresh["strain"] = t
        if psd_valid is not None:
            self._fresh["psd"] = t
            self._psd_valid = bool(psd_valid)
            self._psd_x = float(psd_x) if (psd_valid and psd_x is not None) else float("nan")
            if self._psd_valid and not _finite(self._psd_x):
                # one policy for the PSD, as the fine stage's: a reading that says "in range" but carries
                # no finite position is a lost reading (counted), ridden through, and only a spot lost
                # for lost_samples in a row sends the pointing back to coarse; it is not a fault
                self._psd_valid = False
                self.psd_invalid += 1
        self._loop_health(t, hub_angle)
        # --- operator commands
        # a coarse start needs the hub angle: a lost first encoder reading defers it to the next sample
        hub_known = _finite(self._hub)
        if (self._pending_cmd is not None and self._phase not in (Phase.FAULT, Phase.BRAKE)
                and (hub_known or self._pending_cmd[0] != "point")):
            cmd, arg = self._pending_cmd
            self._pending_cmd = None
            self._exc_armed = False  # an operator's point() or stop() disarms a pending experiment
            if self._phase is Phase.EXCITE:
                self._exc_end(t, f"{cmd}() from the operator", restore=False)
            if cmd == "point":
                self._target = arg
                if self._phase in (Phase.FINE, Phase.HOLD, Phase.EXCITE) and self._psd_valid:
                    self._go(t, Phase.FINE, f"point({arg:.6g})", restart=True)
                else:
                    self._go(t, Phase.COARSE, f"point({arg:.6g})")
            elif cmd == "stop" and self._phase is not Phase.IDLE:
                self._go(t, Phase.IDLE, "stop()")
        elif self._pending_cmd is not None and self._phase in (Phase.FAULT, Phase.BRAKE):
            self._pending_cmd = None
        if not self._started and hub_known:
            self._started = True
            if p["autostart"] and self._phase is Phase.IDLE:
                self._go(t, Phase.COARSE, "autostart")
        # --- one policy per input when it falls silent (sensor_timeout): the encoder -> FAULT (below; the
        # brake needs it), the gauges -> BRAKE on the encoder, the PSD -> the spot is not seen
        silent = self._silent(t)
        if "psd" in silent:
            self._psd_valid = False
        # --- faults (every phase but FAULT)
        degraded = self._degraded(t)
        if self._phase is not Phase.FAULT:
            why = self._fault_check(t, hub_angle, strain_a, strain_b, coarse_cmd, fine_cmd)
            # every input late together is the loop, not a silent sensor: brake rather than coast at 0 V
            slow_loop = why.startswith("sensor timeout") and (degraded or self._phase is Phase.BRAKE)
            if why and not slow_loop:
                self._fault_reason = why
                self._go(t, Phase.FAULT, why)
        # --- the loop cannot keep its rate, or the gauges are silent: bring the rig to rest
        if self._phase in _POINTING and degraded:
            self._brake_cause = "loop"
            self._go(t, Phase.BRAKE, f"the loop keeps {self.loop_rate:.0f} Hz of {1.0 / self.rig.dt:.0f} Hz over "
                                     f"{p['loop_window']:g} s: braking the hub to rest")
        elif self._phase in _POINTING and "strain" in silent:
            self._brake_cause = "strain"
            self.strain_brakes += 1
            self._go(t, Phase.BRAKE, f"no strain sample for {silent['strain']:.3f} s: braking the hub to rest "
                                     f"on the encoder")
        elif self._phase in _POINTING and strain_a is not None and \
                max(abs(float(strain_a)), abs(float(strain_b))) > p["fault_strain"]:
            st = max(abs(float(strain_a)), abs(float(strain_b)))
            self._brake_cause = "strain_limit"
            self.strain_limit_brakes += 1
            self._go(t, Phase.BRAKE, f"strain {st * 1e6:.1f} microstrain beyond the limit "
                                     f"{p['fault_strain'] * 1e6:.1f}: braking the hub to rest")
        elif self._phase is Phase.COARSE and self._stage_silent(t, "coarse"):
            self._brake_cause = "coarse_silent"
            self.stage_silent_events += 1
            self._go(t, Phase.BRAKE, f"no coarse command for {t - self._stage_fresh['coarse']:.3f} s: "
                                     f"braking the hub to rest")
        elif (self._phase in (Phase.FINE, Phase.HOLD) or self.active == "fine") and self._stage_silent(t, "fine"):
            self.stage_silent_events += 1
            self._go(t, Phase.COARSE, f"no fine command for {t - self._stage_fresh['fine']:.3f} s: "
                                      f"the coarse stage takes over")
        # --- phase logic
        ph = self._phase
        if ph is not Phase.EXCITE and self._exc_plan is not None:
            self._exc_end(t, f"left for {ph.value}", restore=False)  # a brake, a fault, a stage gone silent
        if ph is Phase.COARSE:
            self._coarse_logic(t, strain_a, strain_b, coarse_done)
        elif ph in (Phase.FINE, Phase.HOLD):
            self._fine_logic(t, fine_fallback)
        elif ph is Phase.EXCITE:
            self._excite_logic(t, fine_fallback)
        if self._exc_armed and self._phase is Phase.HOLD:
            self._exc_start(t)
        # --- the command
        entered = bool(self.transitions) and self.transitions[-1][0] == t
        if self._phase in (Phase.IDLE, Phase.FAULT):
            u = 0.0
        elif self._phase is Phase.BRAKE:
            u = self._brake(t)
        elif entered:
            u = self._u_last  # the new stage drives from the next sample
        elif self._phase is Phase.COARSE:
            u = float(coarse_cmd)
        elif self._phase is Phase.EXCITE and self._exc_seg is not None and self._exc_seg.kind != "move":
            u = self._exc_seg.command(t - self._since, self._exc_u0)
        else:
            u = float(fine_cmd)
        u = float(self._dac(u)) if math.isfinite(u) else 0.0
        self._u_last = u
        return u

    # -- internals ---------------------------------------------------------------------------
    def _loop_health(self, t: float, hub_angle: Any) -> None:
        w = self.params["loop_window"]
        st = self._steps
        st.append(t)
        while st and st[0] <= t - w:
            st.popleft()
        self.loop_rate = len(st) / w
        if hub_angle is not None and _finite(hub_angle):
            h = self._enc_hist
            h.append((t, float(hub_angle)))
            while len(h) > 2 and h[1][0] <= t - 0.05:
                h.popleft()

    def _degraded(self, t: float) -> bool:
        """Fewer samples than ``loop_min_rate`` of the nominal over a whole window since the run began."""
        p = self.params
        if p["loop_min_rate"] <= 0 or t - self._first_t < p["loop_window"]:
            return False
        return self.loop_rate < p["loop_min_rate"] / self.rig.dt

    def hub_rate_estimate(self) -> float:
        """Hub rate from the encoder over the last >= 20 ms (rad/s), NaN with too little history."""
        h = self._enc_hist
        if len(h) < 2 or h[-1][0] - h[0][0] < 0.02 - 1e-9:
            return float("nan")
        return (h[-1][1] - h[0][1]) / (h[-1][0] - h[0][0])

    def _brake(self, t: float) -> float:
        p = self.params
        last_enc = self._fresh["encoder"]
        if last_enc is None or t - last_enc > 10 * p["sensor_timeout"]:
            # braking needs the encoder: without it, 0 V (back EMF still damps the hub)
            why = f"braking without encoder samples for {t - (last_enc or t):.3f} s: 0 V"
            self._fault_reason = why
            self._go(t, Phase.FAULT, why)
            return 0.0
        w = self.hub_rate_estimate()
        if not _finite(w):
            return 0.0
        if abs(w) < p["brake_rest_rate"]:
            if self._rest_since is None:
                self._rest_since = t
            at_rest = t - self._rest_since
            if at_rest >= p["brake_rest_time"]:
                healthy = (self.loop_rate >= p["loop_recover_rate"] / self.rig.dt and not self._degraded(t)
                           and "strain" not in self._silent(t) and not self._stage_silent(t, "coarse"))
                if healthy and self.recoveries < p["loop_recoveries"]:
                    # the loop keeps its rate again: point again from rest, as a new point() would
                    self.recoveries += 1
                    self._rest_since = None
                    back = {"loop": f"the loop keeps {self.loop_rate:.0f} Hz again",
                            "strain": "the strain gauges are back",
                            "strain_limit": "the hub at rest after the strain limit",
                            "coarse_silent": "the coarse stage answers again"}[self._brake_cause]
                    self._go(t, Phase.COARSE, f"{back}: pointing again from rest "
                                              f"(recovery {self.recoveries} of {p['loop_recoveries']})")
                    return 0.0
                if not healthy and at_rest < p["brake_rest_time"] + p["loop_recover_timeout"] and \
                        self.recoveries < p["loop_recoveries"]:
                    self._detail = (f"at rest, waiting for the loop to recover ({self.loop_rate:.0f} Hz)"
                                    if self._brake_cause == "loop" else f"at rest, waiting ({self._brake_cause})")
                else:
                    cause = {"loop": f"the loop fell to {self.loop_rate:.0f} Hz",
                             "strain": "the strain gauges fell silent",
                             "strain_limit": "the strain went beyond its limit",
                             "coarse_silent": "the coarse stage fell silent"}[self._brake_cause]
                    why = (f"brought to rest after {cause}"
                           + (f" ({self.recoveries} recoveries already)" if self.recoveries else "")
                           + "; reset_fault() to go on")
                    self._fault_reason = why
                    self._go(t, Phase.FAULT, why)
                    return 0.0
        else:
            self._rest_since = None
        lim = p["brake_max_voltage"]
        return max(-lim, min(lim, -p["brake_gain"] * w))

    def _reset_freshness(self, t: float) -> None:
        for k in self._fresh:
            self._fresh[k] = t
        for k in self._stage_fresh:
            self._stage_fresh[k] = t

    def _too_old(self, t: float, last: float | None) -> bool:
        """Nothing fresh for more than ``sensor_timeout`` since ``last`` (None: nothing expected yet)."""
        return last is not None and t - last > self.params["sensor_timeout"] + 1e-9

    def _stage_silent(self, t: float, stage: str) -> bool:
        return self._too_old(t, self._stage_fresh[stage])

    def _silent(self, t: float) -> dict[str, float]:
        """Inputs with no fresh sample for more than ``sensor_timeout``: name -> seconds since the last."""
        return {name: t - last for name, last in self._fresh.items() if self._too_old(t, last)}

    def _fault_check(self, t, hub_angle, strain_a, strain_b, coarse_cmd, fine_cmd) -> str:
        p = self.params
        last = self._fresh["encoder"]
        if self._too_old(t, last):
            return f"sensor timeout: no encoder sample for {t - last:.3f} s"
        if hub_angle is not None and abs(float(hub_angle)) > p["fault_hub_travel"]:
            return f"hub angle {float(hub_angle):.4f} rad beyond the travel limit {p['fault_hub_travel']:g} rad"
        act = self.active
        if act == "coarse" and not _finite(coarse_cmd):
            return "non-finite coarse command"
        if act == "fine" and not _finite(fine_cmd):
            return "non-finite fine command"
        if self._phase is Phase.COARSE and p["coarse_timeout"] > 0 and t - self._since > p["coarse_timeout"]:
            return f"coarse stage did not hand off within {p['coarse_timeout']:g} s"
        return ""

    def _coarse_logic(self, t: float, strain_a, strain_b, coarse_done) -> None:
        p = self.params
        r = self.rig
        ok = self._psd_valid and _finite(self._psd_x) and abs(self._psd_x) <= r.capture_radius - p["handoff_margin"]
        if coarse_done is not None and not coarse_done:
            ok = False
        if ok and strain_a is not None and strain_b is not None:
            ok = max(abs(float(strain_a)), abs(float(strain_b))) <= p["handoff_max_strain"]
        if ok and _finite(self._hub):
            lo, hi = min(self._cap_lo, self._hub), max(self._cap_hi, self._hub)
            if hi - lo > p["handoff_max_hub_motion"]:
                # the hub is still moving: the window restarts here
                self._cap_n, lo, hi = 0, self._hub, self._hub
            self._cap_lo, self._cap_hi = lo, hi
        if ok:
            self._cap_n += 1
            n = self._cap_n
            self._detail = f"spot captured, settling ({n}/{p['handoff_samples']})"
            if n >= p["handoff_samples"] and self._stage_silent(t, "fine"):
                # no hand-over to a fine stage that does not answer (killed, hung): the coarse stage holds
                self._detail = f"spot captured, but no fine command for {t - self._stage_fresh['fine']:.3f} s"
            elif n >= p["handoff_samples"]:
                self._handover_at = t
                self._go(t, Phase.FINE, f"spot within {(r.capture_radius - p['handoff_margin']) * 1e3:.1f} mm and rig quiet for {n} samples")
        else:
            self._cap_n = 0
            self._cap_lo, self._cap_hi = math.inf, -math.inf
            self._detail = "slewing: spot not yet captured" if not self._psd_valid else "spot on the PSD, waiting for the rig to settle"

    def _fine_logic(self, t: float, fine_fallback: bool) -> None:
        p = self.params
        r = self.rig
        if self._psd_valid and _finite(self._psd_x):
            self._lost_n = 0
        else:
            self._lost_n += 1
        if self._lost_n >= p["lost_samples"]:
            self._go(t, Phase.COARSE, f"spot lost for {self._lost_n} samples")
            return
        if fine_fallback:
            self._go(t, Phase.COARSE, "fine stage fell back")
            return
        inside = self._psd_valid and abs(self._psd_x - self._target) <= r.fine_bound
        if self._phase is Phase.FINE:
            if inside:
                if self._in_since is None:
                    self._in_since = t
                if t - self._in_since >= p["hold_settle_time"] - 1e-9:
                    self._go(t, Phase.HOLD, f"within {r.fine_bound * 1e6:.0f} um for {t - self._in_since:.2f} s")
                    return
                self._detail = f"within bound for {t - self._in_since:.2f} s"
            else:
                self._in_since = None
                self._detail = "fine pointing" if self._psd_valid else f"spot lost ({self._lost_n} samples)"
        else:  # HOLD
            if inside:
                self._out_n = 0
                self._detail = "holding in spec"
            else:
                self._out_n += 1
                self._detail = f"outside the bound ({self._out_n}/{p['hold_exit_samples']})"
                if self._out_n >= p["hold_exit_samples"]:
                    self._go(t, Phase.FINE, f"outside {r.fine_bound * 1e6:.0f} um for {self._out_n} samples")

    # -- the identification experiment ----------------------------------------------------
    def _exc_start(self, t: float) -> None:
        self._exc_armed = False
        try:
            plan = self._plan(self._target)
        except ExcitationError as exc:  # the parameters changed since excite() was accepted
            self.experiments_aborted.append(str(exc))
            self._detail = f"excite not started: {exc}"
            return
        self._exc_plan, self._exc_home, self._exc_x0 = plan, self._target, float("nan")
        self._exc_i = -1
        self._exc_next(t)

    def _exc_next(self, t: float) -> None:
        """Start the next segment (a transition EXCITE -> EXCITE), or end the experiment after the last."""
        self._exc_i += 1
        if self._exc_i >= len(self._exc_plan):
            self.experiments_done += 1
            self._exc_end(t, f"excite: done ({len(self._exc_plan)} segments)", restore=True)
            return
        seg = self._exc_seg = self._exc_plan.segment(self._exc_i)
        label = f"excite: {seg.describe()} ({self._exc_i + 1}/{len(self._exc_plan)})"
        if seg.kind in ("unload", "probe"):
            self._exc_u0 = self._u_last  # what the unload starts from
            if seg.kind == "unload" or not _finite(self._exc_x0):
                self._exc_x0 = self._psd_x  # the guard's reference: where the spot was held
        else:
            self._target = seg.target_x
        self._go(t, Phase.EXCITE, label, restart=True)  # a move restarts the fine stage; a probe stops it

    def _exc_end(self, t: float, why: str, *, restore: bool) -> None:
        """End the experiment: back to the target it began at; ``restore``: hand over to the fine stage."""
        done = why.startswith("excite: done")
        if not done:
            self.experiments_aborted.append(why)
        self._exc_plan, self._exc_i, self._exc_seg = None, -1, None
        self._target = self._exc_home
        if not restore:
            return
        # after the last move the fine stage already drives to the home target: no restart
        self._go(t, Phase.FINE, why, restart=not done or self._stage_driving != "fine")

    def _excite_logic(self, t: float, fine_fallback: bool) -> None:
        p = self.params
        seg = self._exc_seg
        if seg is None:
            return
        if self._psd_valid and _finite(self._psd_x):
            self._lost_n = 0
        else:
            self._lost_n += 1
        if self._lost_n >= p["lost_samples"] or (seg.kind == "move" and fine_fallback):
            why = f"spot lost for {self._lost_n} samples" if self._lost_n >= p["lost_samples"] else "fine stage fell back"
            self._exc_end(t, f"excite aborted: {why}", restore=False)
            self._go(t, Phase.COARSE, f"excite aborted: {why}")
            return
        elapsed = t - self._since
        if seg.kind != "move":
            if self._psd_valid and _finite(self._exc_x0) and abs(self._psd_x - self._exc_x0) > p["excite_guard"]:
                self._exc_end(t, f"excite aborted: the spot moved {abs(self._psd_x - self._exc_x0) * 1e3:.2f} mm "
                                 f"during the {seg.kind} (the hub slipped)", restore=True)
                return
            if elapsed >= seg.duration - 1e-9:
                self._exc_next(t)
            return
        inside = self._psd_valid and abs(self._psd_x - self._target) <= self.rig.fine_bound
        if inside:
            if self._in_since is None:
                self._in_since = t
        else:
            self._in_since = None
        held = self._in_since is not None and t - self._in_since >= p["excite_settle_time"] - 1e-9
        if held:
            self._exc_plan.observe(seg, self._psd_x, self._hub)  # a rest: the bisections follow it
        if held or elapsed >= seg.duration - 1e-9:
            self._exc_next(t)

    def _go(self, t: float, new: Phase, reason: str, *, restart: bool = False) -> None:
        old = self._phase
        if new is old and new is not Phase.COARSE and not restart:
            return
        self.transitions.append((t, old, new, reason))
        self._phase = new
        self._since = t
        self._detail = reason
        self._cap_n = 0
        self._cap_lo, self._cap_hi = math.inf, -math.inf
        self._lost_n = 0
        self._out_n = 0
        self._in_since = None
        old_stage = self._stage_driving
        new_stage = self.active
        self._stage_driving = new_stage
        if old_stage == new_stage and new is not Phase.COARSE and not restart:
            return  # FINE <-> HOLD: the fine stage keeps driving
        hub = self._hub
        if old_stage is not None and old_stage != new_stage:
            self._request(StageRequest("stop", old_stage, t, reason, hub_angle=hub))
        if new_stage == "coarse":
            self._request(
                StageRequest("start", "coarse", t, reason, hub_angle=hub, u_applied=self._u_last, target_x=self._target, target_angle=self.target_angle)
            )
        elif new_stage == "fine":
            self._request(StageRequest("start", "fine", t, reason, hub_angle=hub, u_applied=self._u_last, target_x=self._target))

    def _request(self, rq: StageRequest) -> None:
        self._requests.append(rq)
        if self._on_request is not None:
            self._on_request(rq)
