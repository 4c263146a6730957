"""The diagnosis's compiled recursions (hubbeam_ros/gap/kernels.py) against independent references.

- the free-run prediction (``plain_prediction``, through ``free_run``) against the rig's plant stepped
  in Python (``HubBeamPlant``, the nominal tanh friction): the same hub angle, gauges and spot;
- the Kalman pass (``kalman_pass``) against the recursion its docstring states, written out here
  sample by sample on random matrices, with the PSD read on some samples and not on others.
"""

from __future__ import annotations

import numpy as np

from hubbeam_ros.gap import recording_from_outputs
from hubbeam_ros.gap.model import hub_beam_model, nominal_spec
from hubbeam_ros.gap.predict import free_run
from hubbeam_ros.rig import HubBeamPlant, load_rig, simulate

RIG = load_rig()


def test_the_compiled_prediction_follows_the_plant_stepped_in_python():
    """Six seconds of random pulses (up to 3 V) on the nominal model: the compiled free run and the
    plant's own step (its exact hold of each period, friction from the rate at the period's start) give
    the same readings, within 1.2e-5 of each channel's range as measured (tolerance 3e-5): an index,
    sign or friction slip would be of the order of the range."""
    rng = np.random.default_rng(3)
    v = np.zeros(6000)
    for k in range(0, 6000, 500):
        v[k : k + int(rng.integers(50, 200))] = rng.uniform(-3.0, 3.0)
    plant = HubBeamPlant(RIG, model=hub_beam_model(RIG))
    out = simulate(plant, v, RIG.dt, hub_angle=0.0)
    rec = recording_from_outputs(RIG, out, v, None)
    y = free_run(nominal_spec(RIG), rec, np.zeros(10))
    for i, key in enumerate(("hub_angle", "strain_a", "strain_b", "spot_x")):
        ref = np.asarray(out[key])
        assert np.ptp(ref) > 0  # the pulses moved the hub and rang the beams
        assert np.max(np.abs(y[:, i] - ref)) < 3e-5 * np.ptp(ref), key


def test_the_compiled_kalman_pass_is_the_documented_recursion():
    """Random stable matrices, two recordings, 300 samples, the PSD read on about half of them: the
    compiled pass and the recursion written out here agree to rounding (1e-12 of the state's size)."""
    from hubbeam_ros.gap.kernels import kalman_pass

    rng = np.random.default_rng(11)
    F, n, nd = 2, 300, 3
    na = 2 * nd + 1
    Phi = np.stack([np.eye(na) * 0.98 + 0.01 * rng.normal(size=(na, na)) for _ in range(F)])
    PhiT = np.ascontiguousarray(np.transpose(Phi, (0, 2, 1)))
    CaT = rng.normal(size=(F, na, 4))
    KaT = 0.1 * rng.normal(size=(F, 4, na))
    KnT = KaT.copy()
    KnT[:, 3] = 0.0  # no PSD: its innovation weighs nothing
    Yr = rng.normal(size=(n, F, 3, 4))
    UG = rng.normal(size=(n, F, na))
    Gt = rng.normal(size=(F, na))
    fc, vt = np.array([0.05, 0.07]), np.array([0.01, 0.02])
    valid = rng.random((n, F)) < 0.5
    Z0 = rng.normal(size=(F, 3, na))
    Z = Z0.copy()
    out = np.empty((n, F, 3, na))
    E0 = np.empty((n, F, 4))
    kalman_pass(Z, Yr, CaT, KaT, KnT, PhiT, UG, Gt, fc, vt, valid, nd, out, E0)

    Zr = Z0.copy()
    for k in range(n):
        for i in range(F):
            E = Yr[k, i] - Zr[i] @ CaT[i]  # (3, 4)
            Zr[i] = Zr[i] + E @ (KaT[i] if valid[k, i] else KnT[i])
            np.testing.assert_allclose(out[k, i], Zr[i], rtol=0, atol=1e-12 * np.abs(Zr).max())
            np.testing.assert_allclose(E0[k, i], E[0], rtol=0, atol=1e-12 * np.abs(E).max())
            tau = fc[i] * np.tanh(Zr[i, 0, nd] / vt[i])
            Zr[i] = Zr[i] @ Phi[i].T  # each row x' = Phi x
            Zr[i, 0] += UG[k, i] - tau * Gt[i]
    np.testing.assert_allclose(Z, Zr, rtol=0, atol=1e-12 * np.abs(Zr).max())


