"""The fine stage: PSD-only pointing to micro-radians on a hub that sticks.

Once the coarse stage has brought the spot onto the PSD, the fine stage holds
it within the specification (``rig.fine_bound``, 50 um) using the PSD alone;
the encoder only detects a slip or a runaway. Two plants meet here
(CONTROL-NOTES): a hub *stuck* on its presliding spring, whose
voltage-to-spot gain ``G0 = D (K_t/R) / k_p`` is static and varies fourteen-fold
with the spring's stiffness, and a hub that *slides*, a double integrator with
back-EMF and friction damping. A gain right for one runs away on the other,
so the stage first finds out which plant it has, then uses a controller made
for it.

Modes (:attr:`FineController.mode`)
-----------------------------------
``probe``
    Right after hand-over (bumpless: the command ramps from the applied one to
    zero over ``handover_ramp``). A quiet interval, then a probe step of
    ``probe_voltage`` (a fifth of the sliding friction level) towards the
    target, held for ``probe_periods`` of the stuck beam's 1 Hz period, then
    released (a whole period would cancel the step's ringing at release; a
    shorter step saves time, and the first pair cancels the ringing it
    leaves). A free hub
    moves encoder counts within a tenth of a second (-> ``free``); a stuck hub
    moves a fraction of a count, and the rest spot with the probe on and off
    gives the hub's rest position and the stuck gain ``G0``, hence the
    presliding stiffness ``k_p``: the hold LQG is then designed for it.
    *Rest positions* are least-squares fits over a window of PSD samples of a
    constant plus the stuck beam's 1.0 and 6.8 Hz modes (known frequency and
    damping): over one full period that is the mean over one ringing period
    of CONTROL-NOTES; the fit also gives the ringing's phasors, and allows a
    shorter window (``rest_window_periods``).
``step``
    Controlled micro-slips. A pulse of ``pulse_width`` (2 ms, 0.5 to 8 V)
    slips the hub by 1 to a few hundred urad, nearly independently of the
    friction at rest: the slip is set by the impulse and the sliding Coulomb
    level, ``~ (K_t/R a w)^2 / (2 J coulomb)``. Sizes come from a
    slip-per-pulse table computed from the model (:func:`slip_table`) and
    corrected online by every measured slip. Pulses come in a *pair* half a
    1 Hz period apart, so that the second cancels the ringing of the first;
    for a large slip each pulse of the pair is itself split in two, half a
    6.8 Hz period apart (the two shapers convolved), cancelling that mode as
    well. The pair's two sizes and its firing phase are chosen so that it
    also cancels the 1 Hz ringing measured in the last rest window (two
    slips, two conditions: total slip, zero ringing phasor). Slips are kept
    small enough that their ringing keeps the spot on the PSD. After each
    pair the rest position is measured again, until it is within
    ``land_tolerance`` (at most ``land_fraction`` of the hold range).
``hold``
    The stuck-hub LQG on the presliding-spring model at the identified
    stiffness, with integral action on the PSD reading, a command roll-off,
    and in its Kalman filter an output-offset state (the rest position) and a
    disturbance on the 1 Hz beam mode (slips and bumps ring the beam without
    passing through the motor), so that the regulator damps the ringing;
    it starts from the last rest fit's state. Its command is clamped
    below the sliding friction level (``hold_clamp_fraction`` of the
    Coulomb torque), so holding never breaks the hub loose. If it sits on
    its clamp with the spot off target, the command is unloaded in two
    ringing-neutral half steps and the stage goes back to ``step``; if the
    hub slips (encoder, or the spot runs off), likewise.
``free``
    A rig that does not stick: a slow LQG (integral action, roll-off on the
    command, slow Kalman filter) on the nominal free-hub model with the
    nominal friction law's low-speed slope ``coulomb / tanh_velocity``.
    The estimator is slow (``free_input_noise``): the loop then has a single
    crossover near 0.27 Hz and stays below unit gain through the 1.4 to 7 Hz
    band, with a disk margin ``min |1 + L|`` of about 0.6 (gain margin
    > 7.5 dB, phase margin 45 deg) on the 2- and 5-mode models, on a
    one-mode Rayleigh-Ritz plant, and with +/-10 % beam stiffness or
    +/-20 % tip mass (:meth:`LqgDesign.loop_response`). A faster estimator
    (2.7 Hz) gave |L| > 1 at 3 to 5 Hz, a loop that was stable only through
    the phase of the 6.9 Hz hub-turning mode, and oscillated at 3.8 Hz on
    the Ritz plant and on +/-10 % stiffness.
``fallback``
    The spot left the PSD or the hub ran away: zero command; the supervisor
    should hand back to the coarse stage (``status()['fallback']``). If the
    spot stays valid for ``recover_time`` the stage restarts by itself.

With ``design_model: nominal`` the stage is what a designer holding only
the nominal (free-hub, tanh-friction) model would build: the same free LQG,
used from hand-over on, with the same fall-back; no probe, no micro-steps.

Commands pass through a first-order noise shaper onto the DAC's levels
(``dac_noise_shaping``): the mean command is then exact to far below one
LSB, which matters on a free hub where one LSB drives the spot at mm/s.

Use::

    f = FineController(rig)                        # values from config/fine_controller.yaml
    f.start(t, u_applied, hub_angle)               # at hand-over
    u = f.step(t, psd_x, psd_valid, hub_angle)     # every sample, 1 kHz
    f.track(u_applied)                             # optional: what was really sent
"""

from __future__ import annotations

import cmath
import json
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
import scipy.linalg as sla

from ..parameters import ParamSpec, check_params, node_defaults
from ..rig.friction import SpringStiction
from ..rig.model import HubBeamModel, LinearModel
from ..rig.params import Rig, load_rig
from ..rig.plant import HubBeamPlant, simulate

__all__ = [
    "FineController",
    "FineControllerError",
    "LqgDesign",
    "SlipTable",
    "PARAMS",
    "NODE_NAME",
    "MODES",
    "symmetric_spot_model",
    "design_hold",
    "design_free",
    "slip_table",
]

#: The ROS node (and parameter file ``config/fine_controller.yaml``) of this component.
NODE_NAME = "fine_controller"

#: Values of :attr:`FineController.mode`.
MODES = ("idle", "probe", "step", "hold", "free", "fallback")

