"""The hybrid plant: stick-slip events, the published frequency shift, determinism, speed-free checks."""

import numpy as np
import pytest

from hubbeam_ros.rig import (
    HubBeamModel, HubBeamPlant, NominalFriction, SpringStiction, StrainGauges, draw_friction,
    friction_from_spec, load_rig, load_rig_dict, make_standin, simulate, standin_from_settings,
)

RIG = load_rig()
DT = RIG.dt


def dominant_hz(x, lo=0.3, hi=3.0):
    """Peak of the Hann-windowed, zero-padded spectrum between lo and hi Hz."""
    x = np.asarray(x) - np.mean(x)
    N = 1 << 18
    F = np.abs(np.fft.rfft(x * np.hanning(len(x)), N))
    f = np.fft.rfftfreq(N, DT)
    m = (f > lo) & (f < hi)
    return f[m][np.argmax(F[m])]


def pulse_experiment(plant, T=14.0, volts=1.0, width=3.0):
    v = np.zeros(int(T / DT))
    v[: int(width / DT)] = volts
    return v, simulate(plant, v, DT, hub_angle=0.0)


def last_motion(o, thresh=1e-3):
    return o["t"][np.nonzero(np.abs(o["hub_rate"]) > thresh)[0][-1]]


@pytest.mark.parametrize("seed", [0, 7])
def test_published_frequency_shift_on_hysteretic_standin(seed):
    """Datasheet reference: sliding, the strain rings at the hub-free 1.43 Hz; stuck, at the
    cantilever 1.0 Hz. Estimated from the simulated gauge readings (noise and A/D included)."""
    plant = make_standin(load_rig_dict(), seed)
    v, o = pulse_experiment(plant)
    gauges = StrainGauges.from_rig(RIG, np.random.default_rng(seed))
    sa = gauges.read(o["strain_a"])
    t = o["t"]
    t_stick = last_motion(o)
    assert 3.0 < t_stick < 12.0, "the hub must slide during the pulse and stick after it"
    f_slide = dominant_hz(sa[(t > 0.5) & (t < 3.0)])
    f_stuck = dominant_hz(sa[t > t_stick + 0.5])
    print(f"seed {seed}: strain rings at {f_slide:.3f} Hz sliding, {f_stuck:.3f} Hz stuck (hub sticks at {t_stick:.2f} s)")
    # frequency resolution of a 2.5 s window is ~0.4 Hz raw, the padded peak is far finer;
    # 3 % separates 1.43 from 1.0 with a wide margin
    assert f_slide == pytest.approx(1.43, rel=0.03)
    assert f_stuck == pytest.approx(1.00, rel=0.03)
    assert plant.is_stuck()


def test_nominal_law_never_sticks():
    plant = HubBeamPlant(RIG, n_modes=5, geometry="exact")  # nominal sliding law
    v, o = pulse_experiment(plant, T=14.0)
    assert not o["stuck"].any()
    t = o["t"]
    # the hub keeps creeping: the strain still rings near the hub-free frequency, not at 1.0 Hz
    f_late = dominant_hz(o["strain_a"][t > 8.0])
    assert f_late > 1.25


def test_spring_events_are_located_exactly():
    """At break-away the spring torque equals the break-away torque; at stick the velocity is zero."""
    m = HubBeamModel(RIG, 2)
    f = SpringStiction(7500.0, 0.0675, RIG.coulomb, RIG.viscous, m.presliding_damping(7500.0))
    plant = HubBeamPlant(RIG, model=m, friction=f)
    plant.event_log = []
    plant.reset(0.0)
    for k in range(6000):
        plant.advance(1.0 if k < 2000 else -0.3 if k < 2600 else 0.0, DT)
    breaks = [e for e in plant.event_log if e[1] == "break"]
    sticks = [e for e in plant.event_log if e[1] == "stick"]
    assert breaks and sticks
    for _, _, torque in breaks:
        # the state at the located event sits on the surface k_p |theta - anchor| = tau_s
        assert abs(torque) == pytest.approx(f.breakaway, rel=1e-6)
    for _, _, rate in sticks:
        # sticking happens where the hub velocity crosses zero (rates here are ~0.1 rad/s)
        assert abs(rate) < 1e-8
    times = [e[0] for e in plant.event_log]
    assert times == sorted(times)


