"""The coarse stage: a shaped rest-to-rest slew with Coulomb feed-forward and LQG.

The coarse stage brings the laser spot from anywhere in the hub's travel into
the PSD's range, using the sensors that see the whole travel: the hub encoder
and the two root strain gauges. Its parts (CONTROL-NOTES, "Coarse stage"):

* **Design model.** The nominal hub-beam model with the hub free
  (:meth:`hubbeam_ros.rig.model.HubBeamModel.linear`), reduced to its
  *symmetric* subspace (both beams bending alike, ``q_A = q_B``): the modes
  that turn the hub. The antisymmetric modes are neither controllable from the
  motor nor seen by the mean strain, so leaving them out loses nothing.
  Discretised exactly (ZOH) at the sensor rate.
* **Reference.** A rest-to-rest command computed from the model: the
  voltage profile of least integrated squared slope (piecewise linear, zero at
  both ends) that moves the model from rest to rest over ``slew_time`` with
  every modelled beam mode at rest at the end. The model is linear and the
  hub a free integrator, so one unit-slew profile, scaled by the slew size,
  serves every start; the reference *state* trajectory is the model's
  response to it, so the feedback only corrects deviations.
* **Coulomb feed-forward.** The rig's sliding friction level
  (``rig.coulomb``) along the reference velocity,
  ``coulomb * tanh(omega_ref / coulomb_ff_velocity)``. The same torque is in
  the estimator's model, so feed-forward and disturbance estimate never count
  the friction twice.
* **LQG.** LQR (``control.dlqr``) on the reference error of the symmetric
  state, weighting the line of sight (the spot position and rate: they weight
  the beam modes by how much they move the spot) and the command; the
  command's *increment* is the LQR input (``lqr_volt_rate_tol``), so the
  feedback reaches the motor through a first-order low-pass: the roll-off
  above the modelled modes. A Kalman filter (``control.dlqe``, used in its
  current-estimate form) on the encoder and the mean strain
  ``(strain_a + strain_b) / 2``, with a random-walk hub-torque disturbance
  state whose estimate is cancelled at the input (integral action against
  the stiction and friction the model lacks) and a modal-force noise on each
  modelled beam mode (``kf_beam_noise``), so that the gauges correct the beam
  estimate within a period of the 1.4 Hz mode. The strain noise it assumes is
  ~20 times the gauges' own, which keeps the stand-in's unmodelled ~20 and
  ~39 Hz modes (which the root gauges see strongly) out of the loop: with
  these values the loop gain at those modes is about 0.4 and 0.1 (gain
  stabilised) and the loop stays stable with the hub free, free on the
  nominal law's low-speed slope, and stuck on any presliding spring of the
  datasheet's range (:func:`closed_loop_poles`, test/test_coarse.py).

Resolution. One encoder count is 72.7 urad (0.74 mm of spot) and one gauge
LSB, for the 1 Hz cantilever mode, ~0.5 mm of spot: the coarse stage lands
the spot within about a millimetre, not better; the fine stage takes over.
On a hub that never sticks the quantised encoder makes the loop hunt by about
one count (a few mm peak-to-peak of spot): inside the range, and the fine
stage takes over.

Use::

    c = CoarseController(rig)            # values from config/coarse_controller.yaml
    c.start(t, hub_angle, target_angle)  # plan a slew from where the hub is
    u = c.step(t, hub_angle, strain_a, strain_b)   # every sample, 1 kHz
    c.track(u_applied)                   # every sample: what was actually sent

``step`` must be called at every sample, also while another stage drives
(the estimator keeps running; before :meth:`start` and after :meth:`stop` it
returns 0 V). ``track`` tells it the command that was really applied (after
the supervisor's choice, saturation and DAC); without it the controller
assumes its own, saturated, command was applied.
"""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np
import scipy.linalg as sla

from ..parameters import ParamSpec, check_params, node_defaults
from ..rig.model import HubBeamModel, zoh
from ..rig.params import Rig, load_rig

__all__ = ["CoarseController", "CoarseDesign", "PARAMS", "NODE_NAME", "design", "symmetric_model", "closed_loop_poles"]

#: The ROS node (and parameter file ``config/coarse_controller.yaml``) of this component.
NODE_NAME = "coarse_controller"