#: The fine controller's tunables; their values live in ``config/fine_controller.yaml``.
PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("design_model", "str", "Design model: 'spring' (stuck hub on its presliding spring, with probe, micro-steps and hold) or 'nominal' (free hub, nominal friction law, one LQG)", read_only=True),
    ParamSpec("design_modes", "int", "Cantilever modes per beam in the design models", 1, 4, read_only=True),
    ParamSpec("target_x", "float", "Spot target on the PSD (x)", -0.01, 0.01, unit="m"),
    ParamSpec("dac_noise_shaping", "bool", "Shape the command onto DAC levels with first-order error feedback (mean exact below one LSB)"),
    # probe
    ParamSpec("handover_ramp", "float", "Ramp from the applied command at hand-over (or at a change of controller) to the new controller's command (to zero for the probe)", 0.001, 1.0, unit="s"),
    ParamSpec("probe_quiet", "float", "Quiet rest window (zero command) before the probe staircase: the reference rest", 0.2, 2.0, unit="s"),
    ParamSpec("probe_voltage", "float", "Probe staircase step per level (well below the sliding friction level)", 0.01, 1.0, unit="V"),
    ParamSpec("probe_periods", "float", "Probe level duration in stuck-beam 1 Hz periods", 0.3, 3.0),
    ParamSpec("probe_response_min", "float", "Rest change a probe level must make to count as a response (the staircase stops after two)", 1e-7, 1e-3, unit="m"),
    ParamSpec("probe_voltage_max", "float", "Highest probe level: no response up to it falls back (a dead band beyond it)", 0.05, 2.0, unit="V"),
    ParamSpec("deadzone_margin", "float", "The dead band compensated is the identified one less this (the probe's hysteresis over-estimates it; an over-compensation is a relay)", 0.0, 0.5, unit="V"),
    ParamSpec("probe_free_threshold", "float", "Spot excursion from the probe's start that marks a free hub (a back-up: the encoder usually tells first)", 1e-4, 2e-2, unit="m"),
    ParamSpec("stiffness_limits", "float_array", "Identified stiffness clipped to [lo, hi] times the datasheet range", 0.01, 100.0),
    # rest measurement
    ParamSpec("rest_settle", "float", "Wait after a command change or slip before a rest window", 0.0, 1.0, unit="s"),
    ParamSpec("rest_window_periods", "float", "Rest window length in stuck-beam 1 Hz periods", 0.3, 5.0),
    ParamSpec("rest_min_valid", "float", "Fraction of valid PSD samples a rest window needs", 0.1, 1.0),
    ParamSpec("rest_min_samples", "int", "Valid PSD samples a rest window needs at least (the fit has 5 unknowns)", 5, 10000),
    # micro-steps
    ParamSpec("pulse_width", "float", "Micro-step pulse width", 0.001, 0.02, unit="s"),
    ParamSpec("pulse_voltage_range", "float_array", "Micro-step pulse amplitude [min, max]", 0.05, 10.0, unit="V"),
    ParamSpec("table_presliding_fraction", "float", "Slip table model: presliding angle as a fraction of the nominal (a nearly rigid stick)", 1e-4, 1.0),
    ParamSpec("slip_adapt_gain", "float", "Exponent of the online slip-table correction per measured pair (0 = none, 1 = full)", 0.0, 1.0),
    ParamSpec("slip_correction_limits", "float_array", "Slip-table correction factor limits [lo, hi]", 0.05, 20.0),
    ParamSpec("slip_ratio_limit", "float", "A pair's measured/predicted slip ratio is clipped to [1/this, this] before it adapts the table", 1.0, 100.0),
    ParamSpec("slip_adapt_min", "float", "A pair adapts the slip table only when its predicted slip is at least this many smallest slips", 0.0, 100.0),
    ParamSpec("split_slips_above", "float", "A total slip beyond this many smallest slips is split into sub-pulses tau2 apart (cancels the 6.8 Hz ringing)", 1.0, 100.0),
    ParamSpec("step_lost_periods", "float", "Micro-stepping: spot invalid for this many stuck-beam periods falls back", 0.1, 20.0),
    ParamSpec("ring_tolerance", "float", "1 Hz ringing amplitude below which a pair ignores it", 0.0, 1e-3, unit="m"),
    ParamSpec("ring_hold_tolerance", "float", "1 Hz ringing amplitude the hold LQG is left to damp (no pair fired for it alone)", 0.0, 1e-3, unit="m"),
    ParamSpec("pair_shrink", "float", "A pair must leave at most this share of what it was fired for (the rest error, or the ringing alone); else the hold LQG takes over where it can reach", 0.05, 2.0),
    ParamSpec("pulse_slip_max", "float", "Largest slip asked of one pulse (larger moves take more pairs; a big slip's neighbour slips less alike)", 1e-7, 1e-2, unit="rad"),
    ParamSpec("land_tolerance", "float", "Rest error accepted for holding, at most", 1e-6, 5e-4, unit="m"),
    ParamSpec("land_fraction", "float", "Rest error accepted for holding, as a fraction of the hold range G0 * clamp", 0.01, 1.0),
    ParamSpec("edge_margin", "float", "Slips are sized so that their ringing keeps the spot this far inside the PSD's range", 0.0, 5e-3, unit="m"),
    ParamSpec("max_pairs", "int", "Micro-step pairs before the stage re-probes", 1, 100),
    # hold LQG (stuck hub on its presliding spring)
    ParamSpec("hold_clamp_fraction", "float", "Hold command limit as a fraction of the Coulomb level (coulomb / motor gain)", 0.05, 0.99),
    ParamSpec("hold_spot_tol", "float", "Hold LQR: spot error that costs as much as hold_volt_tol", 1e-7, 1e-2, unit="m"),
    ParamSpec("hold_volt_tol", "float", "Hold LQR: command that costs one unit", 1e-4, 10.0, unit="V"),
    ParamSpec("hold_integral_hz", "float", "Hold LQR: weight of the PSD integral, as a corner frequency", 0.0, 5.0, unit="Hz"),
    ParamSpec("hold_rolloff_hz", "float", "Hold command roll-off corner", 0.1, 100.0, unit="Hz"),
    ParamSpec("hold_rolloff_order", "int", "Hold command roll-off order (first-order sections)", 0, 3),
    ParamSpec("hold_input_noise", "float", "Hold Kalman filter: input (voltage) process noise RMS per sample", 1e-6, 1.0, unit="V"),
    ParamSpec("hold_beam_noise", "float", "Hold Kalman filter: beam modal-velocity disturbance per sample, in spot rate (slips and bumps ring the beams)", 0.0, 1.0, unit="m/s"),
    ParamSpec("hold_offset_noise", "float", "Hold Kalman filter: rest-offset random walk per sample", 1e-12, 1e-4, unit="m"),
    ParamSpec("hold_runoff", "float", "Hold: filtered spot error that means the hub slipped", 1e-5, 5e-3, unit="m"),
    ParamSpec("hold_error_filter", "float", "Hold: time constant of the spot-error filter that detects a run-off", 0.001, 10.0, unit="s"),
    ParamSpec("hold_clamp_share", "float", "Hold: the command counts as on the clamp beyond this share of it (averaged over a ringing period)", 0.1, 1.0),
    ParamSpec("hold_clamp_time", "float", "Hold: time on the clamp, spot off target, before re-stepping", 0.05, 30.0, unit="s"),
    # free-hub LQG (nominal model)
    ParamSpec("free_spot_tol", "float", "Free LQR: spot error that costs as much as free_volt_tol", 1e-7, 1e-1, unit="m"),
    ParamSpec("free_volt_tol", "float", "Free LQR: command that costs one unit", 1e-5, 10.0, unit="V"),
    ParamSpec("free_integral_hz", "float", "Free LQR: weight of the PSD integral, as a corner frequency", 0.0, 5.0, unit="Hz"),
    ParamSpec("free_rolloff_hz", "float", "Free command roll-off corner", 0.1, 100.0, unit="Hz"),
    ParamSpec("free_rolloff_order", "int", "Free command roll-off order (first-order sections)", 0, 3),
    ParamSpec("free_input_noise", "float", "Free Kalman filter: input (voltage) process noise RMS per sample", 1e-7, 1.0, unit="V"),
    ParamSpec("free_volt_limit", "float", "Free LQG command limit", 0.01, 10.0, unit="V"),
    # fall-back and supervision
    ParamSpec("slip_counts", "int", "Encoder counts of hub motion that mean a stuck hub moved (a slip while holding, a free hub under the probe, a hub still sliding in a rest window)", 1, 1000),
    ParamSpec("runaway_counts", "int", "Encoder counts of hub motion that mean a runaway of the free hub", 1, 100000),
    ParamSpec("lost_time", "float", "PSD invalid this long while it is needed: fall back", 0.001, 5.0, unit="s"),
    ParamSpec("recover_time", "float", "In fall-back, PSD valid this long: restart the fine stage", 0.01, 60.0, unit="s"),
)


class FineControllerError(RuntimeError):
    """The fine controller was used out of order or given an impossible design."""


# ---------------------------------------------------------------------------------
# design models and LQG designs
# ---------------------------------------------------------------------------------
def symmetric_spot_model(lm: LinearModel, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The hub-turning (``q_A = q_B``) part of a linear model, voltage to spot, ZOH at ``dt``.

    The antisymmetric modes (beams bending oppositely) are not controllable
    from the motor; the symmetric subspace is invariant, so projecting the
    exact ZOH model (``lm.dss(dt)``) onto it is exact.

    Returns
    -------
    A : ndarray, (2(1+n), 2(1+n))
    B : ndarray, (2(1+n), 1)   voltage input
    C : ndarray, (1, 2(1+n))   spot x output, m
    """
    nd = lm.ndof
    n = (nd - 1) // 2
    Tq = np.zeros((nd, 1 + n))
    Tq[0, 0] = 1.0
    Tq[1 : 1 + n, 1:] = np.eye(n)
    Tq[1 + n :, 1:] = np.eye(n)
    T = sla.block_diag(Tq, Tq)
    Ti = np.linalg.pinv(T)
    Ad, Bd = lm.discretize(dt)  # the matrices of lm.dss(dt), without importing python-control
    A = Ti @ Ad @ T
    if not np.allclose(Ad @ T, T @ A, atol=1e-9):  # pragma: no cover - physics guard
        raise FineControllerError("symmetric subspace is not invariant: beams A and B differ")
    B = Ti @ Bd[:, :1]
    C = np.asarray(lm.C)[3:4] @ T
    return A, B, C


def _rolloff(hz: float, order: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A cascade of ``order`` unity-gain first-order low-passes (exact ZOH at ``dt``)."""
    if order == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0))
    a = math.exp(-2.0 * math.pi * hz * dt)
    Af = np.zeros((order, order))
    Bf = np.zeros((order, 1))
    for i in range(order):
        Af[i, i] = a
        if i == 0:
            Bf[0, 0] = 1.0 - a
        else:
            Af[i, i - 1] = 1.0 - a
    Cf = np.zeros((1, order))
    Cf[0, -1] = 1.0
    return Af, Bf, Cf