def test_hybrid_simulation_converges_with_step():
    """Events are located inside steps: 1 ms and 0.25 ms steps give the same trajectory."""
    def run(dt):
        m = HubBeamModel(RIG, 2)
        f = SpringStiction(7500.0, 0.0675, RIG.coulomb, RIG.viscous, m.presliding_damping(7500.0))
        p = HubBeamPlant(RIG, model=m, friction=f)
        v = np.zeros(int(6.0 / dt))
        v[: int(1.0 / dt)] = 1.0
        o = simulate(p, v, dt, hub_angle=0.0)
        return o["hub_angle"][:: int(round(DT / dt))], o["strain_a"][:: int(round(DT / dt))]

    th1, s1 = run(DT)
    th4, s4 = run(DT / 4)
    assert np.max(np.abs(th1 - th4)) < 1e-6 * np.max(np.abs(th1))
    assert np.max(np.abs(s1 - s4)) < 1e-3 * np.max(np.abs(s1))


def test_simulation_is_deterministic_and_follows_the_plugin_contract():
    a = make_standin(load_rig_dict(), 3)
    b = make_standin(load_rig_dict(), 3)
    for p in (a, b):
        p.reset(0.01)
        for k in range(500):
            p.advance(0.5 * np.sin(k / 50), DT)
    oa, ob = a.outputs(), b.outputs()
    assert oa == ob
    assert set(oa) == {"hub_angle", "strain_a", "strain_b", "spot_x", "spot_y"}


def test_standin_friction_is_drawn_across_datasheet_ranges():
    draws = [draw_friction(RIG, s) for s in range(200)]
    r = np.array([d["breakaway_ratio"] for d in draws])
    p = np.array([d["presliding"] for d in draws])
    assert r.min() >= 1.1 and r.max() <= 1.6 and r.max() - r.min() > 0.4
    assert p.min() >= 3e-6 and p.max() <= 30e-6 and p.max() / p.min() > 5


def test_fitted_spring_model_reproduces_stuck_response_better_than_nominal():
    """Acceptance (issue 2): the spring model, k_p and break-away fitted to the hysteretic
    stand-in's readings, reproduces the strain after sticking much better than the nominal model."""
    from hubbeam_ros.gap.stiction_fit import fit_spring_stiction, relative_rms

    real = make_standin(load_rig_dict(), 5)
    v, o = pulse_experiment(real, T=10.0)
    g = StrainGauges.from_rig(RIG, np.random.default_rng(5))
    s_meas = 0.5 * (g.read(o["strain_a"]) + g.read(o["strain_b"]))
    k_stick = int(last_motion(o) / DT)
    window = slice(k_stick, len(v))
    fit = fit_spring_stiction(RIG, v, s_meas, window, max_evaluations=30)
    nominal = simulate(HubBeamPlant(RIG), v, DT, hub_angle=0.0)
    e_nom = relative_rms(0.5 * (nominal["strain_a"] + nominal["strain_b"])[window], s_meas[window])
    print(f"after sticking: spring-model error {fit.error:.3f}, nominal error {e_nom:.3f}"
          f" (relative RMS strain); fitted k_p {fit.k_p:.0f} N m/rad, break-away {fit.breakaway:.4f} N m")
    assert fit.error < 0.3 * e_nom
    assert fit.error < 0.3


def test_step_matrices_of_any_length_agree_with_the_matrix_exponential():
    """StepMatrices (flows composed from powers of two of 1 us, and the modal flow of a state) against
    scipy's expm of each length."""
    from hubbeam_ros.rig import load_rig_dict, make_standin
    from hubbeam_ros.rig.model import StepMatrices, zoh

    lin = make_standin(load_rig_dict(), 0)._lin_slide  # 5 modes per beam: the stiffest system here
    st = StepMatrices(lin.A, lin.B)
    rng = np.random.default_rng(3)
    for h in [*rng.uniform(1e-6, 3e-3, 60), 1e-3, 3.7e-7, 0.05]:
        P, G = st(h)
        P0, G0 = zoh(lin.A, lin.B, h)
        assert np.abs(P - P0).max() <= 1e-12 * np.abs(P0).max(), h
        assert np.abs(G - G0).max() <= 1e-12 * np.abs(G0).max(), h
        x, u = rng.normal(size=len(P0)), rng.normal(size=G0.shape[1])
        y0 = P0 @ x + G0 @ u
        assert np.abs(st.flow(h, x, u) - y0).max() <= 1e-12 * np.abs(y0).max(), h  # the modal form


