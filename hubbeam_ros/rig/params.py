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
from typing import Any, Mapping, Sequence

import yaml

__all__ = ["Rig", "load_rig_dict", "load_rig", "with_overrides", "rig_yaml_path", "RigConfigError", "rig_problems", "dotted_get"]


from ..errors import RigConfigError  # noqa: E402 - re-exported here, its historical home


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


def dotted_get(d: Mapping[str, Any], path: str) -> Any:
    """The value at a dotted path of a rig dict (``beam.point_mass``)."""
    node: Any = d
    for part in path.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise RigConfigError(f"rig configuration lacks '{path}'")
        node = node[part]
    return node


# =============================================================================
# Validation: every key typed and range-checked, every problem reported at once
# =============================================================================
class _Tag(str):
    """A placeholder shown as is in messages: ``(missing)``, ``(section)``."""


_MISSING = object()

# kinds: "float" (int accepted: YAML's 4 is 4.0 for a physical quantity), "int"
# (a float is refused: counts and bit widths are whole), "str" (with choices),
# "pair" ([lo, hi] of floats), "ratios" (a list of at least two floats).
#: key -> (kind, lower, upper, bounds open?, reason); lower/upper None: unbounded.
_SCHEMA: dict[str, tuple] = {
    "beam.length": ("float", 0.0, None, "open", "m; a length, > 0"),
    "beam.height": ("float", 0.0, None, "open", "m; a length, > 0"),
    "beam.thickness": ("float", 0.0, None, "open", "m; a length, > 0"),
    "beam.youngs_modulus": ("float", 0.0, None, "open", "Pa; a stiffness, > 0"),
    "beam.density": ("float", 0.0, None, "open", "kg/m^3; a density, > 0"),
    "beam.clamp_radius": ("float", 0.0, None, "closed", "m; the beam root's distance from the hub axis, >= 0"),
    "beam.damping_ratio": ("ratios", 0.0, 1.0, "open", "modal damping ratios of the first modes, each in (0, 1): "
                                                       "0 is an undamped mode, 1 is no longer a mode"),
    "beam.damping_ratio_higher": ("float", 0.0, 1.0, "open", "a modal damping ratio, in (0, 1)"),
    "beam.point_mass": ("float", 0.0, None, "open", "kg; a mass, > 0"),
    "beam.point_mass_position": ("float", 0.0, None, "open", "m from the clamp; on the beam: 0 < x_d <= beam.length"),
    "beam.gauge_position": ("float", 0.0, None, "closed", "m from the clamp; inside the beam: 0 <= x_g < beam.length"),
    "hub.inertia": ("float", 0.0, None, "open", "kg m^2; an inertia, > 0"),
    "motor.resistance": ("float", 0.0, None, "open", "ohm; > 0"),
    "motor.torque_constant": ("float", 0.0, None, "open", "N m/A; > 0 (the sign convention is: +V turns +theta)"),
    "motor.back_emf_constant": ("float", 0.0, None, "open", "V s/rad; > 0"),
    "motor.voltage_limit": ("float", 0.0, None, "open", "V; the amplifier's +/- limit, > 0"),
    "motor.dac_bits": ("int", 1, 32, "closed", "bits over +/- voltage_limit, 1 to 32"),
    "friction.coulomb": ("float", 0.0, None, "open", "N m; > 0 (the presliding stiffness is breakaway_ratio * coulomb / presliding)"),
    "friction.viscous": ("float", 0.0, None, "closed", "N m s/rad; >= 0 (friction dissipates)"),
    "friction.tanh_velocity": ("float", 0.0, None, "open", "rad/s; the smoothing velocity of the sliding law, > 0"),
    "friction.breakaway_ratio_range": ("pair", 1.0, None, "closed", "[lo, hi] with 1 <= lo < hi: break-away torque "
                                                                   "is at least the Coulomb torque"),
    "friction.presliding_range": ("pair", 0.0, None, "open", "rad; [lo, hi] with 0 < lo < hi"),
    "friction.breakaway_ratio": ("float", 1.0, None, "closed", "break-away torque / Coulomb, >= 1 and inside breakaway_ratio_range"),
    "friction.presliding": ("float", 0.0, None, "open", "rad; > 0 and inside presliding_range"),
    "friction.presliding_damping_ratio": ("float", 0.0, 1.0, "open", "a damping ratio, in (0, 1)"),
    "sensors.rate": ("float", 0.0, None, "open", "Hz; a sample rate, > 0"),
    "sensors.encoder_counts_per_rev": ("int", 1, None, "closed", "counts per revolution, a whole number >= 1"),
    "sensors.strain_full_scale": ("float", 0.0, None, "open", "+/- strain; > 0"),
    "sensors.strain_bits": ("int", 1, 32, "closed", "bits, 1 to 32"),
    "sensors.strain_noise_lsb": ("float", 0.0, None, "closed", "RMS noise in LSB, >= 0"),
    "sensors.psd_distance": ("float", 0.0, None, "open", "m; hub axis to PSD, > 0 and beyond the laser"),
    "sensors.psd_range_radius": ("float", 0.0, None, "open", "m; > 0 and within psd_full_scale"),
    "sensors.psd_full_scale": ("float", 0.0, None, "open", "+/- m per axis; > 0"),
    "sensors.psd_bits": ("int", 1, 32, "closed", "bits, 1 to 32"),
    "sensors.psd_noise_lsb": ("float", 0.0, None, "closed", "RMS noise in LSB, >= 0"),
    "specification.coarse_capture_radius": ("float", 0.0, None, "open", "m; > 0 and within the PSD range"),
    "specification.fine_bound": ("float", 0.0, None, "open", "m; > 0 and below coarse_capture_radius"),
    "specification.hold_window": ("float", 0.0, None, "open", "s; > 0"),
}
#: The optional ``standin`` section (defaults in :mod:`hubbeam_ros.rig.standin`).
_OPTIONAL: dict[str, tuple] = {
    "standin.n_modes": ("int", 1, 40, "closed", "cantilever modes per beam, 1 to 40"),
    "standin.friction_law": ("str", ("lugre", "maxwell", "spring", "nominal"), None, "", "the stand-in's friction law"),
    "standin.v_stribeck": ("float", 0.0, None, "open", "rad/s; > 0"),
    "standin.substep": ("float", 0.0, None, "open", "s; > 0 and at most one sample period"),
    "standin.geometry": ("str", ("exact", "first_order"), None, "", "line-of-sight geometry"),
}