@dataclass
class LqgDesign:
    """An LQG for the spot, with integral action on the PSD reading and a command roll-off.

    Plant (reduced, discrete): ``x+ = A x + B uf``, ``y = C x (+ d)``; roll-off
    ``xf+ = Af xf + Bf v``, ``uf = Cf xf``; integrator ``xi+ = xi + dt (y - r)``.
    Regulator ``v = -K [x; xf; xi]`` (``control.dlqr`` on the augmented
    system). Kalman filter (``control.dlqe``) on ``[x; d]`` (``d`` an output
    offset random walk, when ``offset``), used in current-estimate form with
    gain ``M``.
    """

    name: str
    dt: float
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Af: np.ndarray
    Bf: np.ndarray
    Cf: np.ndarray
    K: np.ndarray
    Ae: np.ndarray
    Be: np.ndarray
    Ce: np.ndarray
    M: np.ndarray
    offset: bool
    regulator_poles: np.ndarray
    estimator_poles: np.ndarray
    k_spring: float | None = None
    modes: list = field(default_factory=list)  # [(lambda_c, v, Cv)] of the lowest oscillatory modes

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def nf(self) -> int:
        return self.Af.shape[0]

    def steady_state(self, u: float) -> np.ndarray:
        """Plant state at rest under a constant command ``u`` (requires a stable plant)."""
        return np.linalg.solve(np.eye(self.n) - self.A, self.B[:, 0] * u)

    def closed_loop_poles(self, plant: LinearModel) -> np.ndarray:
        """z-plane poles of this LQG in loop with a full linear plant (voltage -> spot, ZOH).

        ``plant`` may have more modes than the design model (the stand-in's
        5 per beam) and another hub condition or stiffness: this is the
        robustness check.
        """
        d = plant.dss(self.dt)
        Ap, Bp, Cp = np.asarray(d.A), np.asarray(d.B)[:, :1], np.asarray(d.C)[3:4]
        npl, n, nf, ne = Ap.shape[0], self.n, self.nf, self.Ae.shape[0]
        Kx = np.hstack([self.K[:, :n], np.zeros((1, ne - n))])
        Kf = self.K[:, n : n + nf]
        Ki = self.K[:, n + nf :]
        Z = np.zeros
        I = np.eye(ne)
        xcur = np.hstack([self.M @ Cp, I - self.M @ self.Ce, Z((ne, nf)), Z((ne, 1))])
        uf = np.hstack([Z((1, npl)), Z((1, ne)), self.Cf, Z((1, 1))])
        v = -Kx @ xcur - np.hstack([Z((1, npl)), Z((1, ne)), Kf, Ki])
        r_pl = np.hstack([Ap, Z((npl, ne + nf + 1))]) + Bp @ uf
        r_xp = self.Ae @ xcur + self.Be @ uf
        r_xf = np.hstack([Z((nf, npl + ne)), self.Af, Z((nf, 1))]) + self.Bf @ v
        r_xi = self.dt * np.hstack([Cp, Z((1, ne + nf)), Z((1, 1))]) + np.hstack([Z((1, npl + ne + nf)), np.ones((1, 1))])
        Acl = np.vstack([r_pl, r_xp, r_xf, r_xi])
        return np.linalg.eigvals(Acl)

    def loop_response(self, plant: LinearModel, hz: np.ndarray) -> np.ndarray:
        """Loop transfer ``L(e^{j w dt})`` of this LQG around a full linear plant (voltage -> spot, ZOH).

        The controller (current-estimate Kalman filter, regulator, roll-off,
        PSD integral) as a map from the spot reading to the applied command,
        ``u = -Kc(z) y``; ``L = Kc P`` is the loop broken at the plant input
        (negative feedback: the closed loop's return difference is ``1 + L``).
        ``min |1 + L|`` over frequency is the loop's disk margin: it bounds
        the gain margin to ``[1/(1+m), 1/(1-m)]`` and the phase margin to at
        least ``2 asin(m/2)``.
        """
        d = plant.dss(self.dt)
        Ap, Bp, Cp = np.asarray(d.A), np.asarray(d.B)[:, :1], np.asarray(d.C)[3:4]
        n, nf, ne = self.n, self.nf, self.Ae.shape[0]
        IMC = np.eye(ne) - self.M @ self.Ce
        Kx = np.hstack([self.K[:, :n], np.zeros((1, ne - n))])
        Kf, Ki = self.K[:, n : n + nf], self.K[:, n + nf :]
        N = ne + nf + 1
        Ac, Bc, Cc = np.zeros((N, N)), np.zeros((N, 1)), np.zeros((1, N))
        Ac[:ne, :ne] = self.Ae @ IMC
        Ac[:ne, ne : ne + nf] = self.Be @ self.Cf
        Bc[:ne] = self.Ae @ self.M
        Ac[ne : ne + nf, :ne] = -self.Bf @ Kx @ IMC
        Ac[ne : ne + nf, ne : ne + nf] = self.Af - self.Bf @ Kf
        Ac[ne : ne + nf, N - 1 :] = -self.Bf @ Ki
        Bc[ne : ne + nf] = -self.Bf @ Kx @ self.M
        Ac[N - 1, N - 1] = 1.0
        Bc[N - 1, 0] = self.dt
        Cc[0, ne : ne + nf] = self.Cf[0]
        out = np.empty(len(hz), dtype=complex)
        for i, f in enumerate(np.asarray(hz, dtype=float)):
            z = cmath.exp(2j * math.pi * f * self.dt)
            P = (Cp @ np.linalg.solve(z * np.eye(Ap.shape[0]) - Ap, Bp)).item()
            Kc = (Cc @ np.linalg.solve(z * np.eye(N) - Ac, Bc)).item()
            out[i] = -Kc * P
        return out


def design_lqg(name: str, A: np.ndarray, B: np.ndarray, C: np.ndarray, dt: float, **kw: Any) -> LqgDesign:
    """:func:`_design_lqg`, from the design cache when these exact inputs were designed before."""
    from .. import design_cache

    return design_cache.cached("fine-lqg", [name, A, B, C, float(dt), kw],
                               lambda: _design_lqg(name, A, B, C, dt, **kw), [__file__])


def _design_lqg(
    name: str,
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    dt: float,
    *,
    spot_tol: float,
    volt_tol: float,
    integral_hz: float,
    rolloff_hz: float,
    rolloff_order: int,
    input_noise: float,
    psd_noise: float,
    offset_noise: float | None,
    beam_noise: float = 0.0,
) -> LqgDesign:
    """LQR + Kalman filter for the reduced voltage-to-spot model ``(A, B, C)``.

    Weights are in physical tolerances (Bryson): a spot error of ``spot_tol``
    costs as much as a command of ``volt_tol``; the PSD integral is weighted
    as the spot times ``(2 pi integral_hz)^2``. The Kalman filter assumes a
    white voltage disturbance of ``input_noise`` RMS per sample, the PSD's
    noise ``psd_noise`` and, if ``offset_noise`` is given, an output offset
    random walk of that step RMS, and, if ``beam_noise`` > 0, a white
    disturbance of the first beam mode's modal velocity of that RMS per
    sample in spot units (m/s of spot rate): what a hub micro-slip or a bump
    does, ringing the beam without passing through the motor. (Only the
    first mode: the second decays by itself in about 1.5 s, and a filter fast
    on it would feed back the unmodelled 20 and 39 Hz modes.)
    """
    n = A.shape[0]
    Af, Bf, Cf = _rolloff(rolloff_hz, rolloff_order, dt)
    nf = Af.shape[0]
    # plant driven through the roll-off
    Ap = np.block([[A, B @ Cf], [np.zeros((nf, n)), Af]]) if nf else A.copy()
    Bp = np.vstack([np.zeros((n, 1)), Bf]) if nf else B.copy()
    Cp = np.hstack([C, np.zeros((1, nf))])
    N = n + nf
    Aa = np.block([[Ap, np.zeros((N, 1))], [dt * Cp, np.ones((1, 1))]])
    Ba = np.vstack([Bp, np.zeros((1, 1))])
    # Bryson weights: the spot in units of spot_tol, its integral as the spot times (2 pi integral_hz)^2
    Cs = Cp / spot_tol
    Q = np.zeros((N + 1, N + 1))
    Q[:N, :N] = Cs.T @ Cs
    Q[N, N] = (2.0 * math.pi * integral_hz) ** 2 / spot_tol**2
    Q = 0.5 * (Q + Q.T)  # exactly symmetric for the Riccati solver
    R = np.array([[1.0 / volt_tol**2]])
    try:
        import control  # here, not at import: a design found in the cache never needs it (2-5 s here)

        K, _, E = control.dlqr(Aa, Ba, Q, R)
    except (ValueError, np.linalg.LinAlgError) as e:
        raise FineControllerError(f"{name}: the regulator's Riccati equation failed: {e}") from e
    K = np.asarray(K)
    # Kalman filter on [x; d]
    npos = n // 2
    Gb = np.zeros((n, 0))
    if beam_noise > 0:
        cols = []
        for j in range(1, min(npos, 2)):  # the first beam mode's modal velocity, in spot units
            g = np.zeros(n)
            g[npos + j] = 1.0 / abs(C[0, j]) if abs(C[0, j]) > 0 else 0.0
            cols.append(g)
        Gb = np.column_stack(cols) if cols else Gb
    nb = Gb.shape[1]
    if offset_noise is not None:
        Ae = sla.block_diag(A, np.ones((1, 1)))
        Ce = np.hstack([C, np.ones((1, 1))])
        G = sla.block_diag(np.hstack([B, Gb]), np.ones((1, 1)))
        W = np.diag([input_noise**2] + [beam_noise**2] * nb + [offset_noise**2])
        Be = np.vstack([B, np.zeros((1, 1))])
    else:
        Ae, Ce, G, Be = A.copy(), C.copy(), np.hstack([B, Gb]), B.copy()
        W = np.diag([input_noise**2] + [beam_noise**2] * nb)
    # Riccati equation in scaled units: output in PSD-noise units, each state
    # scaled to what moves the output by one noise RMS (velocities: at 10 rad/s)
    ne = Ae.shape[0]
    npos = n // 2
    sc = np.ones(ne)
    for i in range(ne):
        j = i if i < npos or i >= n else i - npos
        cj = abs(Ce[0, j])
        sc[i] = psd_noise / cj if cj > 0 else 1.0
        if npos <= i < n:
            sc[i] *= 10.0
    S = np.diag(sc)
    Si = np.diag(1.0 / sc)
    Az, Gz, Cz = Si @ Ae @ S, Si @ G, Ce @ S / psd_noise
    P = None
    for bump in (1.0, 1.01, 0.99, 1.05):  # the ordered QZ can fail on a near-degenerate pencil
        try:
            _, P, Ee = control.dlqe(Az, Gz, Cz, W * bump, np.array([[1.0]]))
            break
        except (ValueError, np.linalg.LinAlgError):
            continue
    if P is None:
        raise FineControllerError(f"{name}: the Kalman filter's Riccati equation has no stabilising solution")
    P = np.asarray(P)
    Mz = P @ Cz.T / ((Cz @ P @ Cz.T).item() + 1.0)
    M = S @ Mz / psd_noise
    return LqgDesign(
        name=name, dt=dt, A=A, B=B, C=C, Af=Af, Bf=Bf, Cf=Cf, K=np.asarray(K), Ae=Ae, Be=Be, Ce=Ce,
        M=M, offset=offset_noise is not None, regulator_poles=np.asarray(E), estimator_poles=np.asarray(Ee),
    )