#: The coarse controller's tunables; their values live in ``config/coarse_controller.yaml``.
PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("slew_time", "float", "Duration of the shaped rest-to-rest reference", 0.5, 30.0, unit="s"),
    ParamSpec("ref_knots", "int", "Knots of the piecewise-linear reference command over the slew", 8, 400),
    ParamSpec("design_modes", "int", "Cantilever modes per beam in the design model", 1, 4, read_only=True),
    ParamSpec("lqr_spot_tol", "float", "LQR: spot error (line of sight) that costs as much as lqr_volt_tol of command", 1e-5, 1.0, unit="m"),
    ParamSpec("lqr_spot_rate_tol", "float", "LQR: spot rate that costs as much as lqr_volt_tol", 1e-4, 100.0, unit="m/s"),
    ParamSpec("lqr_hub_tol", "float", "LQR: hub angle error that costs as much as lqr_volt_tol (on top of the spot; large = no extra weight)", 1e-6, 1e12, unit="rad"),
    ParamSpec("lqr_beam_energy_weight", "float", "LQR: weight of the beams' modal energy (q'^2 + w^2 q^2 per mode), per V^2", 0.0, 1e9),
    ParamSpec("lqr_volt_tol", "float", "LQR: command (from its equilibrium) that costs one unit", 1e-3, 100.0, unit="V"),
    ParamSpec("lqr_volt_rate_tol", "float", "LQR: command rate that costs one unit (the roll-off: lower is smoother)", 1.0, 1e6, unit="V/s"),
    ParamSpec("kf_torque_noise", "float", "Kalman filter: white hub-torque process noise intensity", 0.0, 10.0, unit="N m sqrt(s)"),
    ParamSpec("kf_beam_noise", "float", "Kalman filter: white modal-force noise intensity on each modelled beam mode", 0.0, 10.0, unit="sqrt(s)/s^2"),
    ParamSpec("kf_disturbance_rate", "float", "Kalman filter: random-walk intensity of the hub disturbance torque", 1e-6, 100.0, unit="N m/sqrt(s)"),
    ParamSpec("kf_encoder_noise", "float", "Kalman filter: encoder measurement noise, in encoder counts RMS", 0.05, 100.0, unit="counts"),
    ParamSpec("kf_encoder_deadband", "float", "Estimator: encoder innovation dead band (half-width, counts): the hub lies anywhere within its count", 0.0, 2.0, unit="counts"),
    ParamSpec("kf_strain_noise", "float", "Kalman filter: mean-strain measurement noise incl. unmodelled modes (set far above the gauges' own to keep the ~20/39 Hz modes out)", 1e-9, 1e-3),
    ParamSpec("coulomb_ff_ratio", "float", "Coulomb feed-forward as a fraction of the rig's sliding friction level", 0.0, 2.0),
    ParamSpec("coulomb_ff_velocity", "float", "Velocity scale of the feed-forward's tanh", 1e-5, 1.0, unit="rad/s"),
    ParamSpec("settle_angle_tol", "float", "status 'settled': estimated hub error below this after the slew", 0.0, 1.0, unit="rad"),
    ParamSpec("settle_strain_tol", "float", "status 'settled': |mean strain| (filtered peak) below this after the slew", 0.0, 1e-3),
    ParamSpec("loop_latency", "float", "Time from a sample to the instant its command reaches the motor, designed for "
              "(whole samples; 0: the command acts over the sample's own period)", 0.0, 0.05, unit="s"),
)


# ---------------------------------------------------------------------------------
# design (pure functions of the rig and the parameters)
# ---------------------------------------------------------------------------------
def symmetric_model(rig: Rig, n_modes: int, condition: str = "free", *, model: HubBeamModel | None = None, **kw):
    """The hub-turning (symmetric, ``q_A = q_B``) part of the nominal linear model.

    Returns ``(A, B, C, model)``: continuous ``A`` (2(1+n) square), ``B`` with
    columns [voltage, hub torque], ``C`` with rows [hub angle, mean strain,
    spot x], and the :class:`HubBeamModel`. States are
    ``[theta, qs_1..qs_n, theta', qs_1'..qs_n']`` with ``qs_i`` the common
    modal coordinate of both beams. ``model`` reuses an already built
    :class:`HubBeamModel` of ``rig`` with ``n_modes`` modes.
    """
    m = model if model is not None else HubBeamModel(rig, n_modes)
    if m.n_modes != n_modes:
        raise ValueError(f"model has {m.n_modes} modes per beam, not {n_modes}")
    lm = m.linear(condition, **kw)
    n = n_modes
    if condition == "clamped":
        raise ValueError("the symmetric model needs the hub's coordinate: use 'free' or 'spring'")
    Tq = np.zeros((m.ndof, 1 + n))
    Tq[0, 0] = 1.0
    for i in range(n):
        Tq[1 + i, 1 + i] = 1.0
        Tq[1 + n + i, 1 + i] = 1.0
    T = sla.block_diag(Tq, Tq)
    Ti = np.linalg.pinv(T)
    A = Ti @ lm.A @ T
    B = Ti @ lm.B
    Cf = lm.C @ T
    C = np.vstack([Cf[0], 0.5 * (Cf[1] + Cf[2]), Cf[3]])
    return A, B, C, m


