"""Physics of the hub-beam model against the datasheet and classical results."""

import numpy as np
import pytest
import scipy.linalg as sla

from hubbeam_ros.rig import HubBeamModel, cantilever_modes, load_rig, mode_table, zoh

RIG = load_rig()


@pytest.fixture(scope="module")
def model():
    return HubBeamModel(RIG, 2)


def test_bare_cantilever_wavenumbers_are_classical():
    # Euler-Bernoulli clamped-free: beta L = 1.87510, 4.69409, 7.85476 (to 5 digits)
    m = cantilever_modes(1.0, RIG.EI, RIG.mu, 0.0, 0.9, 3)
    np.testing.assert_allclose(m.beta * 1.0, [1.87510, 4.69409, 7.85476], atol=2e-5)


def test_cantilever_with_diode_mass_matches_datasheet():
    # datasheet: the beams as cantilevers with the diode mass ring at 1.00 and 6.78 Hz
    m = cantilever_modes(RIG.L, RIG.EI, RIG.mu, RIG.m_d, RIG.x_d, 2)
    np.testing.assert_allclose(m.hz, [1.00, 6.78], rtol=0.01)
    # adding a mass lowers every frequency (Rayleigh)
    bare = cantilever_modes(RIG.L, RIG.EI, RIG.mu, 0.0, RIG.x_d, 2)
    assert (m.hz < bare.hz).all()


def test_modes_are_mass_orthonormal_and_satisfy_boundary_conditions():
    m = cantilever_modes(RIG.L, RIG.EI, RIG.mu, RIG.m_d, RIG.x_d, 4)
    from hubbeam_ros.rig.beam import _quadrature

    xs, ws = _quadrature(RIG.L, RIG.x_d)
    P = m.shape(xs)
    pd = m.shape(RIG.x_d)
    Mm = RIG.mu * (P.T * ws) @ P + RIG.m_d * np.outer(pd, pd)
    np.testing.assert_allclose(Mm, np.eye(4), atol=1e-8)
    # clamped root: w = w' = 0; free tip: w'' = w''' = 0 (relative to the shape's scale)
    scale = np.abs(P).max(axis=0)
    for d in (0, 1):
        np.testing.assert_allclose(m.shape(0.0, d) / scale, 0, atol=1e-9)
    for d in (2, 3):
        rel = m.shape(RIG.L, d) / (scale * m.beta**d)
        np.testing.assert_allclose(rel, 0, atol=1e-8)


def test_hub_free_frequencies_match_datasheet(model):
    modes = model.modes("free")
    still = [m.hz for m in modes if not m.turns_hub]
    turning = [m.hz for m in modes if m.turns_hub]
    # datasheet two-mode model: hub-still 1.00 and 6.78 Hz, hub-turning 1.43 and ~6.89 Hz, within 1 %
    np.testing.assert_allclose(still, [1.00, 6.78], rtol=0.01)
    np.testing.assert_allclose(turning, [1.43, 6.89], rtol=0.01)


def test_hub_still_modes_are_uncontrollable_and_turning_ones_controllable(model):
    for m in model.modes("free"):
        assert m.controllable == m.turns_hub
        if not m.turns_hub:
            # antisymmetric: strain_a == -strain_b, the hub does not move
            assert abs(m.shape[0]) < 1e-9


def test_hub_clamped_frequencies(model):
    hz = sorted({round(m.hz, 4) for m in model.modes("clamped")})
    np.testing.assert_allclose(hz, [1.00, 6.78], rtol=0.01)


def test_a_stiffer_beam_b_rings_at_the_frequencies_of_a_cantilever_with_its_stiffness():
    # beam B with 1.1 x EI: with the hub clamped the beams decouple, so the clamped modes are
    # beam A's and those of a cantilever solved anew with 1.1 EI (the independent shooting solution)
    s = 1.1
    m = HubBeamModel(RIG, 2, beam_b_stiffness=s)
    hz = sorted(mm.undamped_hz for mm in m.modes("clamped"))
    a = cantilever_modes(RIG.L, RIG.EI, RIG.mu, RIG.m_d, RIG.x_d, 2).hz
    b = cantilever_modes(RIG.L, s * RIG.EI, RIG.mu, RIG.m_d, RIG.x_d, 2).hz
    np.testing.assert_allclose(hz, sorted([*a, *b]), rtol=1e-6)
    # with the hub free, the motor now drives every mode (the beams no longer cancel at the hub),
    # and the asymmetric 1 Hz pair splits; the symmetric rig's hub-still modes stay undriven
    free = m.modes("free")
    assert all(mm.controllable for mm in free)
    assert not all(mm.controllable for mm in HubBeamModel(RIG, 2).modes("free"))
    with pytest.raises(ValueError, match="beam_b_stiffness"):
        HubBeamModel(RIG, 2, beam_b_stiffness=0.0)