def test_a_jittered_step_costs_no_matrix_exponential_per_tick(monkeypatch):
    """1 ms +- 0.2 ms steps (a real timer): a bounded number of exponentials, not one per tick."""
    import scipy.linalg as sla

    from hubbeam_ros.rig import load_rig_dict, make_standin

    calls = [0]
    real = sla.expm

    def counting(a):
        calls[0] += 1
        return real(a)

    monkeypatch.setattr(sla, "expm", counting)
    plant = make_standin(load_rig_dict(), 0)
    plant.reset(0.3)
    rng = np.random.default_rng(4)
    for k, h in enumerate(1e-3 + rng.uniform(-2e-4, 2e-4, 2000)):
        plant.advance(2.0 * np.sin(k * 3e-3), h)
    assert calls[0] <= 40, calls[0]  # the powers of two up to the longest step, per linear phase


def _plant_of(kind):
    from hubbeam_ros.rig import load_rig, load_rig_dict, make_standin
    from hubbeam_ros.rig.friction import SpringStiction
    from hubbeam_ros.rig.plant import HubBeamPlant

    if kind == "lugre":
        return make_standin(load_rig_dict(), 0)
    rig = load_rig()
    if kind == "spring":
        p = HubBeamPlant(rig)
        return HubBeamPlant(rig, friction=SpringStiction.from_rig(rig, p.model.J_total))
    return HubBeamPlant(rig)


@pytest.mark.parametrize("standin", ["lugre", "spring", "nominal"])
def test_a_period_cut_into_two_uneven_steps_follows_the_same_physics(standin):
    """A real timer's jitter: each 1 ms period of a stick-slip run (a 2 V pulse, then rest) cut at a random
    point into two steps of the same command. The LuGre stand-in then integrates a sub-step remainder
    through the modal flow, the spring-stiction and the nominal plants their phases through it: the hub
    angle and the gauge must stay with the whole-period run (the LuGre sub-steps differ, so to its
    integration error, and the spring's events are located on each step's own dyadic grid)."""
    rng = np.random.default_rng(5)
    a, b = _plant_of(standin), _plant_of(standin)
    a.reset(0.0)
    b.reset(0.0)
    ya, yb = [], []
    for k in range(3000):
        v = 2.0 if k < 400 else 0.0
        a.advance(v, 1e-3)
        c = rng.uniform(0.05e-3, 0.95e-3)
        b.advance(v, c)
        b.advance(v, 1e-3 - c)
        ya.append((a.outputs()["hub_angle"], a.outputs()["strain_a"]))
        yb.append((b.outputs()["hub_angle"], b.outputs()["strain_a"]))
    ya, yb = np.array(ya), np.array(yb)
    span = np.ptp(ya, axis=0)
    err = np.abs(ya - yb).max(axis=0) / span
    print(f"\n{standin}: hub angle within {err[0]:.1e}, strain within {err[1]:.1e} of their ranges")
    assert span[0] > 0.01 and span[1] > 0  # the pulse slid the hub (it did not stay stuck)
    assert err[0] < 5e-4 and err[1] < 1e-3  # measured: LuGre 2.0e-6 / 9.3e-6, spring 6e-9 / 3e-8, nominal 8.5e-5 / 1.6e-4


def test_a_plant_stepped_at_another_fixed_rate_forms_its_matrices_once(monkeypatch):
    """A fixed 0.5 ms step (not the period) repeats: after its first few steps by the modal flow it is
    stepped by cached matrices, as the period is; the run is the same either way (the flow and the
    matrices agree to rounding: the hub angle after 2 s within 1e-12 of its range of a flow-only run)."""
    from hubbeam_ros.rig.model import StepMatrices

    calls = [0]
    real = StepMatrices.flow

    def counting(self, h, x, u):
        calls[0] += 1
        return real(self, h, x, u)

    a, b = _plant_of("nominal"), _plant_of("nominal")
    for p in (a, b):
        p.reset(0.0)
    monkeypatch.setattr(StepMatrices, "flow", counting)
    for k in range(4000):
        a.advance(2.0 if k < 400 else 0.0, 5e-4)
    assert calls[0] <= 2, calls[0]
    monkeypatch.setattr(b, "_mats", lambda *args: None)  # never cached: every step by the flow
    for k in range(4000):
        b.advance(2.0 if k < 400 else 0.0, 5e-4)
    assert calls[0] > 3000
    ta, tb = a.outputs()["hub_angle"], b.outputs()["hub_angle"]
    assert abs(ta - tb) <= 1e-12 * max(abs(ta), 1e-3), (ta, tb)