class CoarseDesign:
    """The coarse controller's matrices, computed once from the rig and parameters.

    Attributes (discrete, period ``dt``; ``ns`` states of the design model)
    ------------------------------------------------------------------------
    Ad, Bv, Bt : the design model: states ``x``, voltage and hub-torque columns
    C : (2, ns) rows [hub angle, mean strain]; Cspot : (ns,) the spot row
    Kx, Kv : LQR gains of the rate-weighted regulator. Its state is
        ``[x - x_ref, v_prev - v_eq]`` (``v_prev`` the command applied over
        the previous sample), its input the command increment, so that
        ``v_k = v_{k-1} + dv_eq - Kx (x - x_ref) - Kv (v_{k-1} - v_eq + d / g)``
        (``v_eq`` the reference's command with its Coulomb feed-forward, ``d``
        the disturbance estimate, ``g`` the motor gain K_t/R):
        the feedback reaches the motor through a first-order low-pass
        (pole ``1 - Kv``), the roll-off above the modelled modes.
    Aa, Ca, Mk : the estimator's augmented model (``x`` and the disturbance
        torque) and its current-estimate Kalman gain, shape (ns+1, 2)
    u_unit, x_unit : the unit-slew reference command (N,) and state (N+1, ns)
    """

    def __init__(self, rig: Rig, p: Mapping[str, Any]) -> None:
        self.rig = rig
        dt = rig.dt
        self.dt = dt
        n = int(p["design_modes"])
        self.n = n
        A, B, C, m = symmetric_model(rig, n, "free")
        self.model = m
        ns = A.shape[0]
        self.ns = ns
        Ad, Bd = zoh(A, B, dt)
        self.Ad, self.Bv, self.Bt = Ad, Bd[:, 0].copy(), Bd[:, 1].copy()
        self.C = C[:2].copy()
        self.Cspot = C[2].copy()
        # ---- LQR on line of sight, hub angle and modal energy, with the command as a state
        w = m.beam.omega[:n]
        cpos = np.zeros(ns)
        cpos[: 1 + n] = self.Cspot[: 1 + n]
        cvel = np.zeros(ns)
        cvel[1 + n :] = self.Cspot[: 1 + n]
        Qx = np.outer(cpos, cpos) / p["lqr_spot_tol"] ** 2 + np.outer(cvel, cvel) / p["lqr_spot_rate_tol"] ** 2
        Qx[0, 0] += 1.0 / p["lqr_hub_tol"] ** 2
        ew = float(p["lqr_beam_energy_weight"])
        for i in range(n):
            Qx[1 + i, 1 + i] += ew * w[i] ** 2
            Qx[2 + n + i, 2 + n + i] += ew
        Az = np.block([[Ad, self.Bv[:, None]], [np.zeros((1, ns)), np.ones((1, 1))]])
        Bz = np.concatenate([self.Bv, [1.0]])[:, None]
        Qz = sla.block_diag(Qx, np.array([[1.0 / p["lqr_volt_tol"] ** 2]]))
        Rz = np.array([[1.0 / (p["lqr_volt_rate_tol"] * dt) ** 2]])
        import control  # here, not at import: a design found in the cache never needs it (2-5 s here)

        K, _, E = control.dlqr(Az, Bz, Qz, Rz)
        K = np.asarray(K).ravel()
        self.Kx, self.Kv = K[:ns].copy(), float(K[ns])
        self.regulator_poles = np.asarray(E)
        # ---- Kalman filter: state and a random-walk hub-torque disturbance
        na = ns + 1
        Aa = np.zeros((na, na))
        Aa[:ns, :ns] = Ad
        Aa[:ns, ns] = self.Bt
        Aa[ns, ns] = 1.0
        Ca = np.hstack([self.C, np.zeros((2, 1))])
        # process noise: hub torque, disturbance random walk, and a modal force on each beam mode
        G = np.zeros((na, 2 + n))
        G[:ns, 0] = self.Bt
        G[ns, 1] = 1.0
        Bq = np.zeros((ns, n))  # unit modal force on mode i of both beams (symmetric)
        Mi = np.linalg.inv(m.M)
        for i in range(n):
            f = np.zeros(m.ndof)
            f[1 + i] = 1.0
            f[1 + n + i] = 1.0
            acc = Mi @ f
            Bq[1 + n :, i] = [acc[0]] + list(acc[1 : 1 + n])
        Bqd = zoh(A, Bq, dt)[1]
        G[:ns, 2:] = Bqd
        QN = np.diag([p["kf_torque_noise"] ** 2 / dt + 1e-18, p["kf_disturbance_rate"] ** 2 * dt] + [p["kf_beam_noise"] ** 2 / dt + 1e-18] * n)
        RN = np.diag([(p["kf_encoder_noise"] * rig.encoder_resolution) ** 2, p["kf_strain_noise"] ** 2])
        _, P, Ee = control.dlqe(Aa, G, Ca, QN, RN)
        P = np.asarray(P)
        self.Aa, self.Ca = Aa, Ca
        self.Mk = P @ Ca.T @ np.linalg.inv(Ca @ P @ Ca.T + RN)
        self.estimator_poles = np.asarray(Ee)
        # ---- the unit rest-to-rest reference
        self.N = max(2, int(round(p["slew_time"] / dt)))
        self.u_unit, self.x_unit = self._unit_reference(int(p["ref_knots"]))

    def _unit_reference(self, knots: int) -> tuple[np.ndarray, np.ndarray]:
        """Least-slope piecewise-linear command moving the model by 1 rad, rest to rest."""
        N, Ad, Bv, ns = self.N, self.Ad, self.Bv, self.ns
        # interpolation basis: interior knots only, u = 0 at both ends
        tk = np.linspace(0.0, 1.0, knots + 2)
        s = (np.arange(N) + 0.5) / N
        Phi = np.empty((N, knots))
        for j in range(knots):
            e = np.zeros(knots + 2)
            e[j + 1] = 1.0
            Phi[:, j] = np.interp(s, tk, e)
        # terminal state of each sample's unit input: W[k] = Ad^(N-1-k) Bv
        W = np.empty((N, ns))
        v = Bv.copy()
        for k in range(N - 1, -1, -1):
            W[k] = v
            v = Ad @ v
        G = W.T @ Phi  # (ns, knots)
        target = np.zeros(ns)
        target[0] = 1.0
        # objective: sum of squared knot differences (slope), u = 0 at the ends
        Dm = np.diff(np.eye(knots + 2), axis=0)[:, 1:-1]
        H = Dm.T @ Dm
        # equality-constrained least squares (KKT)
        kkt = np.block([[2 * H, G.T], [G, np.zeros((ns, ns))]])
        rhs = np.concatenate([np.zeros(knots), target])
        sol = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
        u = Phi @ sol[:knots]
        x = np.empty((N + 1, ns))
        x[0] = 0.0
        for k in range(N):
            x[k + 1] = Ad @ x[k] + Bv * u[k]
        return u, x