def test_spring_limits_recover_free_and_clamped(model):
    # a very soft presliding spring gives the free hub; a very stiff one the clamped hub
    soft = [m.undamped_hz for m in model.modes("spring", k_spring=1e-6, c_spring=0.0)]
    free = [m.undamped_hz for m in model.modes("free")]
    np.testing.assert_allclose(soft[-4:], free, rtol=1e-3)
    stiff = [m.undamped_hz for m in model.modes("spring", k_spring=1e9, c_spring=0.0)]
    np.testing.assert_allclose(stiff[:4], [1.0002, 1.0002, 6.7818, 6.7818], rtol=1e-3)


def test_undamped_model_conserves_energy():
    """With damping and back EMF removed, x' = A x conserves T + V = 1/2 (q'M q' + q K q)."""
    m = HubBeamModel(RIG, 2)
    nd = m.ndof
    Minv = np.linalg.inv(m.M)
    A = np.block([[np.zeros((nd, nd)), np.eye(nd)], [-Minv @ m.K, np.zeros((nd, nd))]])
    E = sla.block_diag(m.K, m.M)
    rng = np.random.default_rng(1)
    x = rng.standard_normal(2 * nd)
    e0 = x @ E @ x
    Phi = sla.expm(A * 0.137)
    for _ in range(200):
        x = Phi @ x
    assert abs(x @ E @ x - e0) / e0 < 1e-9


def test_stuck_hub_static_gain_matches_control_notes(model):
    # CONTROL-NOTES: stuck on its spring, voltage-to-spot gain is about 2.6e-4 m/V at mid-range stiffness
    lm = model.linear("spring")
    dc = -lm.C @ np.linalg.solve(lm.A, lm.B)
    assert dc[3, 0] == pytest.approx(RIG.motor_gain / RIG.presliding_stiffness * RIG.D, rel=0.02)
    assert 2.3e-4 < dc[3, 0] < 2.9e-4


def test_line_of_sight_is_non_minimum_phase(model):
    # CONTROL-NOTES: torque-to-spot zeros near +/-8.6 rad/s and +/-54 rad/s (free hub)
    import control

    sys = model.linear("free").ss()[3, 1]
    z = control.zeros(sys)
    real_z = np.sort(np.abs(z[np.abs(z.imag) < 1e-6 * np.abs(z).max()].real))
    rhp = z[(z.real > 1e-6)]
    assert len(rhp) >= 2, "a right-half-plane zero makes the spot move the wrong way first"
    assert np.min(np.abs(real_z - 8.6)) < 0.5
    assert np.min(np.abs(real_z - 54.0)) < 3.0


def test_zoh_is_exact_for_constant_input(model):
    lm = model.linear("spring")
    Ad, Bd = lm.discretize(1e-3)
    # ten steps of 1 ms equal one step of 10 ms under the same held input
    A10, B10 = zoh(lm.A, lm.B, 1e-2)
    x = np.zeros(lm.A.shape[0])
    u = np.array([1.0, 0.0])
    for _ in range(10):
        x = Ad @ x + Bd @ u
    np.testing.assert_allclose(x, B10 @ u, rtol=1e-9, atol=1e-15)


def test_mode_table_json_keys():
    doc = mode_table(RIG)
    for key in ("hub_free", "hub_spring", "hub_clamped"):
        assert doc[key], key
        hz = [m["hz"] for m in doc[key]]
        assert hz == sorted(hz)
        for m in doc[key]:
            assert {"hz", "turns_hub", "controllable"} <= set(m)


def _fe_cantilever_hz(L, EI, mu, m, x_d, n_el=60, n=3):
    """Independent check: Euler-Bernoulli Hermite finite elements (clamped root), point mass at a node."""
    h = L / n_el
    k = EI / h**3 * np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                              [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]])
    me = mu * h / 420 * np.array([[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                                  [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]])
    N = 2 * (n_el + 1)
    K, M = np.zeros((N, N)), np.zeros((N, N))
    for e in range(n_el):
        i = slice(2 * e, 2 * e + 4)
        K[i, i] += k
        M[i, i] += me
    node = int(round(x_d / h))
    assert abs(node * h - x_d) < 1e-12, "the mass must sit on a node"
    M[2 * node, 2 * node] += m
    w2 = sla.eigh(K[2:, 2:], M[2:, 2:], eigvals_only=True)[:n]
    return np.sqrt(w2) / (2 * np.pi)


@pytest.mark.parametrize("mass_factor", [0.0, 0.5, 1.0, 2.0, 4.0])
def test_cantilever_with_a_point_mass_matches_finite_elements(mass_factor):
    # the exact modes (roots of the matching determinant) against a 60-element Hermite model, whose
    # first three frequencies come within 2.1e-7 of the exact ones at this mesh (0 to 4 diode masses)
    m = mass_factor * RIG.m_d
    hz = cantilever_modes(RIG.L, RIG.EI, RIG.mu, m, RIG.x_d, 3).hz
    np.testing.assert_allclose(hz, _fe_cantilever_hz(RIG.L, RIG.EI, RIG.mu, m, RIG.x_d), rtol=2e-6)
