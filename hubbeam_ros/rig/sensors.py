"""The sensor chain and the line of sight, ROS-free and seeded.

Each sensor turns a noise-free physical value into the reading its
electronics produce: the encoder counts, the strain gauges' and PSD's noise,
A/D quantisation and range. The same functions serve the drivers (one sample
at a time) and the diagnosis (whole arrays). Noise comes from a
``numpy.random.Generator`` given by the caller, never from global state.

Line of sight (datasheet): the spot on the PSD, exact and first order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import Rig

__all__ = [
    "SENSOR_SEED_TAGS",
    "sensor_rng",
    "Encoder",
    "StrainGauges",
    "Psd",
    "Dac",
    "spot_first_order",
    "spot_exact",
    "quantize",
]


#: Noise stream of each sensor: ``SeedSequence([seed, tag])``. The driver nodes and the
#: ROS-free closed loop draw from the same streams, so a seed means the same noise in both.
SENSOR_SEED_TAGS = {"encoder": 1, "strain": 2, "psd": 3}


def sensor_rng(seed: int, sensor: str) -> np.random.Generator:
    """The noise generator of ``sensor`` ('encoder', 'strain' or 'psd') for a run's ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), SENSOR_SEED_TAGS[sensor]]))


def quantize(value, lsb: float, full_scale: float | None = None):
    """Round to the nearest A/D level (mid-tread); clip to +/- full scale if given."""
    if isinstance(value, float):  # the drivers' 1 kHz path: no numpy on scalars
        q = round(value / lsb) * lsb if math.isfinite(value) else value
        if full_scale is not None:
            top = math.floor(full_scale / lsb - 1e-9) * lsb
            q = min(max(q, -full_scale), top)
        return q
    q = np.round(np.asarray(value, dtype=float) / lsb) * lsb
    if full_scale is not None:
        top = math.floor(full_scale / lsb - 1e-9) * lsb  # largest code below +FS
        q = np.clip(q, -full_scale, top)
    return q if np.ndim(value) else float(q)


@dataclass
class Encoder:
    """Incremental encoder: ``counts = floor(theta / resolution + 1/2)``; reports counts x resolution."""

    resolution: float

    @classmethod
    def from_rig(cls, rig: Rig) -> "Encoder":
        return cls(rig.encoder_resolution)

    def read(self, theta):
        return quantize(theta, self.resolution)


@dataclass
class StrainGauges:
    """Two root gauges: noise (RMS, in LSB), 12-bit A/D over +/- full scale."""

    lsb: float
    full_scale: float
    noise_rms: float
    rng: np.random.Generator | None = None

    @classmethod
    def from_rig(cls, rig: Rig, rng: np.random.Generator | None = None) -> "StrainGauges":
        return cls(rig.strain_lsb, rig.strain_fs, rig.strain_noise_lsb * rig.strain_lsb, rng)

    def read(self, strain):
        if isinstance(strain, tuple) and len(strain) == 2 and all(isinstance(v, float) for v in strain):
            # the drivers' 1 kHz path: the same draws and arithmetic without numpy arrays of two
            a, b = strain
            if self.rng is not None and self.noise_rms > 0:
                na, nb = self.rng.standard_normal(2).tolist()
                a, b = a + self.noise_rms * na, b + self.noise_rms * nb
            return np.array([quantize(a, self.lsb, self.full_scale), quantize(b, self.lsb, self.full_scale)])
        s = np.asarray(strain, dtype=float)
        if self.rng is not None and self.noise_rms > 0:
            s = s + self.noise_rms * self.rng.standard_normal(s.shape)
        return quantize(s, self.lsb, self.full_scale)


@dataclass
class Psd:
    """Position-sensitive detector: a 20 mm circle of range, noise, 12-bit A/D per axis.

    ``read(x, y)`` returns ``(x, y, in_range)``; outside the range, x and y
    are NaN and in_range is False.
    """

    lsb: float
    full_scale: float
    radius: float
    noise_rms: float
    rng: np.random.Generator | None = None

    @classmethod
    def from_rig(cls, rig: Rig, rng: np.random.Generator | None = None) -> "Psd":
        return cls(rig.psd_lsb, rig.psd_fs, rig.psd_radius, rig.psd_noise_lsb * rig.psd_lsb, rng)

    def in_range(self, x, y):
        return np.hypot(x, y) <= self.radius

    def read(self, x, y):
        if isinstance(x, float) and isinstance(y, float):
            ok = math.hypot(x, y) <= self.radius
            if not ok:
                return math.nan, math.nan, False
            if self.rng is not None and self.noise_rms > 0:
                nx, ny = self.rng.standard_normal(2).tolist()
                x, y = x + self.noise_rms * nx, y + self.noise_rms * ny
            return quantize(x, self.lsb, self.full_scale), quantize(y, self.lsb, self.full_scale), True
        xa = np.asarray(x, dtype=float)
        ya = np.asarray(y, dtype=float)
        ok = self.in_range(xa, ya)
        if self.rng is not None and self.noise_rms > 0:
            xa = xa + self.noise_rms * self.rng.standard_normal(xa.shape)
            ya = ya + self.noise_rms * self.rng.standard_normal(ya.shape)
        xq = np.where(ok, quantize(xa, self.lsb, self.full_scale), np.nan)
        yq = np.where(ok, quantize(ya, self.lsb, self.full_scale), np.nan)
        if np.ndim(x) == 0:
            return float(xq), float(yq), bool(ok)
        return xq, yq, ok


@dataclass
class Dac:
    """The amplifier's input: 12-bit DAC over +/- limit, saturating."""

    lsb: float
    limit: float

    @classmethod
    def from_rig(cls, rig: Rig) -> "Dac":
        return cls(rig.dac_lsb, rig.v_max)

    def __call__(self, v):
        if isinstance(v, float):  # the supervisor's 1 kHz path: no numpy on a scalar
            if not math.isfinite(v):
                return 0.0  # a NaN or inf command is never sent; the supervisor faults on it
            return quantize(min(max(v, -self.limit), self.limit), self.lsb, self.limit)
        if np.ndim(v) == 0 and not math.isfinite(float(v)):
            return 0.0
        return quantize(np.clip(v, -self.limit, self.limit), self.lsb, self.limit)


def spot_first_order(rig: Rig, theta, w_d, dw_d):
    """Datasheet first-order spot: ``D theta + w_A(x_d) + (D - r_h - x_d) w_A'(x_d)``."""
    return rig.D * theta + w_d + (rig.D - rig.r_h - rig.x_d) * dw_d


def spot_exact(rig: Rig, theta, w_d, dw_d, psd_tilt: float = 0.0):
    """Exact spot on a flat PSD at distance D from the hub axis.

    The diode sits at radius ``r = r_h + x_d`` along the beam, displaced ``w``
    across it; the beam turned by ``theta``; the beam axis there is inclined
    by ``w'``. The ray leaves along ``theta + w'`` and meets the plane
    ``X = D``. A PSD inclined by ``psd_tilt`` about its vertical axis reads
    the position along its own surface: ``s / cos(tilt)`` to first order in
    the spot height (the spot stays near the centre).
    """
    r = rig.r_h + rig.x_d
    c, s = np.cos(theta), np.sin(theta)
    px = r * c - w_d * s
    py = r * s + w_d * c
    pos = py + (rig.D - px) * np.tan(theta + dw_d)
    return pos / math.cos(psd_tilt)