def closed_loop_poles(
    d: "CoarseDesign",
    n_modes: int = 5,
    condition: str = "free",
    *,
    encoder_sees: bool = True,
    plant_rig: Rig | None = None,
    plant_model: HubBeamModel | None = None,
    **kw,
) -> np.ndarray:
    """Poles (continuous equivalents, rad/s) of the coarse LQG closed around a linear plant.

    The plant is the symmetric part of the nominal model with ``n_modes``
    cantilever modes per beam (5: the stand-in's, with the ~20 and ~39 Hz
    modes the design lacks) in ``condition`` ('free' or 'spring', keywords as
    :meth:`HubBeamModel.linear`: e.g. ``k_spring`` for a stuck hub), sampled
    with ZOH at the design's rate; the controller is the one
    :class:`CoarseController` runs, linearised (no feed-forward, reference at
    rest). A pole with positive real part means the loop is unstable.
    ``encoder_sees=False`` cuts the encoder path: a hub stuck on its
    presliding spring moves far less than one count, so the encoder reads a
    constant while the gauges still see the beams. ``plant_rig`` closes the
    loop around another rig (e.g. a stiffer beam) than the one designed for;
    ``plant_model`` reuses a built :class:`HubBeamModel` of it (saves ~0.2 s).
    """
    A, B, C, _ = symmetric_model(plant_rig if plant_rig is not None else d.rig, n_modes, condition, model=plant_model, **kw)
    Ap, Bp = zoh(A, B[:, :1], d.dt)
    Cp = C[:2].copy()
    if not encoder_sees:
        Cp[0] = 0.0
    ns, na = d.ns, d.ns + 1
    # controller state xi = [prior estimate (na), previous command]; input y; output v
    F = np.hstack([np.eye(na) - d.Mk @ d.Ca, np.zeros((na, 1))])
    Kxd = np.concatenate([d.Kx, [d.Kv / d.rig.motor_gain]])[None, :]
    ev = np.zeros((1, na + 1))
    ev[0, na] = 1.0
    Cc = (1.0 - d.Kv) * ev - Kxd @ F
    Dc = -Kxd @ d.Mk
    Ba = np.concatenate([d.Bv, [0.0]])[:, None]
    Ac = np.vstack([d.Aa @ F + Ba @ Cc, Cc])
    Bc = np.vstack([d.Aa @ d.Mk + Ba @ Dc, Dc])
    Acl = np.block([[Ap + Bp @ Dc @ Cp, Bp @ Cc], [Bc @ Cp, Ac]])
    z = np.linalg.eigvals(Acl).astype(complex)
    return np.log(z) / d.dt