def _oscillatory_modes(A: np.ndarray, C: np.ndarray, dt: float, count: int) -> list:
    """The ``count`` lowest oscillatory modes of a discrete model: ``(lambda_c, v, C v)``."""
    lam, V = np.linalg.eig(A)
    out = []
    for i in np.argsort(np.abs(np.log(lam.astype(complex)))):
        lc = np.log(complex(lam[i])) / dt
        if lc.imag > 1e-6:
            cv = complex((C @ V[:, i])[0])
            if abs(cv) > 0:
                out.append((lc, V[:, i].copy(), cv))
        if len(out) >= count:
            break
    return out


def design_hold(rig: Rig, p: Mapping[str, Any], k_spring: float | None = None, model: HubBeamModel | None = None,
                cache: bool = True) -> LqgDesign:
    """The stuck-hub LQG on the presliding-spring model at stiffness ``k_spring`` (default nominal).

    ``cache=False`` computes it even when the design cache has it (warm-up)."""
    m = model if model is not None else HubBeamModel(rig, int(p["design_modes"]))
    k = rig.presliding_stiffness if k_spring is None else float(k_spring)
    A, B, C = symmetric_spot_model(m.linear("spring", k_spring=k), rig.dt)
    d = (design_lqg if cache else _design_lqg)(
        "hold", A, B, C, rig.dt,
        spot_tol=p["hold_spot_tol"], volt_tol=p["hold_volt_tol"], integral_hz=p["hold_integral_hz"],
        rolloff_hz=p["hold_rolloff_hz"], rolloff_order=int(p["hold_rolloff_order"]),
        input_noise=p["hold_input_noise"], psd_noise=rig.psd_noise_lsb * rig.psd_lsb, offset_noise=p["hold_offset_noise"],
        beam_noise=p["hold_beam_noise"],
    )
    d.k_spring = k
    d.modes = _oscillatory_modes(A, C, rig.dt, 2)
    return d


def design_free(rig: Rig, p: Mapping[str, Any], model: HubBeamModel | None = None) -> LqgDesign:
    """The free-hub LQG on the nominal model, friction linearised at rest (slope ``coulomb / tanh_velocity``)."""
    m = model if model is not None else HubBeamModel(rig, int(p["design_modes"]))
    A, B, C = symmetric_spot_model(m.linear("free", friction_slope=rig.coulomb / rig.tanh_velocity), rig.dt)
    return design_lqg(
        "free", A, B, C, rig.dt,
        spot_tol=p["free_spot_tol"], volt_tol=p["free_volt_tol"], integral_hz=p["free_integral_hz"],
        rolloff_hz=p["free_rolloff_hz"], rolloff_order=int(p["free_rolloff_order"]),
        input_noise=p["free_input_noise"], psd_noise=rig.psd_noise_lsb * rig.psd_lsb, offset_noise=None,
    )


# ---------------------------------------------------------------------------------
# the slip-per-pulse table
# ---------------------------------------------------------------------------------
@dataclass
class SlipTable:
    """Hub slip produced by one pulse of ``width`` s and amplitude ``a`` V from rest.

    Attributes
    ----------
    volts : ndarray
        Pulse amplitudes, increasing.
    slips : ndarray
        Slip of the hub for each (rad, positive for a positive pulse).
    ring : complex
        1 Hz ringing of the spot per radian of slip, as a phasor referred to
        the pulse's start (m/rad): after a slip ``s`` fired at ``t_p`` the spot
        rings as ``Re(s ring exp(lambda_1 (t - t_p)))``.
    excursion : float
        Largest excursion of the spot the *wrong* way (the beam lags the
        slipping hub) per radian of slip, m/rad: what keeps a slip near the
        PSD's edge from taking the spot off it.
    """

    width: float
    volts: np.ndarray
    slips: np.ndarray
    ring: complex
    excursion: float = 0.0

    @property
    def min_slip(self) -> float:
        return float(self.slips[0])

    @property
    def max_slip(self) -> float:
        return float(self.slips[-1])

    def slip(self, volts: float) -> float:
        """Slip (rad, signed) of a pulse of ``volts`` (signed), by log-log interpolation."""
        a = abs(volts)
        if a <= 0:
            return 0.0
        s = math.exp(float(np.interp(math.log(a), np.log(self.volts), np.log(self.slips))))
        return math.copysign(s, volts)

    def volts_for(self, slip: float) -> float:
        """Pulse amplitude (V, signed) for a slip (rad, signed), within the table's range."""
        s = abs(slip)
        if s <= 0:
            return 0.0
        s = min(max(s, self.slips[0]), self.slips[-1])
        a = math.exp(float(np.interp(math.log(s), np.log(self.slips), np.log(self.volts))))
        return math.copysign(a, slip)


_TABLE_CACHE: dict[str, SlipTable] = {}


def slip_table(rig: Rig, p: Mapping[str, Any], model: HubBeamModel | None = None) -> SlipTable:
    """Compute the slip-per-pulse table from the design model.

    The hub starts at rest on a nearly rigid stick (presliding
    ``table_presliding_fraction`` of the nominal, break-away at the nominal
    ratio) and slides with the rig's Coulomb and viscous friction; the slip
    of a short pulse is then set by its impulse and the Coulomb level
    (``slip ~ (K_t/R a w)^2 / (2 J_eff coulomb)``), which is why it depends
    little on the uncharacterised friction at rest. The table is corrected
    online from measured slips. Cached per rig and parameters.
    """
    lo, hi = (float(x) for x in p["pulse_voltage_range"])
    key = json.dumps([rig.source, p["design_modes"], p["pulse_width"], lo, hi, p["table_presliding_fraction"]], sort_keys=True, default=str)
    if key in _TABLE_CACHE:
        return _TABLE_CACHE[key]
    m = model if model is not None else HubBeamModel(rig, int(p["design_modes"]))
    fric = SpringStiction.from_rig(rig, m.J_total, k_p=rig.presliding_stiffness / p["table_presliding_fraction"])
    plant = HubBeamPlant(rig, model=m, friction=fric)
    dt = rig.dt
    width = max(1, int(round(p["pulse_width"] / dt)))
    n = int(round(0.7 / dt))
    t = np.arange(n) * dt
    # the stuck beam's two lowest modes (hub held): the clamped model's
    lams = []
    for md in m.modes("clamped")[::2][:2]:  # each frequency twice (beams A and B)
        w, z = 2 * math.pi * md.undamped_hz, md.damping
        lams.append(complex(-z * w, w * math.sqrt(1 - z * z)))
    volts = np.geomspace(lo, hi, 12)
    vs, slips, rings, exc = [], [], [], []
    for a in volts:
        v = np.zeros(n)
        v[:width] = a
        out = simulate(plant, v, dt, hub_angle=0.0)
        s = float(out["hub_angle"][-1])
        if s <= 0:
            continue
        sel = t > 0.3
        y = out["spot_x"][sel] - rig.D * s
        cols = [np.ones(sel.sum())]
        for lam in lams:
            e = np.exp(lam * t[sel])
            cols += [e.real, -e.imag]
        X = np.column_stack(cols)
        c, *_ = np.linalg.lstsq(X, y, rcond=None)
        vs.append(float(a))
        exc.append(float(max(0.0, -np.min(out["spot_x"]))) / s)
        slips.append(s)
        rings.append(complex(c[1], c[2]) / s)
    if len(slips) < 2:
        raise FineControllerError("slip table: the pulses do not slip the model's hub; raise pulse_voltage_range")
    keep = np.r_[True, np.diff(slips) > 0]
    vv = np.asarray(vs)[keep]
    ss = np.asarray(slips)[keep]
    ring = complex(np.median(np.real(rings)), np.median(np.imag(rings)))
    tab = SlipTable(width * dt, vv, ss, ring, float(np.max(exc)))
    _TABLE_CACHE[key] = tab
    return tab