def test_the_compiled_stick_slip_run_is_the_documented_recursion():
    """A hub on a spring and sliding in turn (random two-mode matrices, a square-wave drive): the compiled
    run and the law written out here, sample by sample, agree to rounding, through more than ten slips
    and ten sticks per segment, so that a slip or stick condition changed in the kernel changes the run."""
    from hubbeam_ros.gap.kernels import spring_prediction

    rng = np.random.default_rng(5)
    G, S, N, nd = 2, 3, 4000, 2
    ns = 2 * nd
    dt = 1e-3

    def flow(k):  # a lightly damped oscillator on the hub (stuck: on its spring) and one beam mode
        A = np.zeros((ns, ns))
        A[:nd, nd:] = np.eye(nd)
        A[nd:, :nd] = -np.diag([k, 40.0])
        A[nd:, nd:] = -np.diag([0.5, 0.2])
        A[nd:, :nd] += 0.3 * rng.normal(size=(nd, nd))
        from scipy.linalg import expm

        return expm(A * dt)

    PhiS = np.stack([flow(900.0) for _ in range(G)])
    PhiF = np.stack([flow(0.0) for _ in range(G)])
    GuS, GuF = (np.tile(np.r_[0.0, 0.0, dt, 0.0], (G, 1)) for _ in range(2))
    GtS, GtF = (np.tile(np.r_[0.0, 0.0, dt, 0.0], (G, 1)) for _ in range(2))
    t = np.arange(N) * dt
    U = np.stack([np.stack([1.5 * np.sign(np.sin(2 * np.pi * (2.0 + 0.3 * s + 0.2 * g) * t)) for s in range(S)])
                  for g in range(G)])
    kp, tau_s, fc = np.array([900.0, 700.0]), np.array([1.2, 1.0]), np.array([0.8, 0.6])
    X = 1e-3 * rng.normal(size=(G, S, ns))
    stuck0 = np.ones((G, S), dtype=bool)
    anchor0 = X[:, :, 0].copy()
    direction0 = np.ones((G, S))
    Cq = rng.normal(size=(G, 4, nd))
    Y = np.empty((G, S, N, 4))
    spring_prediction(X, PhiS, GuS, GtS, PhiF, GuF, GtF, U, kp, tau_s, fc, stuck0, anchor0, direction0, Cq, Y)

    slips = sticks = 0
    for g in range(G):
        for s in range(S):
            x, stuck, anchor, d = X[g, s].copy(), True, anchor0[g, s], 1.0
            seg_slips = seg_sticks = 0
            for k in range(N):
                if stuck:
                    x = PhiS[g] @ x + U[g, s, k] * GuS[g] + kp[g] * anchor * GtS[g]
                    if kp[g] * abs(x[0] - anchor) >= tau_s[g]:
                        stuck, d = False, float(np.sign(x[0] - anchor))
                        seg_slips += 1
                else:
                    x = PhiF[g] @ x + U[g, s, k] * GuF[g] - d * fc[g] * GtF[g]
                    if d * x[nd] <= 0.0:
                        stuck, anchor = True, x[0]
                        x[nd] = 0.0
                        seg_sticks += 1
                np.testing.assert_allclose(Y[g, s, k], Cq[g] @ x[:nd], rtol=0, atol=1e-12)
            assert seg_slips >= 10 and seg_sticks >= 10, (seg_slips, seg_sticks)
            slips, sticks = slips + seg_slips, sticks + seg_sticks


def test_without_a_writable_cache_the_loops_are_compiled_in_the_process(monkeypatch):
    """Where numba finds nowhere to cache (no locator: a read-only package and home), importing the
    kernels does not fail; they compile in the process and give the same run as the cached ones."""
    import importlib

    import numba.core.caching as caching

    from hubbeam_ros.gap import kernels

    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # its name before numba 0.61
    monkeypatch.setattr(impl, "_locator_classes", [])
    monkeypatch.delenv("NUMBA_CACHE_LOCATOR_CLASSES", raising=False)
    fresh = importlib.reload(kernels)
    try:
        rng = np.random.default_rng(2)
        G, S, N, nd = 1, 2, 50, 2
        args = (rng.normal(size=(G, S, 2 * nd)), 0.1 * rng.normal(size=(G, 2 * nd, 2 * nd)), rng.normal(size=(G, 2 * nd)),
                rng.normal(size=(G, 2 * nd)), rng.normal(size=(G, S, N)), np.ones(G), np.ones(G), rng.normal(size=(G, 4, nd)))
        a, b = np.empty((G, S, N, 4)), np.empty((G, S, N, 4))
        fresh.plain_prediction(*args, a)
        assert type(fresh.plain_prediction._cache).__name__ == "NullCache"  # compiled here, not cached
    finally:
        monkeypatch.undo()
        cached = importlib.reload(kernels)
    cached.plain_prediction(*args, b)
    np.testing.assert_array_equal(a, b)