def _show(v: Any) -> str:
    return repr(v) if isinstance(v, str) and not isinstance(v, _Tag) else str(v)


def _number(v: Any, integer: bool) -> tuple[float | int | None, str]:
    """``(value, '')`` or ``(None, what is wrong with the type)``."""
    if isinstance(v, bool):
        return None, f"got a boolean ({v}); write a number"
    if integer:
        if isinstance(v, int):
            return v, ""
        return None, f"got {type(v).__name__} {_show(v)}; write a whole number (no decimal point)"
    if isinstance(v, (int, float)):
        if not math.isfinite(v):
            return None, f"got {v}; write a finite number"
        return float(v), ""
    if isinstance(v, str):
        try:
            float(v)
        except ValueError:
            return None, f"got the text {v!r}; write a number"
        return None, (f"got the text {v!r}: YAML 1.1 reads a number like 3.41e10 without a '.' and a signed "
                      "exponent as text; write it as 3.41e+10")
    return None, f"got {type(v).__name__} {_show(v)}; write a number"


def _in_bounds(x: float, lo: Any, hi: Any, how: str) -> bool:
    if lo is not None and (x <= lo if how == "open" else x < lo):
        return False
    if hi is not None and (x >= hi if how == "open" else x > hi):
        return False
    return True


def _check_key(d: Mapping[str, Any], key: str, spec: tuple, optional: bool,
               problems: list[tuple[str, Any, str]], good: dict[str, Any]) -> None:
    kind, lo, hi, how, reason = spec
    node: Any = d
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            node = _MISSING
            break
        node = node[part]
    if node is _MISSING:
        if not optional:
            problems.append((key, _Tag("(missing)"), f"required: {reason}"))
        return
    v = node
    if kind == "str":
        if not isinstance(v, str) or v not in lo:
            problems.append((key, v, f"one of {', '.join(lo)} ({reason})"))
        else:
            good[key] = v
        return
    if kind in ("float", "int"):
        x, err = _number(v, kind == "int")
        if x is None:
            problems.append((key, v, f"{'a whole number' if kind == 'int' else 'a number'} ({reason}): {err}"))
        elif not _in_bounds(x, lo, hi, how):
            problems.append((key, v, reason))
        else:
            good[key] = x
        return
    # lists
    if not isinstance(v, (list, tuple)):
        problems.append((key, v, f"a list ({reason})"))
        return
    xs = []
    for i, item in enumerate(v):
        x, err = _number(item, False)
        if x is None:
            problems.append((f"{key}[{i}]", item, f"a number ({reason}): {err}"))
            return
        xs.append(x)
    if kind == "pair":
        if len(xs) != 2 or not xs[0] < xs[1] or not all(_in_bounds(x, lo, hi, how) for x in xs):
            problems.append((key, list(v), reason))
            return
    elif kind == "ratios":
        if len(xs) < 2 or not all(_in_bounds(x, lo, hi, how) for x in xs):
            problems.append((key, list(v), f"at least two {reason}"))
            return
    good[key] = tuple(xs)