# ---------------------------------------------------------------------------------
# runtime pieces
# ---------------------------------------------------------------------------------
class _Lqg:
    """Runtime state of one :class:`LqgDesign`: estimator, roll-off, integrator, clamp."""

    def __init__(self, d: LqgDesign, clamp: float) -> None:
        self.d = d
        self.clamp = float(clamp)
        n, nf = d.n, d.nf
        self.Kx = d.K[0, :n].copy()
        self.Kf = d.K[0, n : n + nf].copy()
        self.Ki = float(d.K[0, n + nf])
        self.IMC = np.eye(d.Ae.shape[0]) - d.M @ d.Ce
        self.Mv = d.M[:, 0].copy()
        self.Ce = d.Ce[0].copy()
        self.xp = np.zeros(d.Ae.shape[0])  # predicted estimate
        self.xc = np.zeros(d.Ae.shape[0])  # current estimate
        self.xf = np.zeros(nf)
        self.xi = 0.0
        self.v_raw = 0.0
        self.saturated = False
        self._v = 0.0

    def set_estimate(self, x: np.ndarray, offset: float = 0.0) -> None:
        self.xp[: self.d.n] = x
        if self.d.offset:
            self.xp[-1] = offset
        self.xc[:] = self.xp

    def bumpless(self, u0: float, integrator: bool = True) -> None:
        """Start the applied command at ``u0``: roll-off states at ``u0``.

        With ``integrator`` the integrator is also set so that the regulator
        asks for ``u0`` at the present estimate (an equilibrium command: the
        stuck hub's load); without, it starts at zero (a free hub needs no
        steady command, and the roll-off carries ``u0`` away smoothly).
        """
        self.xf[:] = u0
        self.xi = 0.0
        if integrator and self.Ki != 0.0:
            self.xi = (-u0 - float(self.Kx @ self.xp[: self.d.n]) - float(self.Kf @ self.xf)) / self.Ki

    def measure(self, y: float | None) -> None:
        if y is None:
            self.xc[:] = self.xp
        else:
            self.xc[:] = self.xp + self.Mv * (y - float(self.Ce @ self.xp))

    def output(self) -> float:
        """The command applied over this sample (the roll-off's output)."""
        return float(self.d.Cf[0] @ self.xf) if self.d.nf else self._v

    def control(self, err: float | None) -> float:
        """Regulator and integrator update; returns the command to apply now."""
        v = -float(self.Kx @ self.xc[: self.d.n]) - float(self.Kf @ self.xf) - self.Ki * self.xi
        self.v_raw = v
        vc = min(self.clamp, max(-self.clamp, v))
        self.saturated = vc != v
        u_now = float(self.d.Cf[0] @ self.xf) if self.d.nf else vc
        if err is not None:
            # conditional integration: no integration deeper into the clamp
            dxi = self.d.dt * err
            if not (self.saturated and (-self.Ki * dxi) * (v - vc) > 0):
                self.xi += dxi
        if self.d.nf:
            self.xf = self.d.Af @ self.xf + self.d.Bf[:, 0] * vc
        self._v = vc
        return u_now

    def time_update(self, u_applied: float) -> None:
        self.xp = self.d.Ae @ self.xc + self.d.Be[:, 0] * u_applied


class _RestFit:
    """Least-squares rest position and ringing over a window of PSD samples.

    Regressors: a constant and the two lowest stuck-beam modes
    ``exp(lambda_i tau)`` (tau from the window's end): over exactly one
    1 Hz period this is the mean over one period, made exact for the 6.8 Hz
    mode and for windows of other lengths.
    """

    def __init__(self, lambdas: list[complex], t_start: float, t_end: float) -> None:
        self.lams = lambdas
        self.t_start, self.t_end = t_start, t_end
        self.t: list[float] = []
        self.y: list[float] = []
        self.n_all = 0

    def add(self, t: float, y: float | None) -> None:
        if t < self.t_start - 1e-9:
            return
        self.n_all += 1
        if y is not None:
            self.t.append(t)
            self.y.append(y)

    def done(self, t: float) -> bool:
        return t >= self.t_end - 1e-9

    def solve(self) -> tuple[float, list[complex], float]:
        """``(rest, phasors at t_end, rms residual)``; ``phasors[i]`` of mode i."""
        tt = np.asarray(self.t) - self.t_end
        cols = [np.ones_like(tt)]
        for lam in self.lams:
            e = np.exp(lam * tt)
            cols += [e.real, -e.imag]
        X = np.column_stack(cols)
        y = np.asarray(self.y)
        c, *_ = np.linalg.lstsq(X, y, rcond=None)
        res = float(np.sqrt(np.mean((y - X @ c) ** 2)))
        ph = [complex(c[1 + 2 * i], c[2 + 2 * i]) for i in range(len(self.lams))]
        return float(c[0]), ph, res


class _Shaper:
    """First-order noise shaping of the command onto DAC levels (mean exact below one LSB)."""

    def __init__(self, lsb: float, limit: float, enabled: bool) -> None:
        self.lsb, self.limit, self.enabled = lsb, limit, enabled
        self.r = 0.0

    def reset(self) -> None:
        self.r = 0.0

    def __call__(self, u: float) -> float:
        u = min(self.limit, max(-self.limit, u))
        if not self.enabled:
            return u
        w = u + self.r
        q = round(w / self.lsb) * self.lsb
        q = min(self.limit - self.lsb, max(-self.limit, q))
        self.r = min(self.lsb, max(-self.lsb, w - q))
        return q


# ---------------------------------------------------------------------------------
# the stepwise controller
# ---------------------------------------------------------------------------------
def _params(params: Mapping[str, Any] | None) -> dict[str, Any]:
    base = node_defaults(NODE_NAME, PARAMS, subset=True)
    if params:
        base.update(check_params(NODE_NAME, PARAMS, params))
    if base["design_model"] not in ("spring", "nominal"):
        raise FineControllerError(f"design_model must be 'spring' or 'nominal', not {base['design_model']!r}")
    for name in ("pulse_voltage_range", "slip_correction_limits", "stiffness_limits"):
        v = base[name]
        if len(v) != 2 or not v[0] < v[1]:
            raise FineControllerError(f"{name} must be [lo, hi] with lo < hi, got {v}")
    return base


