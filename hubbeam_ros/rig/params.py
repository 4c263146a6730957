"""Rig parameters: loaded from ``config/rig.yaml``, the one home of every rig number.

The rig is passed around in two forms:

* a plain nested ``dict`` (what ``config/rig.yaml`` holds, and what the plant
  plug-in contract's ``FACTORY(rig: dict, seed: int)`` receives), and
* :class:`Rig`, a frozen view with derived quantities (bending stiffness,
  mass per length, friction break-away torque, ...), built from such a dict.

Variants of the rig (a stand-in with other friction, a diagnosis candidate
with another tip mass) are made with :func:`with_overrides`, never by editing
numbers in code.
"""

from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml

__all__ = ["Rig", "load_rig_dict", "load_rig", "with_overrides", "rig_yaml_path", "RigConfigError"]


class RigConfigError(ValueError):
    """The rig configuration is missing, malformed or has a value out of range."""


def rig_yaml_path() -> Path:
    """Locate ``config/rig.yaml``: ``$HUBBEAM_RIG`` (a file), else in the package's
    ``config/`` directory (:func:`hubbeam_ros.parameters.config_dir`: the source tree,
    or an installed ``share/hubbeam_ros/config``)."""
    env = os.environ.get("HUBBEAM_RIG")
    if env:
        p = Path(env)
        if not p.is_file():
            raise RigConfigError(f"HUBBEAM_RIG={env} is not a file")
        return p
    from ..parameters import ParameterError, config_dir

    try:
        return config_dir() / "rig.yaml"
    except ParameterError as e:
        raise RigConfigError(f"config/rig.yaml not found ({e}); set HUBBEAM_RIG to the file's path") from None