def _unknown_keys(d: Mapping[str, Any], problems: list[tuple[str, Any, str]]) -> None:
    """Keys that look like a typo of a known key (``point_mas``) are errors; other
    extra keys are left alone (sections other code adds, comments as keys)."""
    import difflib

    known = {**_SCHEMA, **_OPTIONAL}
    sections: dict[str, set[str]] = {}
    for key in known:
        sec, name = key.split(".", 1)
        sections.setdefault(sec, set()).add(name)
    for sec in d:
        if sec not in sections:
            near = difflib.get_close_matches(str(sec), sections, n=1, cutoff=0.8)
            if near and near[0] not in d:
                problems.append((str(sec), _Tag("(section)"), f"not a rig section; did you mean '{near[0]}'?"))
            continue
        node = d[sec]
        if not isinstance(node, Mapping):
            continue  # reported by rig_problems
        for name in node:
            if name in sections[sec]:
                continue
            near = difflib.get_close_matches(str(name), sections[sec], n=1, cutoff=0.8)
            if near and near[0] not in node:
                problems.append((f"{sec}.{name}", node[name], f"not a rig key; did you mean '{sec}.{near[0]}'?"))


def rig_problems(d: Any) -> list[tuple[str, Any, str]]:
    """Every problem of a rig configuration dict: ``[(key, value, what is allowed)]``; empty if it is valid."""
    problems: list[tuple[str, Any, str]] = []
    if not isinstance(d, Mapping):
        return [("(top level)", type(d).__name__, "a mapping of sections (beam, hub, motor, ...)")]
    good: dict[str, Any] = {}
    broken: set[str] = set()  # sections missing or not a mapping: one line each, not one per key
    for key in _SCHEMA:
        sec = key.split(".", 1)[0]
        if sec in broken:
            continue
        if sec not in d:
            broken.add(sec)
            problems.append((sec, _Tag("(missing section)"), f"required: a section with the keys "
                             f"{', '.join(k.split('.', 1)[1] for k in _SCHEMA if k.startswith(sec + '.'))}"))
        elif not isinstance(d[sec], Mapping):
            broken.add(sec)
            problems.append((sec, d[sec], "a section (a mapping of keys to values)"))
    if "standin" in d and not isinstance(d["standin"], Mapping):
        broken.add("standin")
        problems.append(("standin", d["standin"], "a section (a mapping of keys to values)"))
    for key, spec in _SCHEMA.items():
        if key.split(".", 1)[0] not in broken:
            _check_key(d, key, spec, False, problems, good)
    for key, spec in _OPTIONAL.items():
        if key.split(".", 1)[0] not in broken:
            _check_key(d, key, spec, True, problems, good)
    _unknown_keys(d, problems)

    def have(*keys: str) -> bool:
        return all(k in good for k in keys)

    # relations between keys (each checked only when its keys are valid on their own)
    if have("beam.point_mass_position", "beam.length") and good["beam.point_mass_position"] > good["beam.length"]:
        problems.append(("beam.point_mass_position", good["beam.point_mass_position"],
                         f"on the beam: 0 < x_d <= beam.length ({good['beam.length']})"))
    if have("beam.gauge_position", "beam.length") and not good["beam.gauge_position"] < good["beam.length"]:
        problems.append(("beam.gauge_position", good["beam.gauge_position"],
                         f"inside the beam: 0 <= x_g < beam.length ({good['beam.length']}); the strain vanishes at the tip"))
    if have("beam.thickness", "beam.height") and not good["beam.thickness"] < good["beam.height"]:
        problems.append(("beam.thickness", good["beam.thickness"],
                         f"less than beam.height ({good['beam.height']}): the thickness is the bending direction; "
                         "a beam thicker than high would bend out of the plane the model describes"))
    for nom, rng in (("friction.breakaway_ratio", "friction.breakaway_ratio_range"),
                     ("friction.presliding", "friction.presliding_range")):
        if have(nom, rng) and not (good[rng][0] <= good[nom] <= good[rng][1]):
            problems.append((nom, good[nom], f"inside {rng} [{good[rng][0]:g}, {good[rng][1]:g}]: the nominal "
                                            "assumption is a value of the datasheet's range"))
    if have("sensors.psd_range_radius", "sensors.psd_full_scale") and good["sensors.psd_range_radius"] > good["sensors.psd_full_scale"]:
        problems.append(("sensors.psd_range_radius", good["sensors.psd_range_radius"],
                         f"at most sensors.psd_full_scale ({good['sensors.psd_full_scale']:g}): the range circle lies "
                         "inside the A/D's full scale"))
    if have("specification.coarse_capture_radius", "sensors.psd_range_radius") and \
            good["specification.coarse_capture_radius"] > good["sensors.psd_range_radius"]:
        problems.append(("specification.coarse_capture_radius", good["specification.coarse_capture_radius"],
                         f"at most sensors.psd_range_radius ({good['sensors.psd_range_radius']:g}): capture is seen "
                         "by the PSD"))
    if have("specification.fine_bound", "specification.coarse_capture_radius") and \
            not good["specification.fine_bound"] < good["specification.coarse_capture_radius"]:
        problems.append(("specification.fine_bound", good["specification.fine_bound"],
                         f"below specification.coarse_capture_radius ({good['specification.coarse_capture_radius']:g})"))
    if have("sensors.psd_distance", "beam.clamp_radius", "beam.point_mass_position") and \
            not good["sensors.psd_distance"] > good["beam.clamp_radius"] + good["beam.point_mass_position"]:
        problems.append(("sensors.psd_distance", good["sensors.psd_distance"],
                         "beyond the laser: more than beam.clamp_radius + beam.point_mass_position "
                         f"({good['beam.clamp_radius'] + good['beam.point_mass_position']:g} m)"))
    if have("standin.substep", "sensors.rate") and good["standin.substep"] > 1.0 / good["sensors.rate"] * (1 + 1e-9):
        problems.append(("standin.substep", good["standin.substep"],
                         f"at most one sample period (1 / sensors.rate = {1.0 / good['sensors.rate']:g} s)"))
    return problems