class FineController:
    """The fine pointing stage (PSD only): probe, micro-steps, stuck-hub hold, free-hub LQG.

    Parameters
    ----------
    rig : Rig or dict
        The rig (``load_rig()``); every physical number comes from it.
    params : mapping, optional
        Values overriding ``config/fine_controller.yaml`` (names, ranges:
        :data:`PARAMS`).

    Notes
    -----
    Sample ``k``: ``step(t_k, ...)`` returns the command for ``[t_k, t_k+1)``
    (already on a DAC level when ``dac_noise_shaping``); ``track(u)`` may
    then report what was really applied. ``hub_angle`` (the encoder) is used
    only to detect a slip or a runaway, never as position feedback.

    The stage is always in one *phase*, a small state object of its own
    (:class:`_Probe`, :class:`_Rest`, :class:`_Step`, :class:`_Hold`,
    :class:`_Free`, :class:`_Fallback`) whose ``step`` returns the command
    or hands over to the next phase through :meth:`_go`. The controller
    keeps what the phases share: what was learnt about the rig (stiffness,
    dead band, slip-table correction), the last rest measurement, the
    command bookkeeping and the PSD's validity.

    Transitions::

        start --> Probe --stuck--> (rest known) --+--> Hold <-------------+
                    |                             |      | slip           |
                    +--moved/ran--> Free          |      v                |
                                                  +--> Step(pair) --> Rest --+
                                                        ^  (clamp: unload)
        any phase --spot lost--> Fallback --PSD back--> start
    """

    def __init__(self, rig: Rig | Mapping[str, Any], params: Mapping[str, Any] | None = None) -> None:
        self.rig = rig if isinstance(rig, Rig) else load_rig(rig)
        self.params = p = _params(params)
        r = self.rig
        self.dt = r.dt
        self.model = HubBeamModel(r, int(p["design_modes"]))
        self.spring = p["design_model"] == "spring"
        self.free_design = design_free(r, p, self.model)
        self.hold_clamp = p["hold_clamp_fraction"] * r.coulomb / r.motor_gain
        # the stuck beam's two lowest modes (nominal spring), for rest fits and pulse timing
        self.hold_design = design_hold(r, p, None, self.model)
        self._hold_nominal = self.hold_design
        self._g0_nominal = self._dc_gain(self.hold_design)
        lo, hi = p["stiffness_limits"]
        k_lo = r.breakaway_ratio_range[0] * r.coulomb / r.presliding_range[1]
        k_hi = r.breakaway_ratio_range[1] * r.coulomb / r.presliding_range[0]
        self.k_limits = (lo * k_lo, hi * k_hi)
        self.table = slip_table(r, p, self.model) if self.spring else None
        self._shaper = _Shaper(r.dac_lsb, r.v_max, bool(p["dac_noise_shaping"]))
        self._target = float(p["target_x"])
        self._slip_corr = 1.0
        self._reset_state()

    # -- public surface ---------------------------------------------------------
    @property
    def mode(self) -> str:
        """One of :data:`MODES`."""
        return self._state.mode

    @property
    def target_x(self) -> float:
        """Spot target on the PSD, m."""
        return self._target

    @target_x.setter
    def target_x(self, value: float) -> None:
        v = float(value)
        if not (math.isfinite(v) and abs(v) < self.rig.psd_radius):
            raise FineControllerError(f"target_x {value!r} must lie inside the PSD range (+/- {self.rig.psd_radius} m)")
        self._target = v

    @property
    def active(self) -> bool:
        return self._state.mode != "idle"

    def start(self, t: float, u_applied: float, hub_angle: float) -> None:
        """Take over at time ``t`` from a stage that was applying ``u_applied`` (V); bumpless."""
        self._reset_state()
        self.hold_design = self._hold_nominal
        self._t0 = float(t)
        self._t_valid = float(t)  # lost_time of grace for a first PSD reading
        u0 = float(u_applied) if math.isfinite(float(u_applied)) else 0.0
        self._u0 = u0
        self._u_prev = u0
        self._shaper.reset()
        self._free = _Lqg(self.free_design, self.params["free_volt_limit"])
        self._free_primed = False
        self._state = _Probe(self, t) if self.spring else _Free(self, t, waiting=True)

    def stop(self) -> None:
        """Hand back: the controller goes idle and returns 0 V."""
        self._state = _Idle(self, 0.0)

    def reset(self) -> None:
        """Idle, and forget what was learnt about the rig (the slip-table correction).

        :meth:`start` keeps the correction: a hand-over after a fall-back is on
        the same rig.
        """
        self._slip_corr = 1.0
        self._reset_state()

    def warm_up(self) -> None:
        """Do once, before a real-time loop, what the hand-over's identification does first.

        The hold design for the identified stiffness is computed in mid-run
        (:meth:`_identify`, about 3 ms); its first call would import
        python-control (skipped at start when the designs come from the cache):
        0.5 s and more without a sample on the rig layout's loop. One design
        at a stiffness beside the nominal one, computed past the cache and
        discarded, imports it now.
        """
        design_hold(self.rig, self.params, 1.001 * self._hold_nominal.k_spring, self.model, cache=False)

    def track(self, u_applied: float, t: float | None = None) -> None:
        """Report the command really applied over the present sample (after supervisor and DAC).

        ``t``, the command's sample time, is accepted for the stages' common
        interface; the fine stage takes the newest report whatever its sample.
        """
        if math.isfinite(float(u_applied)):
            self._u_tracked = float(u_applied)

    def step(self, t: float, psd_x: float, psd_valid: bool, hub_angle: float, psd_lost: bool = False) -> float:
        """One sample: PSD reading (m; ``psd_valid`` False when out of range), encoder angle (rad).

        ``psd_lost``: this sample's PSD reading never came (lost in transport):
        no measurement this sample, but not an out-of-range reading either (the
        run of valid readings a recovery needs goes on; a loss longer than
        ``lost_time`` still counts as a lost spot). Returns the command (V) for
        the coming sample period.
        """
        if self._state.mode == "idle":
            return 0.0
        # what was applied over the last period (past the compensated dead band)
        u_last = (self._u_tracked if self._u_tracked is not None else self._u_prev) - self._comp_offset
        self._u_tracked = None
        self._u_last = u_last
        if psd_lost:
            y = None
        else:
            y = float(psd_x) if (psd_valid and psd_x is not None and math.isfinite(float(psd_x))) else None
            if y is not None:
                self._t_valid = t
                self._n_valid += 1
            else:
                self._n_valid = 0
        self._last_y = y
        self._theta = float(hub_angle)
        # background free-hub estimator (probe and free phases)
        if self._state.mode in ("probe", "free"):
            self._free_estimate(y, u_last)
        u = self._state.step(t, y)
        out = self._shaper(self._compensate(u))
        self._comp_offset = out - u if self._deadzone > 0.0 else 0.0
        self._u_prev = out
        self._u_cmd = u
        return out

    def status(self) -> dict[str, Any]:
        """A snapshot for the supervisor, the status topic and logs (plain Python values)."""
        ring = abs(self._ph[0]) if self._ph else None
        lqg = getattr(self._state, "lqg", None)
        return {
            "mode": self._state.mode,
            "phase": self._state.name,
            "design_model": self.params["design_model"],
            "stuck": self._stuck,
            "target_x": self._target,
            "command": self._u_cmd,
            "fallback": self._state.mode == "fallback",
            "reason": self._reason,
            "k_identified": self._k_id,
            "stuck_gain": self._g0,
            "deadzone_identified": self._deadzone,
            "hold_range": (self._g0 * self.hold_clamp) if self._g0 else None,
            "land_tolerance": self._tol_land,
            "rest_x": self._rest,
            "ring_amplitude": ring,
            "pairs": self._pairs_total,
            "slip_correction": self._slip_corr,
            "last_slip": self._last_slip,
            "hold_clamp": self.hold_clamp,
            "saturated": bool(lqg.saturated) if lqg is not None else False,
            "in_hold_since": self._state.t_enter if self._state.mode == "hold" else None,
        }

    # -- shared state and helpers ------------------------------------------------------
    def _reset_state(self) -> None:
        self._state: _Phase = _Idle(self, 0.0)
        # the engagement
        self._t0 = 0.0
        self._u0 = 0.0
        self._t_valid = -math.inf
        self._n_valid = 0
        self._last_y: float | None = None
        self._theta = 0.0
        # command bookkeeping
        self._u_prev = 0.0
        self._u_cmd = 0.0
        self._u_tracked: float | None = None
        self._u_last = 0.0
        self._comp_offset = 0.0  # the last command sent minus the one meant (dead-band compensation)
        self._u_base = 0.0  # the steady command under micro-steps and rest windows
        # what was learnt about the rig
        self._stuck: bool | None = None
        self._reason = ""
        self._k_id: float | None = None
        self._g0: float | None = None
        self._deadzone = 0.0  # V, the amplifier dead band the probe found (raw commands until then)
        self._tol_land = self.params["land_tolerance"]
        # the last rest measurement: rest position, ringing phasors at _rest_t
        self._rest: float | None = None
        self._rest_t = 0.0
        self._ph: list[complex] = []
        # micro-stepping
        self._pairs = 0  # in this stepping episode
        self._pairs_total = 0
        self._last_slip: float | None = None
        self._before: tuple[float, float] | None = None  # (rest error, ringing) before the pair in flight
        self._rest_before: float | None = None  # the rest before the pair in flight, and its predicted slip
        self._pair_pred = 0.0
        # the free-hub LQG, also a background estimator while probing
        self._free: _Lqg | None = None
        self._free_primed = False

    def _go(self, state: "_Phase", t: float, y: float | None) -> float:
        """Enter ``state`` and return its command for this sample."""
        self._state = state
        return state.step(t, y)

    @staticmethod
    def _dc_gain(d: LqgDesign) -> float:
        return float((d.C @ d.steady_state(1.0))[0])

    @property
    def _lams(self) -> list[complex]:
        return [m[0] for m in self.hold_design.modes]

    @property
    def _period(self) -> float:
        """The stuck beam's 1 Hz period (damped), s."""
        return 2.0 * math.pi / self._lams[0].imag

    def _compensate(self, u: float) -> float:
        """The command that gives ``u`` past the compensated amplifier dead band (inverse dead zone).

        The dead band compensated is the identified one less ``deadzone_margin``:
        an over-compensation is a relay at ``u = 0`` (a limit cycle through the
        lightly damped stuck-beam mode), a small remaining dead band only slows
        the hold's integral action. (An alternate-sample dither that linearises
        the dead band was tried: on the stand-in's stuck hub the held spot then
        drifted by 20-40 um.)
        """
        dz = self._deadzone
        return u + math.copysign(dz, u) if dz > 0.0 and u != 0.0 else u

    def _effective(self, v: float) -> float:
        """What a command ``v`` gives past the identified dead band."""
        dz = self._deadzone
        return math.copysign(max(abs(v) - dz, 0.0), v) if dz > 0.0 else v

    def _lost(self, t: float) -> bool:
        return t - self._t_valid > self.params["lost_time"]

    def _fallback(self, t: float, reason: str) -> float:
        self._reason = reason
        self._state = _Fallback(self, t)
        return 0.0

    def _new_window(self, t_start: float) -> _RestFit:
        tw = self.params["rest_window_periods"] * self._period
        return _RestFit(self._lams, t_start, t_start + tw - 0.5 * self.dt)

    def _window_ok(self, f: _RestFit | None) -> bool:
        p = self.params
        return f is not None and f.n_all > 0 and len(f.t) >= max(p["rest_min_samples"], p["rest_min_valid"] * f.n_all)

    def _moved(self, ref: float) -> bool:
        """The encoder moved ``slip_counts`` from ``ref``: a stuck hub did not stay stuck."""
        return abs(self._theta - ref) >= self.params["slip_counts"] * self.rig.encoder_resolution

    def _free_estimate(self, y: float | None, u_last: float) -> None:
        f = self._free
        if not self._free_primed:
            if y is None:
                return
            x = np.zeros(f.d.n)
            x[0] = y / self.rig.D
            f.set_estimate(x)
            f.measure(y)
            self._free_primed = True
            return
        f.time_update(u_last)
        f.measure(y)

    def _identify(self, g0: float) -> None:
        """Stuck gain (m/V) measured by the probe -> presliding stiffness -> hold design."""
        k = self._hold_nominal.k_spring
        if g0 > 0:
            k = self._hold_nominal.k_spring * self._g0_nominal / g0
        k = min(self.k_limits[1], max(self.k_limits[0], k))
        self._k_id = k
        for kk in (k, 1.01 * k):
            try:
                self.hold_design = design_hold(self.rig, self.params, kk, self.model)
                break
            except FineControllerError:  # pragma: no cover - a near-degenerate pencil; keep the nominal design
                self.hold_design = self._hold_nominal
        self._g0 = self._dc_gain(self.hold_design)
        self._tol_land = min(self.params["land_tolerance"], self.params["land_fraction"] * self._g0 * self.hold_clamp)

    def _after_rest(self, t: float) -> float:
        """A rest measurement just finished: update the slip table, then land (hold) or plan a pair (step)."""
        p = self.params
        D = self.rig.D
        if self._rest_before is not None and self._pair_pred != 0.0:
            meas = (self._rest - self._rest_before) / D
            self._last_slip = meas
            pred = self._pair_pred
            if abs(pred) >= p["slip_adapt_min"] * self.table.min_slip * self._slip_corr and meas * pred > 0:
                r_lim = p["slip_ratio_limit"]
                ratio = min(r_lim, max(1.0 / r_lim, meas / pred))
                lo, hi = p["slip_correction_limits"]
                self._slip_corr = min(hi, max(lo, self._slip_corr * ratio ** p["slip_adapt_gain"]))
        self._rest_before = None
        self._pair_pred = 0.0
        err = self._target - self._rest
        lam = self._lams[0]
        ring_now = abs(self._ph[0] * cmath.exp(lam * (t - self._rest_t)))
        landed = abs(err) <= self._tol_land
        # a pair that did not shrink what it was fired for (the friction law does not slip or ring as
        # the slip table says: a soft elastic-plastic spring springs back, small pulses do not break
        # away): the hold LQG takes the rest, when the rest error is within its reach
        shrink = p["pair_shrink"]
        futile = self._before is not None and (
            (landed and ring_now > shrink * self._before[1])
            or (not landed and abs(err) > shrink * abs(self._before[0]) and abs(err) <= self._g0 * self.hold_clamp))
        self._before = None
        if (landed and ring_now <= p["ring_hold_tolerance"]) or futile or self._pairs >= p["max_pairs"]:
            return self._go(_Hold(self, t), t, self._last_y)
        plan = self._plan(t, err)
        if not plan:
            return self._go(_Hold(self, t), t, self._last_y)
        self._before = (err, ring_now)
        self._pairs += 1
        self._pairs_total += 1
        self._rest_before = self._rest
        return self._go(_Step(self, t, pulses=plan), t, self._last_y)

    def _plan(self, t: float, err: float) -> list[tuple[float, float]]:
        """Slips for the rest error that also cancel the ringing.

        A *pair* is two slips ``A`` at ``t1`` and ``B`` at ``t1 + h`` (``h``
        half the stuck beam's 1 Hz period): for ``A = B`` the second cancels
        the 1 Hz ringing of the first. For a large total each slip is itself
        split in two, ``tau2`` (half the 6.8 Hz period) apart, which cancels
        that mode as well (the two shapers convolved). With the ringing
        phasor ``P`` measured at the last rest window, ``t1`` is chosen where
        ``P(t1) / rho_eff`` is real (``rho_eff`` the 1 Hz ringing per slip of
        one sub-pulse group), and then ``A - beta B = -P(t1) / rho_eff``
        (``beta = exp(zeta w h)``) with ``n (A + B)`` the total slip: the pair
        leaves neither rest error nor 1 Hz ringing.

        Returns ``[(t_fire, volts), ...]``, or ``[]`` when nothing is worth a pulse.
        """
        p = self.params
        tab = self.table
        c = self._slip_corr
        lam, lam2 = self._lams[0], self._lams[1]
        wd = lam.imag
        h = math.pi / wd
        tau2 = math.pi / lam2.imag
        beta = math.exp(-lam.real * h)  # exp(-lam h) = -beta
        D = self.rig.D
        total = err / D if abs(err) > self._tol_land else 0.0
        smin, smax = tab.min_slip * c, min(tab.max_slip * c, p["pulse_slip_max"])
        n_sub = 2 if abs(total) > p["split_slips_above"] * smin else 1
        # keep the spot on the PSD: a group of sub-pulses swings it the wrong way by excursion * slip
        room = self.rig.psd_radius - p["edge_margin"] - abs(self._rest)
        smax = max(smin, min(smax, room / (n_sub * tab.excursion))) if tab.excursion > 0 else smax
        offsets = (0.0, tau2) if n_sub == 2 else (0.0,)
        rho = tab.ring * sum(cmath.exp(-lam * o) for o in offsets)
        P_now = self._ph[0] * cmath.exp(lam * (t - self._rest_t))
        t1 = t + self.dt
        r = 0.0
        if abs(P_now) > p["ring_tolerance"]:
            # first time at or after t1 when P(t)/rho is real
            dphi = (cmath.phase(rho) - cmath.phase(P_now) - wd * (t1 - t)) % math.pi
            t1 = t1 + dphi / wd
            P1 = P_now * cmath.exp(lam * (t1 - t))
            r = float((-P1 / rho).real)
        B = (total / n_sub - r) / (1.0 + beta)
        A = total / n_sub - B
        if total == 0.0 and max(abs(A), abs(B)) < smin:
            return []  # ringing too small for the smallest slip: the hold LQG damps it
        q = lambda x: self._t0 + round((x - self._t0) / self.dt) * self.dt
        pulses = []
        pred = 0.0
        for tg, s_ in ((t1, A), (t1 + h, B)):
            a = abs(s_)
            if a < 0.5 * smin:
                continue
            a = min(max(a, smin), smax)
            volts = tab.volts_for(math.copysign(a / c, s_))
            for o in offsets:
                pulses.append((q(tg + o), volts))
                pred += c * tab.slip(volts)
        self._pair_pred = pred
        return pulses


