"""The floor: the gap a perfect rig would still show against the two-mode nominal model.

Estimated from the datasheet, not from the data: a converged many-mode
model of the same datasheet (``FLOOR_MODES`` cantilever modes per beam, exact
line-of-sight geometry, the nominal sliding friction) is run on the
recording's own command from the recording's initial state, its outputs go
through the datasheet sensor chain (encoder counts, gauge and PSD noise,
12-bit A/D, PSD range; seeded), and the resulting synthetic recording is
scored against the two-mode nominal model exactly as the real one is
(Kalman anchors, multi-step-ahead predictions). What remains is noise,
quantisation, anchor estimation and two-mode truncation.
"""

from __future__ import annotations

import numpy as np

from ..rig.friction import NominalFriction
from ..rig.plant import HubBeamPlant, simulate
from ..rig.params import Rig
from ..rig.sensors import quantize
from .estimator import kalman_estimates
from .metric import gap_by_channel, gap_value, normalized_residuals
from .model import hub_beam_model, nominal_spec
from .predict import Segments, predict
from .recording import Recording, recording_from_outputs

__all__ = ["twin_recording", "twin_recordings", "truncation_floor", "FLOOR_MODES"]

#: Cantilever modes per beam of the floor's reference model (converged: the
#: 6th mode is at 92 Hz; more modes change the floor by well under 1 %).
FLOOR_MODES = 8
#: Independent sensor-noise readings of the twin averaged into the floor.
FLOOR_REALIZATIONS = 3


def twin_recording(rec: Recording, rig: Rig, x0: np.ndarray, seed: int = 0, n_modes: int = FLOOR_MODES) -> Recording:
    """The datasheet's many-mode rig driven by ``rec``'s command from ``x0``
    (nominal 2-mode coordinates), read through the sensor chain."""
    return twin_recordings(rec, rig, x0, [0.0], [seed], n_modes)[0]


def twin_recordings(rec: Recording, rig: Rig, x0: np.ndarray, shifts, seeds, n_modes: int = FLOOR_MODES) -> list[Recording]:
    """:func:`twin_recording` from ``x0`` with the hub shifted by each of ``shifts`` (rad), read with
    each of ``seeds``: one simulation for all. The twin's hub is free (its friction depends on the rate
    alone, no stiffness acts on the hub angle), so a shifted start shifts the whole run's hub angle and
    nothing else; the outputs (the exact line of sight too) are computed from the shifted states."""
    plant = HubBeamPlant(rig, model=hub_beam_model(rig, n_modes), geometry="exact")
    if np.any(plant._lin_slide.A[:, 0] != 0.0) or not isinstance(plant.friction, NominalFriction):
        raise ValueError("the floor's twin must have a free hub for shifted starts to share a run")
    plant.reset(float(x0[0]))
    nd2 = len(x0) // 2
    n2 = (nd2 - 1) // 2
    nd = plant.nd
    x = np.zeros(2 * nd)
    # hub, then the first two modes of each beam; higher modes start at rest
    for off_src, off_dst in ((0, 0), (nd2, nd)):
        x[off_dst] = x0[off_src]
        x[off_dst + 1 : off_dst + 1 + n2] = x0[off_src + 1 : off_src + 1 + n2]
        x[off_dst + 1 + n_modes : off_dst + 1 + n_modes + n2] = x0[off_src + 1 + n2 : off_src + 1 + 2 * n2]
    plant.x = x
    X = simulate(plant, rec.voltage, rec.dt, record_states=True)["states"]
    twins = []
    for shift, seed in zip(shifts, seeds):
        Xs = X.copy()
        Xs[:, 0] += shift
        out = plant.outputs_of_states(Xs)
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xF100]))
        twin = recording_from_outputs(rig, out, rec.voltage, rng, source=f"floor-twin({rec.source})")
        # the PSD read where, and only where, the real one was in range (the twin's
        # spot may have drifted elsewhere; the model's error depends on the motion,
        # not on where the spot is)
        noise = rig.psd_noise_lsb * rig.psd_lsb * rng.standard_normal(rec.n)
        twin.psd_x = np.where(rec.psd_valid, quantize(out["spot_x"] + noise, rig.psd_lsb), np.nan)
        twin.psd_valid = rec.psd_valid.copy()
        twins.append(twin)
    return twins


def truncation_floor(rec: Recording, rig: Rig, x0: np.ndarray, seg: Segments, seed: int = 0, realizations: int = FLOOR_REALIZATIONS, **kf) -> dict:
    """Floor on ``rec``'s command, in units of each channel's sensor sigma.

    The twin is read ``realizations`` times (one run, :func:`twin_recordings`), each with independent
    sensor noise and the hub shifted by a fraction of an encoder count (the floor is mostly
    the anchors' estimation error, which varies with both);
    returns the pooled value, the per-channel floor (the metric's scale) and
    the residuals, shape (realizations, S, N, 4)."""
    spec = nominal_spec(rig)
    res = []
    twin = None
    # each reading with its own noise and its own place of the hub on the encoder's count
    # grid (the floor depends on where the count transitions fall, which no one knows)
    shifts = [(k - (realizations - 1) / 2) / realizations * rig.encoder_resolution for k in range(realizations)]
    twins = twin_recordings(rec, rig, x0, shifts, [seed * 1000 + k for k in range(realizations)])
    for tw, est in zip(twins, kalman_estimates(twins, rig, **kf)):  # the filters side by side
        twin = twin or tw
        res.append(normalized_residuals(tw, predict([spec], tw, est, seg), seg, rig)[0])
    R = np.stack(res)
    S, N = R.shape[1], R.shape[2]
    return {
        "gap": float(gap_value(R.reshape(-1, N, 4)[None])[0]),
        "by_channel": gap_by_channel(R.reshape(-1, N, 4)).tolist(),
        "residuals": R,
        "twin": twin,
    }