def load_rig_dict(path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Read the rig configuration as a nested dict (a fresh copy each call)."""
    p = Path(path) if path is not None else rig_yaml_path()
    try:
        with open(p, encoding="utf-8") as f:
            d = yaml.safe_load(f)
    except OSError as e:
        raise RigConfigError(f"cannot read rig configuration {p}: {e}") from e
    except yaml.YAMLError as e:
        raise RigConfigError(f"rig configuration {p} is not valid YAML: {e}") from e
    if not isinstance(d, dict):
        raise RigConfigError(f"rig configuration {p} must be a mapping at top level")
    return d


def with_overrides(rig: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Return a deep copy of ``rig`` with dotted-path overrides applied.

    >>> r = with_overrides(load_rig_dict(), {"friction.coulomb": 0.06})
    """
    out = copy.deepcopy(dict(rig))
    for key, value in overrides.items():
        parts = key.split(".")
        node: Any = out
        for part in parts[:-1]:
            if part not in node or not isinstance(node[part], dict):
                raise RigConfigError(f"override '{key}': no section '{part}' in the rig")
            node = node[part]
        if parts[-1] not in node:
            raise RigConfigError(f"override '{key}': no key '{parts[-1]}' in section '{'.'.join(parts[:-1])}'")
        node[parts[-1]] = value
    return out


def _get(d: Mapping[str, Any], path: str) -> Any:
    node: Any = d
    for part in path.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise RigConfigError(f"rig configuration lacks '{path}'")
        node = node[part]
    return node


def _pos(d: Mapping[str, Any], path: str) -> float:
    v = float(_get(d, path))
    if not (v > 0 and math.isfinite(v)):
        raise RigConfigError(f"rig value '{path}' must be positive and finite, got {v}")
    return v


@dataclass(frozen=True)
class Rig:
    """A frozen, validated view of the rig configuration with derived values.

    All attributes are SI. Build with :func:`load_rig` or ``Rig.from_dict``.
    """

    # beam
    L: float
    b: float
    h: float
    E: float
    rho: float
    r_h: float
    zeta: tuple[float, ...]
    zeta_higher: float
    m_d: float
    x_d: float
    x_g: float
    # hub and motor
    J_h: float
    R: float
    K_t: float
    K_b: float
    v_max: float
    dac_bits: int
    # friction
    coulomb: float
    viscous: float
    tanh_velocity: float
    breakaway_ratio: float
    presliding: float
    presliding_damping_ratio: float
    breakaway_ratio_range: tuple[float, float]
    presliding_range: tuple[float, float]
    # sensors
    rate: float
    encoder_counts: int
    strain_fs: float
    strain_bits: int
    strain_noise_lsb: float
    D: float
    psd_radius: float
    psd_fs: float
    psd_bits: int
    psd_noise_lsb: float
    # specification
    capture_radius: float
    fine_bound: float
    hold_window: float
    # the source dict, for plug-ins and variants
    source: Mapping[str, Any]

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "Rig":
        zeta = tuple(float(z) for z in _get(d, "beam.damping_ratio"))
        if len(zeta) < 2 or any(not (0 <= z < 1) for z in zeta):
            raise RigConfigError("beam.damping_ratio must list at least two ratios in [0, 1)")
        x_d = _pos(d, "beam.point_mass_position")
        L = _pos(d, "beam.length")
        if not x_d < L:
            raise RigConfigError(f"beam.point_mass_position {x_d} must lie inside the beam (< {L})")
        bar = tuple(float(v) for v in _get(d, "friction.breakaway_ratio_range"))
        prr = tuple(float(v) for v in _get(d, "friction.presliding_range"))
        return cls(
            L=L,
            b=_pos(d, "beam.height"),
            h=_pos(d, "beam.thickness"),
            E=_pos(d, "beam.youngs_modulus"),
            rho=_pos(d, "beam.density"),
            r_h=float(_get(d, "beam.clamp_radius")),
            zeta=zeta,
            zeta_higher=float(_get(d, "beam.damping_ratio_higher")),
            m_d=float(_get(d, "beam.point_mass")),
            x_d=x_d,
            x_g=_pos(d, "beam.gauge_position"),
            J_h=_pos(d, "hub.inertia"),
            R=_pos(d, "motor.resistance"),
            K_t=_pos(d, "motor.torque_constant"),
            K_b=_pos(d, "motor.back_emf_constant"),
            v_max=_pos(d, "motor.voltage_limit"),
            dac_bits=int(_get(d, "motor.dac_bits")),
            coulomb=float(_get(d, "friction.coulomb")),
            viscous=float(_get(d, "friction.viscous")),
            tanh_velocity=_pos(d, "friction.tanh_velocity"),
            breakaway_ratio=_pos(d, "friction.breakaway_ratio"),
            presliding=_pos(d, "friction.presliding"),
            presliding_damping_ratio=float(_get(d, "friction.presliding_damping_ratio")),
            breakaway_ratio_range=(bar[0], bar[1]),
            presliding_range=(prr[0], prr[1]),
            rate=_pos(d, "sensors.rate"),
            encoder_counts=int(_get(d, "sensors.encoder_counts_per_rev")),
            strain_fs=_pos(d, "sensors.strain_full_scale"),
            strain_bits=int(_get(d, "sensors.strain_bits")),
            strain_noise_lsb=float(_get(d, "sensors.strain_noise_lsb")),
            D=_pos(d, "sensors.psd_distance"),
            psd_radius=_pos(d, "sensors.psd_range_radius"),
            psd_fs=_pos(d, "sensors.psd_full_scale"),
            psd_bits=int(_get(d, "sensors.psd_bits")),
            psd_noise_lsb=float(_get(d, "sensors.psd_noise_lsb")),
            capture_radius=_pos(d, "specification.coarse_capture_radius"),
            fine_bound=_pos(d, "specification.fine_bound"),
            hold_window=_pos(d, "specification.hold_window"),
            source=copy.deepcopy(dict(d)),
        )

    # -- derived -------------------------------------------------------------
    @property
    def EI(self) -> float:
        """Bending stiffness E b h^3 / 12, N m^2."""
        return self.E * self.b * self.h**3 / 12.0

    @property
    def mu(self) -> float:
        """Mass per length rho b h, kg/m."""
        return self.rho * self.b * self.h

    @property
    def dt(self) -> float:
        """Sample period, s."""
        return 1.0 / self.rate

    @property
    def motor_gain(self) -> float:
        """Torque per volt at standstill K_t / R, N m/V."""
        return self.K_t / self.R

    @property
    def back_emf_damping(self) -> float:
        """K_t K_b / R, N m s/rad."""
        return self.K_t * self.K_b / self.R

    @property
    def breakaway_torque(self) -> float:
        """Nominal break-away torque, N m."""
        return self.breakaway_ratio * self.coulomb

    @property
    def presliding_stiffness(self) -> float:
        """Nominal presliding spring k_p = break-away torque / presliding angle, N m/rad."""
        return self.breakaway_torque / self.presliding

    @property
    def encoder_resolution(self) -> float:
        """Radians per encoder count."""
        return 2.0 * math.pi / self.encoder_counts

    @property
    def strain_lsb(self) -> float:
        return 2.0 * self.strain_fs / 2**self.strain_bits

    @property
    def psd_lsb(self) -> float:
        return 2.0 * self.psd_fs / 2**self.psd_bits

    @property
    def dac_lsb(self) -> float:
        return 2.0 * self.v_max / 2**self.dac_bits

    def damping_ratio(self, i: int) -> float:
        """Damping ratio of cantilever mode ``i`` (0-based)."""
        return self.zeta[i] if i < len(self.zeta) else self.zeta_higher

    def to_dict(self) -> dict[str, Any]:
        return copy.deepcopy(dict(self.source))


def load_rig(path_or_dict: str | os.PathLike[str] | Mapping[str, Any] | None = None) -> Rig:
    """Load and validate the rig: from ``config/rig.yaml`` by default, a path, or a dict."""
    if isinstance(path_or_dict, Mapping):
        return Rig.from_dict(path_or_dict)
    return Rig.from_dict(load_rig_dict(path_or_dict))