# ---------------------------------------------------------------------------------
# the phases
# ---------------------------------------------------------------------------------
class _Phase:
    """One phase of :class:`FineController`: its own state, the command each sample, its exits."""

    mode = ""  # FineController.mode while in this phase (MODES)

    def __init__(self, c: FineController, t: float, name: str = "") -> None:
        self.c = c
        self.t_enter = float(t)
        self.name = name  # the sub-phase, FineController.status()['phase']
        self.tp = float(t)  # when the sub-phase began

    def _sub(self, t: float, name: str) -> None:
        self.name, self.tp = name, float(t)

    def step(self, t: float, y: float | None) -> float:  # pragma: no cover - every phase overrides it
        raise NotImplementedError


class _Idle(_Phase):
    mode = "idle"

    def step(self, t: float, y: float | None) -> float:
        return 0.0


class _Fallback(_Phase):
    """0 V until the PSD has been valid for ``recover_time``, then a new hand-over (the slip table kept)."""

    mode = "fallback"

    def __init__(self, c: FineController, t: float) -> None:
        super().__init__(c, t, "zero")

    def step(self, t: float, y: float | None) -> float:
        c = self.c
        if c._n_valid * c.dt >= c.params["recover_time"]:
            corr = c._slip_corr
            c.start(t, 0.0, c._theta)
            c._slip_corr = corr
        return 0.0


class _Probe(_Phase):
    """Hand-over probe: ramp to 0 V, a quiet rest window, a staircase of probe levels, a rest window at 0 V.

    The staircase climbs ``probe_voltage`` per level (towards the target)
    until two successive levels have each moved the rest position by more
    than ``probe_response_min``: an amplifier dead band shows as the levels
    that move nothing. The rests against the levels' voltages fit
    ``rest = c + G max(0, V - deadzone)``; the step back to 0 V (from the
    last level's ``V - deadzone``) gives the stuck gain, hence ``k_p``.
    Exits: a free hub (the encoder moved, or the spot ran) to :class:`_Free`;
    a stuck hub, rest measured, to the landing decision; a lost spot to
    :class:`_Fallback`.
    """

    mode = "probe"

    def __init__(self, c: FineController, t: float) -> None:
        super().__init__(c, t, "ramp")
        self.enc_ref = c._theta
        self.s_ref: float | None = None  # the quiet window's rest, and a bound on its ringing
        self.s_ring = 0.0
        self.levels: list[tuple[float, float]] = []  # (|V|, rest) per level, the quiet window first
        self.pdir = 1.0
        self.fit: _RestFit | None = None

    def _window(self, t: float, length: float) -> _RestFit:
        return _RestFit(self.c._lams, t + self.c.params["rest_settle"], t + length - 0.5 * self.c.dt)

    def step(self, t: float, y: float | None) -> float:
        c, p = self.c, self.c.params
        el = t - self.tp
        if y is None and c._lost(t):
            return c._fallback(t, "spot left the PSD during the probe")
        if self.name != "ramp" and c._moved(self.enc_ref):
            return c._go(_Free(c, t, u_from=c._effective(c._u_prev), reason="probe: the hub moved (encoder)"), t, c._last_y)
        if self.name == "ramp":
            if el >= p["handover_ramp"] - 0.5 * c.dt:
                # a hub still sliding at hand-over has stopped by now if it sticks:
                # from here on, slip_counts of motion mean a free hub
                self.enc_ref = c._theta
                self._sub(t, "quiet")
                self.fit = self._window(t, p["probe_quiet"])
                return 0.0
            return c._u0 * (1.0 - el / p["handover_ramp"])
        if self.s_ref is not None and y is not None and abs(y - self.s_ref) > p["probe_free_threshold"] + self.s_ring:
            # (a back-up for the encoder: beyond the quiet window's rest and ringing)
            return c._go(_Free(c, t, u_from=c._effective(c._u_prev), reason="probe: the spot ran with the probe step"),
                         t, c._last_y)
        v_now = self.pdir * len(self.levels) * p["probe_voltage"] if self.name == "on" else 0.0
        if self.name in ("quiet", "on"):
            self.fit.add(t, y)
            if not self.fit.done(t):
                return v_now
            if not c._window_ok(self.fit):
                return c._fallback(t, "probe: too few PSD samples to measure the rest position")
            rest, ph, _ = self.fit.solve()
            if self.name == "quiet":
                self.pdir = 1.0 if c._target >= rest else -1.0
                self.s_ref, self.s_ring = rest, 2.0 * sum(abs(z) for z in ph)
            self.levels.append((abs(v_now), rest))
            moved = [self.pdir * (b[1] - a[1]) > p["probe_response_min"] for a, b in zip(self.levels, self.levels[1:])]
            if len(moved) >= 2 and moved[-1] and moved[-2]:
                self._sub(t, "off")
                self.fit = c._new_window(t + p["rest_settle"])
                return 0.0
            v_next = len(self.levels) * p["probe_voltage"]
            if v_next > p["probe_voltage_max"] + 1e-9:
                return c._fallback(t, f"probe: no response up to {p['probe_voltage_max']:g} V "
                                      "(a dead band beyond it, or the spot does not follow the motor)")
            self._sub(t, "on")
            self.fit = self._window(t, p["probe_periods"] * c._period)
            return self.pdir * v_next
        # off: measure the rest position back at 0 V
        self.fit.add(t, y)
        if not self.fit.done(t):
            return 0.0
        if not c._window_ok(self.fit):
            return c._fallback(t, "probe: too few PSD samples to measure the rest position")
        rest_b, ph, _ = self.fit.solve()
        c._stuck = True
        dz = self._fit_deadzone()
        v_last, rest_last = self.levels[-1]
        c._deadzone = max(0.0, dz - p["deadzone_margin"])
        c._identify((rest_last - rest_b) / (self.pdir * (v_last - dz)))
        c._rest, c._ph, c._rest_t = rest_b, ph, self.fit.t_end
        c._reason = "probe: the hub is stuck"
        return c._after_rest(t)

    def _fit_deadzone(self) -> float:
        """Least squares ``pdir rest = c + G max(0, V - d)`` over the probe's levels; ``d`` (V) on a 1 mV grid.

        ``d`` is kept below the second-last level (the two last levels moved the spot)."""
        v = np.array([a for a, _ in self.levels])
        r = self.pdir * np.array([b for _, b in self.levels])
        best = (math.inf, 0.0)
        for d in np.arange(0.0, v[-2] + 1e-9, 1e-3):
            X = np.column_stack([np.ones_like(v), np.maximum(0.0, v - d)])
            coef, *_ = np.linalg.lstsq(X, r, rcond=None)
            sse = float(np.sum((r - X @ coef) ** 2))
            if sse < best[0] - 1e-30 and coef[1] > 0:
                best = (sse, float(d))
        return best[1]