def _raise_problems(problems: Sequence[tuple[str, Any, str]], origin: str) -> None:
    where = f"rig configuration {origin}" if origin else "rig configuration"
    n = len(problems)
    lines = [f"{where}: {n} bad value{'s' if n > 1 else ''}, nothing applied; fix {'them' if n > 1 else 'it'} and run again:"]
    lines += [f"  {key} = {_show(v)}: allowed: {what}" for key, v, what in problems]
    raise RigConfigError("\n".join(lines), tuple(problems))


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
    def from_dict(cls, d: Mapping[str, Any], *, origin: str = "") -> "Rig":
        """Validate ``d`` (every key, :func:`rig_problems`) and build the view; on any
        problem raise :class:`RigConfigError` listing all of them (``origin`` names the file)."""
        problems = rig_problems(d)
        if problems:
            _raise_problems(problems, origin)
        f = lambda path: float(dotted_get(d, path))  # noqa: E731 - validated above
        i = lambda path: int(dotted_get(d, path))  # noqa: E731
        bar = tuple(float(v) for v in dotted_get(d, "friction.breakaway_ratio_range"))
        prr = tuple(float(v) for v in dotted_get(d, "friction.presliding_range"))
        return cls(
            L=f("beam.length"),
            b=f("beam.height"),
            h=f("beam.thickness"),
            E=f("beam.youngs_modulus"),
            rho=f("beam.density"),
            r_h=f("beam.clamp_radius"),
            zeta=tuple(float(z) for z in dotted_get(d, "beam.damping_ratio")),
            zeta_higher=f("beam.damping_ratio_higher"),
            m_d=f("beam.point_mass"),
            x_d=f("beam.point_mass_position"),
            x_g=f("beam.gauge_position"),
            J_h=f("hub.inertia"),
            R=f("motor.resistance"),
            K_t=f("motor.torque_constant"),
            K_b=f("motor.back_emf_constant"),
            v_max=f("motor.voltage_limit"),
            dac_bits=i("motor.dac_bits"),
            coulomb=f("friction.coulomb"),
            viscous=f("friction.viscous"),
            tanh_velocity=f("friction.tanh_velocity"),
            breakaway_ratio=f("friction.breakaway_ratio"),
            presliding=f("friction.presliding"),
            presliding_damping_ratio=f("friction.presliding_damping_ratio"),
            breakaway_ratio_range=(bar[0], bar[1]),
            presliding_range=(prr[0], prr[1]),
            rate=f("sensors.rate"),
            encoder_counts=i("sensors.encoder_counts_per_rev"),
            strain_fs=f("sensors.strain_full_scale"),
            strain_bits=i("sensors.strain_bits"),
            strain_noise_lsb=f("sensors.strain_noise_lsb"),
            D=f("sensors.psd_distance"),
            psd_radius=f("sensors.psd_range_radius"),
            psd_fs=f("sensors.psd_full_scale"),
            psd_bits=i("sensors.psd_bits"),
            psd_noise_lsb=f("sensors.psd_noise_lsb"),
            capture_radius=f("specification.coarse_capture_radius"),
            fine_bound=f("specification.fine_bound"),
            hold_window=f("specification.hold_window"),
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
    p = Path(path_or_dict) if path_or_dict is not None else rig_yaml_path()
    return Rig.from_dict(load_rig_dict(p), origin=str(p))