def _params(params: Mapping[str, Any] | None) -> dict[str, Any]:
    base = node_defaults(NODE_NAME, PARAMS, subset=True)
    if params:
        base.update(check_params(NODE_NAME, PARAMS, params))
    return base


def design(rig: Rig | Mapping[str, Any] | None = None, params: Mapping[str, Any] | None = None) -> CoarseDesign:
    """Build the coarse design (matrices, unit reference) for a rig and parameter values."""
    r = rig if isinstance(rig, Rig) else load_rig(rig)
    return cached_design(r, _params(params))


def cached_design(rig: Rig, params: Mapping[str, Any]) -> CoarseDesign:
    """:class:`CoarseDesign` for (rig, params), from the design cache when it was computed before."""
    from .. import design_cache
    from ..rig import beam, model, params as rig_params

    p = dict(params)
    return design_cache.cached("coarse-design", [rig.to_dict(), p], lambda: CoarseDesign(rig, p),
                               [__file__, beam.__file__, model.__file__, rig_params.__file__])


# ---------------------------------------------------------------------------------
# the stepwise controller
# ---------------------------------------------------------------------------------
class CoarseController:
    """The coarse pointing stage (encoder + mean strain LQG on a shaped slew).

    Parameters
    ----------
    rig : Rig or dict
        The rig (``load_rig()``); all physical numbers come from it.
    params : mapping, optional
        Parameter values overriding ``config/coarse_controller.yaml``
        (names and ranges: :data:`PARAMS`).

    Notes
    -----
    Sample ``k`` is handled by ``step(t_k, ...)`` (measurement update, command
    for ``[t_k, t_k+1)``) then ``track(u_applied_k)``; the time update with
    the applied command happens at the next ``step``.
    """

    def __init__(self, rig: Rig | Mapping[str, Any], params: Mapping[str, Any] | None = None) -> None:
        self.rig = rig if isinstance(rig, Rig) else load_rig(rig)
        self.params = _params(params)
        self.d = cached_design(self.rig, self.params)
        r = self.rig
        self._gm = r.motor_gain
        self._ff_torque = self.params["coulomb_ff_ratio"] * r.coulomb
        self._ff_vel = self.params["coulomb_ff_velocity"]
        ns = self.d.ns
        self._xa = np.zeros(ns + 1)  # posterior estimate [x, disturbance torque]
        self._primed = False
        self._u_cmd = 0.0  # last command returned
        self._u_applied: float | None = None  # set by track() since the last step
        self._tau_model = 0.0  # friction torque the model assumed over the last sample
        self._active = False
        self._t0 = 0.0
        self._theta0 = 0.0
        self._delta = 0.0
        self._target = 0.0
        self._k = 0
        self._t = float("nan")
        self._strain_env = 0.0
        self._env_decay = math.exp(-self.d.dt / 0.5)
        self._saturated = False
        self._v_prev = 0.0  # command applied over the previous sample
        self._enc_band = self.params["kf_encoder_deadband"] * self.rig.encoder_resolution
        self._veq_prev = 0.0  # the reference's equilibrium command at the previous sample
        # the 1 kHz step's constants, from the design: input vectors padded to the augmented
        # state, the gain's columns, and Kx applied to the unit reference once for all k
        d = self.d
        self._Bva = np.concatenate([d.Bv, [0.0]])
        self._Bta = np.concatenate([d.Bt, [0.0]])
        self._Mk0 = np.ascontiguousarray(d.Mk[:, 0])
        self._Mk1 = np.ascontiguousarray(d.Mk[:, 1])
        self._Kxa = np.concatenate([d.Kx, [0.0]])
        self._kx_unit = (d.x_unit @ d.Kx).tolist()
        self._w_unit = d.x_unit[:, 1 + d.n].tolist()
        self._kx0 = float(d.Kx[0])
        # loop latency: the command of sample k acts over [t_{k+L}, t_{k+L+1}) (L whole samples)
        self._L = int(round(self.params["loop_latency"] / d.dt))
        if self._L:
            from collections import deque

            self._hist: Any = deque(maxlen=2 * self._L + 3)  # (index, command, model friction) of the last samples
            self._k_last = 0
            self._tracked: dict[int, float] = {}  # sample index -> command really applied (motor/cmd)
            self._AaP = [np.linalg.matrix_power(d.Aa, j) for j in range(self._L + 1)]

    # -- commands -------------------------------------------------------------
    def start(self, t: float, hub_angle: float, target_angle: float = 0.0) -> None:
        """Plan a rest-to-rest slew from the hub's present angle to ``target_angle`` (rad), from time ``t``.

        The slew starts from the estimated hub angle when the estimator has
        been running (it has seen every sample through :meth:`step`), else from
        ``hub_angle``. The disturbance estimate is kept, so a restart while
        the hub is at rest continues from the command last applied. A start
        while a slew is in progress retargets that slew (same start and time
        base, new end): the reference then moves only by the change of target.
        """
        if not (math.isfinite(t) and math.isfinite(hub_angle) and math.isfinite(target_angle)):
            raise ValueError("CoarseController.start needs finite t, hub_angle and target_angle")
        if self._active and self._k < self.d.N:
            self._target = float(target_angle)
            self._delta = self._target - self._theta0
            return
        if not self._primed:
            self._init_estimate(hub_angle)
        self._theta0 = float(self._xa[0])
        self._target = float(target_angle)
        self._delta = self._target - self._theta0
        self._t0 = float(t)
        self._k = 0
        self._veq_prev = 0.0
        self._active = True

    def stop(self) -> None:
        """Stop driving (``step`` returns 0 V); the estimator keeps running."""
        self._active = False

    def reset(self) -> None:
        """Forget the estimate (next ``step`` re-initialises it at rest) and stop."""
        self._active = False
        self._primed = False
        self._xa[:] = 0.0
        self._u_applied = None
        self._u_cmd = 0.0
        self._v_prev = 0.0
        self._veq_prev = 0.0
        if self._L:
            self._hist.clear()
            self._tracked.clear()

    # -- the sample ------------------------------------------------------------
    def step(self, t: float, hub_angle: float, strain_a: float, strain_b: float) -> float:
        """One sample: measurement update, then the command (V) for ``[t, t + dt)``.

        Returns 0.0 while not started. A non-finite measurement skips the
        update and returns NaN while active (the supervisor faults on it).
        """
        d = self.d
        y0 = float(hub_angle)
        y1 = 0.5 * (float(strain_a) + float(strain_b))
        if not (math.isfinite(y0) and math.isfinite(y1)):
            self._u_applied = None
            return float("nan") if self._active else 0.0
        if self._L:
            return self._step_latency(t, y0, y1)
        if not self._primed:
            self._init_estimate(float(hub_angle))
        else:
            # time update with the command actually applied over the last sample
            if self._u_applied is not None:
                self._v_prev = self._u_applied
            else:
                self._v_prev = self._u_cmd
            # (the input vectors padded to the augmented state: one fused update, no slice copies)
            self._xa = d.Aa @ self._xa + self._Bva * self._v_prev - self._Bta * self._tau_model
        self._u_applied = None
        self._measure(t, y0, y1)
        if not self._active:
            self._tau_model = 0.0
            self._veq_prev = 0.0
            self._u_cmd = 0.0
            return 0.0
        k = int(round((t - self._t0) / d.dt))
        k = min(max(k, 0), d.N)
        self._k = k
        delta = self._delta
        # the reference x_r = delta x_unit[k] + theta0 e_0, and Kx x_r from its precomputed parts
        ur = delta * float(d.u_unit[k]) if k < d.N else 0.0
        w_ref = delta * self._w_unit[k]  # reference hub rate
        tau_c = self._ff_torque * math.tanh(w_ref / self._ff_vel)
        self._tau_model = tau_c
        v_eq = ur + tau_c / self._gm  # the command the model needs on the reference
        xa = self._xa
        kx_x, dist = float(self._Kxa @ xa), float(xa[d.ns])
        kx_r = delta * self._kx_unit[k] + self._theta0 * self._kx0
        e_v = self._v_prev - self._veq_prev + dist / self._gm
        u = self._v_prev + (v_eq - self._veq_prev) - (kx_x - kx_r) - d.Kv * e_v
        self._veq_prev = v_eq
        lim = self.rig.v_max
        self._saturated = abs(u) > lim
        u = max(-lim, min(lim, u))
        self._u_cmd = u
        return u

    def _measure(self, t: float, y0: float, y1: float) -> None:
        """The Kalman filter's measurement update (encoder angle ``y0``, mean strain ``y1``) and the strain envelope."""
        d = self.d
        xa = self._xa
        c0, c1 = (d.Ca @ xa).tolist()
        e0, e1 = y0 - c0, y1 - c1
        # the encoder reading says only that the hub lies within its count: no correction
        # while the estimate is inside that band (a quantised measurement, not a noisy one)
        e0 = e0 - max(-self._enc_band, min(self._enc_band, e0))
        self._xa = xa + self._Mk0 * e0 + self._Mk1 * e1
        self._t = float(t)
        self._strain_env = max(abs(y1), self._strain_env * self._env_decay)

    def _step_latency(self, t: float, y0: float, y1: float) -> float:
        """:meth:`step` for a loop latency of ``L`` samples: the command of sample k acts L samples later.

        The estimator's time update uses the command that really acted over the
        last period (the one of sample k-1-L: as tracked from ``motor/cmd`` by its
        stamp, else this controller's own); the regulator acts on the state
        predicted L samples ahead through the commands already sent and not yet
        acting, against the reference L samples ahead: the LQR of the model with
        its input delay (a predictor), so that the delay costs no phase.
        """
        d, L = self.d, self._L
        k_now = int(round(t / d.dt))
        if not self._primed or not (0 < k_now - self._k_last <= 2 * L + 2):
            if not self._primed:
                self._init_estimate(y0)
            self._hist.clear()
        else:
            # one time update per period since the last step (a sample that never came is not lost
            # time): over [t_i, t_i+1) acts the command of sample i - L
            for i in range(self._k_last, k_now):
                v, tau = self._acting(i - L)
                self._xa = d.Aa @ self._xa + self._Bva * v - self._Bta * tau
        self._k_last = k_now
        self._measure(t, y0, y1)
        for old in [i for i in self._tracked if i < k_now - 2 * L - 2]:
            del self._tracked[old]
        if not self._active:
            self._veq_prev = 0.0
            self._u_cmd = 0.0
            self._hist.append((k_now, 0.0, 0.0))
            return 0.0
        # the state L samples ahead: the commands of samples k-L .. k-1 act over [t_k, t_k+L)
        xp = self._AaP[L] @ self._xa
        for j in range(L):
            v, tau = self._acting(k_now - L + j)
            xp = xp + self._AaP[L - 1 - j] @ (self._Bva * v - self._Bta * tau)
        k = int(round((t - self._t0) / d.dt))
        self._k = min(max(k, 0), d.N)
        kr = min(max(k + L, 0), d.N)  # the reference where this command will act
        delta = self._delta
        ur = delta * float(d.u_unit[kr]) if kr < d.N else 0.0
        w_ref = delta * self._w_unit[kr]
        tau_c = self._ff_torque * math.tanh(w_ref / self._ff_vel)
        v_eq = ur + tau_c / self._gm
        kx_x, dist = float(self._Kxa @ xp), float(xp[d.ns])
        kx_r = delta * self._kx_unit[kr] + self._theta0 * self._kx0
        v_last = self._command_of(k_now - 1)  # the command sent just before: the regulator's command state
        e_v = v_last - self._veq_prev + dist / self._gm
        u = v_last + (v_eq - self._veq_prev) - (kx_x - kx_r) - d.Kv * e_v
        self._veq_prev = v_eq
        lim = self.rig.v_max
        self._saturated = abs(u) > lim
        u = max(-lim, min(lim, u))
        self._u_cmd = u
        self._v_prev = v_last
        self._hist.append((k_now, u, tau_c))
        return u

    def _own(self, i: int) -> tuple[float, float] | None:
        for j, v, tau in reversed(self._hist):
            if j == i:
                return v, tau
            if j < i:
                break
        return None

    def _command_of(self, i: int) -> float:
        """The command sent for sample ``i``: as applied (tracked), else this controller's own."""
        if i in self._tracked:
            return self._tracked[i]
        own = self._own(i)
        return own[0] if own is not None else self._u_cmd

    def _acting(self, i: int) -> tuple[float, float]:
        """(command, model friction torque) of sample ``i``, which acts L samples after it."""
        own = self._own(i)
        tau = own[1] if own is not None else 0.0
        if i in self._tracked:
            return self._tracked[i], tau
        return (own[0] if own is not None else 0.0), tau

    def track(self, u_applied: float, t: float | None = None) -> None:
        """The command actually applied (V), for the estimator: of the present sample, or of the sample at ``t``.

        Call every sample, whichever stage drives; a non-finite value is
        ignored (the controller's own command is assumed). With a loop latency
        the applied command reaches this controller late: pass the sample time
        ``t`` of the command (its stamp) so that it is used for its own sample.
        """
        u = float(u_applied)
        if math.isfinite(u):
            u = max(-self.rig.v_max, min(self.rig.v_max, u))
            if self._L:  # by sample: of the sample at t, else of the present one (the last step's)
                self._tracked[int(round(t / self.d.dt)) if t is not None else self._k_last] = u
            else:
                self._u_applied = u

    # -- introspection -----------------------------------------------------------
    @property
    def active(self) -> bool:
        return self._active

    @property
    def slew_done(self) -> bool:
        """True once the reference has reached its end (the slew's time is over)."""
        return self._active and self._k >= self.d.N

    def estimate(self) -> dict[str, float]:
        """The estimator's present values: hub angle and rate, mean strain, disturbance torque."""
        d = self.d
        x = self._xa
        n = d.n
        return {
            "hub_angle": float(x[0]),
            "hub_rate": float(x[1 + n]),
            "mean_strain": float(d.C[1] @ x[: d.ns]),
            "spot": float(d.Cspot @ x[: d.ns]),
            "disturbance_torque": float(x[d.ns]),
        }

    def status(self) -> dict[str, Any]:
        """A summary for the supervisor, diagnostics and logs (plain values)."""
        d = self.d
        e = self.estimate()
        settled = bool(
            self.slew_done
            and abs(e["hub_angle"] - self._target) <= self.params["settle_angle_tol"]
            and self._strain_env <= self.params["settle_strain_tol"]
        )
        return {
            "active": self._active,
            "progress": (self._k / d.N) if self._active else 0.0,
            "slew_done": self.slew_done,
            "settled": settled,
            "target_angle": self._target,
            "start_angle": self._theta0,
            "hub_angle_est": e["hub_angle"],
            "hub_rate_est": e["hub_rate"],
            "spot_est": e["spot"],
            "disturbance_torque": e["disturbance_torque"],
            "strain_envelope": self._strain_env,
            "last_command": self._u_cmd,
            "saturated": self._saturated,
        }

    # -- helpers -------------------------------------------------------------------
    def _init_estimate(self, hub_angle: float) -> None:
        self._xa[:] = 0.0
        self._xa[0] = float(hub_angle)
        self._primed = True
        self._tau_model = 0.0
