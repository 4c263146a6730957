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