class _Rest(_Phase):
    """A rest window at the steady command: measure the rest position and the ringing, then decide.

    Measured again when the hub was still sliding (the encoder moved) or the
    ringing took the spot off the PSD. Exits: the landing decision
    (:meth:`FineController._after_rest`), or :class:`_Fallback` when the
    spot stays lost for ``step_lost_periods``.
    """

    mode = "step"

    def __init__(self, c: FineController, t: float) -> None:
        super().__init__(c, t, "measure")
        self.fit = c._new_window(t + c.params["rest_settle"])
        self.fit_enc: float | None = None

    def step(self, t: float, y: float | None) -> float:
        c, p = self.c, self.c.params
        self.fit.add(t, y)
        if self.fit_enc is None and t >= self.fit.t_start - 0.5 * c.dt:
            self.fit_enc = c._theta
        if y is None and t - c._t_valid > p["step_lost_periods"] * c._period:
            return c._fallback(t, "spot lost while micro-stepping")
        if not self.fit.done(t):
            return c._u_base
        if (self.fit_enc is not None and c._moved(self.fit_enc)) or not c._window_ok(self.fit):
            # the hub was still sliding, or ringing took the spot off the PSD: measure again
            self.fit = c._new_window(t + c.dt)
            self.fit_enc = None
            return c._u_base
        c._rest, c._ph, _ = self.fit.solve()
        c._rest_t = self.fit.t_end
        return c._after_rest(t)


class _Step(_Phase):
    """Micro-steps: a pair of short pulses on the steady command (``pulses``), or the steady command
    unloaded to zero in two ringing-neutral half steps (``unload``); then a :class:`_Rest` window."""

    mode = "step"

    def __init__(self, c: FineController, t: float, pulses: list[tuple[float, float]] | None = None,
                 unload: list[tuple[float, float]] | None = None) -> None:
        super().__init__(c, t, "unload" if unload is not None else "pair")
        self.pulses = pulses or []
        self.unload = unload or []

    def step(self, t: float, y: float | None) -> float:
        c = self.c
        if self.name == "unload":
            while self.unload and t >= self.unload[0][0] - 0.5 * c.dt:
                c._u_base = self.unload.pop(0)[1]
            if not self.unload:
                c._state = _Rest(c, t)
            return c._u_base
        w = c.table.width
        u = c._u_base
        for tf, volts in self.pulses:
            if tf - 0.5 * c.dt <= t < tf + w - 0.5 * c.dt:
                u += volts
        t_end = max(tf for tf, _ in self.pulses) + w
        if t >= t_end - 0.5 * c.dt:
            c._state = _Rest(c, t)
        return u


class _Hold(_Phase):
    """Stuck-hub LQG hold on the identified presliding spring, within ``hold_clamp``.

    Exits: a slip (encoder, or the filtered spot error beyond ``hold_runoff``)
    to a :class:`_Rest` window at 0 V; on the clamp with the spot off target
    for ``hold_clamp_time``, the command unloaded (:class:`_Step`) and a new
    rest; a lost spot to :class:`_Fallback`.
    """

    mode = "hold"

    def __init__(self, c: FineController, t: float) -> None:
        super().__init__(c, t, "lqg")
        d = c.hold_design
        lq = _Lqg(d, c.hold_clamp)
        xs = d.steady_state(c._u_base)
        x = xs.copy()
        for (lam, v, cv), P in zip(d.modes, c._ph):
            Pt = P * cmath.exp(lam * (t - c._rest_t))
            x += np.real(Pt * v / cv)
        lq.set_estimate(x, c._rest - float((d.C @ xs)[0]))
        lq.bumpless(c._u_base)
        self.lqg = lq
        self.enc_ref = c._theta
        self.err_f = c._rest - c._target
        self.err_entry = abs(self.err_f)  # a run-off is the error growing hold_runoff beyond where the hold began
        self.err_slow = self.err_f
        self.v_slow = c._u_base
        self.clamp_timer = 0.0
        self.first = True
        c._pairs = 0

    def step(self, t: float, y: float | None) -> float:
        c, p = self.c, self.c.params
        lq = self.lqg
        if not self.first:
            lq.time_update(c._u_last)
        self.first = False
        lq.measure(y)
        if y is None and c._lost(t):
            return c._fallback(t, "spot left the PSD while holding")
        e = None if y is None else y - c._target
        if e is not None:
            self.err_f += c.dt / p["hold_error_filter"] * (e - self.err_f)
        slipped = c._moved(self.enc_ref)
        if slipped or abs(self.err_f) > p["hold_runoff"] + self.err_entry:
            # the hub slipped: stop pushing, measure where it came to rest, step again
            c._reason = "hold: the hub slipped (" + ("encoder" if slipped else "spot ran off") + ")"
            c._u_base = 0.0
            c._state = _Rest(c, t)
            return 0.0
        u = lq.control(e)
        # on the clamp with the spot off target, both averaged over a ringing period
        b = c.dt / c._period
        self.v_slow += b * (lq.v_raw - self.v_slow)
        if e is not None:
            self.err_slow += b * (e - self.err_slow)
        if abs(self.v_slow) >= p["hold_clamp_share"] * c.hold_clamp and abs(self.err_slow) > c._tol_land:
            self.clamp_timer += c.dt
        else:
            self.clamp_timer = 0.0
        if self.clamp_timer >= p["hold_clamp_time"]:
            c._reason = "hold: on the clamp with the spot off target"
            h = 0.5 * c._period
            c._u_base = u
            return c._go(_Step(c, t, unload=[(t, 0.5 * u), (t + h, 0.0)]), t, y)
        return u


class _Free(_Phase):
    """Free-hub LQG (the nominal model): a hub that does not stick, or the nominal design's only law.

    ``waiting``: the nominal design's start, holding the applied command until
    a first PSD reading primes the estimator. Otherwise the applied command
    ``u_from`` is blended into the LQG's over ``handover_ramp``. Exits: a lost
    spot or a runaway (``runaway_counts``) to :class:`_Fallback`.
    """

    mode = "free"

    def __init__(self, c: FineController, t: float, u_from: float = 0.0, reason: str = "", waiting: bool = False) -> None:
        super().__init__(c, t, "wait" if waiting else "lqg")
        self.lqg: _Lqg | None = None  # engaged: the controller's free-hub LQG
        self.blend: tuple[float, float] | None = None
        self.enc_ref = c._theta
        if not waiting:
            self._engage(t, u_from, reason)

    def _engage(self, t: float, u_from: float, reason: str) -> None:
        c = self.c
        c._stuck = False if c.spring else None  # the nominal design never asks
        c._reason = reason
        # the LQG starts from its own equilibrium (a free hub needs no steady
        # command); the applied command is blended into it over handover_ramp
        c._free.bumpless(0.0, integrator=False)
        self.lqg = c._free
        self.blend = (t, u_from)
        self.enc_ref = c._theta
        self._sub(t, "lqg")

    def step(self, t: float, y: float | None) -> float:
        c, p = self.c, self.c.params
        if self.name == "wait":  # nominal design: waiting for a first PSD sample
            if not c._free_primed:
                if c._lost(t) and t - c._t0 > p["lost_time"]:
                    return c._fallback(t, "no PSD reading at hand-over")
                return c._u0
            self._engage(t, c._u0, "nominal design: free-hub LQG")
            y = c._last_y
        if y is None and c._lost(t):
            return c._fallback(t, "spot left the PSD (free hub)")
        if abs(c._theta - self.enc_ref) >= p["runaway_counts"] * c.rig.encoder_resolution:
            return c._fallback(t, "hub ran away (encoder)")
        u = c._free.control(None if y is None else y - c._target)
        if self.blend is not None:
            w = 1.0 - (t - self.blend[0]) / p["handover_ramp"]
            if w <= 0.0:
                self.blend = None
            else:
                u = w * self.blend[1] + (1.0 - w) * u
        return u
