"""The plant stand-in: the simulated "real rig".

Richer than the nominal model, so that a sim-to-real gap exists to be found:
more beam modes (``standin.n_modes``, default 5 per beam: the 19.6 and 38.6 Hz
modes the nominal model lacks), a hysteretic presliding friction law (LuGre by
default, or generalised Maxwell-slip) with its break-away ratio and presliding
angle drawn per seed across the datasheet's ranges, exact line-of-sight
geometry, and optional hidden actuator/sensor effects.

Its settings are *hidden*: nothing in the diagnosis reads them; it sees only
the bags the stand-in's graph records.

:func:`make_standin` is the built-in plant factory of the plug-in contract
(``FACTORY(rig: dict, seed: int)``).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .friction import friction_from_spec
from .model import HubBeamModel
from .params import Rig, load_rig
from .plant import HubBeamPlant

__all__ = ["make_standin", "make_no_stiction_standin", "make_imperfect_standin", "make_tilted_standin", "draw_friction",
           "draw_imperfections", "draw_tilt", "standin_from_settings", "IMPERFECTIONS", "IMPERFECTION_SETS", "STRUCTURAL",
           "TILT_RANGE_DEG"]

#: The imperfect rigs of issue 8 the fine stage must hold on, with the ranges a lab's rig may show:
#: an amplifier dead band (V), an input delay (s), the motor's gain off by a factor, beam B's
#: stiffness off beam A's by a factor (up to 10 %).
IMPERFECTIONS = {"deadzone": (0.05, 0.5), "input_delay": (0.001, 0.012), "motor_gain": (0.65, 1.35),
                 "beam_b_stiffness": (0.9, 1.1)}
#: the structural ones (the stand-in's model), the others are plant effects (hubbeam_ros.rig.plant.EFFECT_KEYS)
STRUCTURAL = ("beam_b_stiffness",)
#: alone and two at a time, in this order by seed (seed % 10)
IMPERFECTION_SETS = (("deadzone",), ("input_delay",), ("motor_gain",), ("beam_b_stiffness",),
                     ("deadzone", "input_delay"), ("deadzone", "motor_gain"), ("deadzone", "beam_b_stiffness"),
                     ("input_delay", "motor_gain"), ("input_delay", "beam_b_stiffness"),
                     ("motor_gain", "beam_b_stiffness"))


def draw_friction(rig: Rig, seed: int) -> dict[str, float]:
    """Draw the stand-in's hidden friction across the datasheet's stated ranges.

    Break-away ratio uniform in ``breakaway_ratio_range``; presliding angle
    log-uniform in ``presliding_range`` (it spans a decade).
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5717C7]))
    lo, hi = rig.breakaway_ratio_range
    plo, phi = rig.presliding_range
    return {
        "breakaway_ratio": float(rng.uniform(lo, hi)),
        "presliding": float(np.exp(rng.uniform(np.log(plo), np.log(phi)))),
    }


def standin_from_settings(rig: Rig, settings: Mapping[str, Any]) -> HubBeamPlant:
    """Build a stand-in from explicit hidden settings.

    ``settings`` keys: ``friction`` (a :func:`friction_from_spec` dict),
    ``effects`` (plant effects, :data:`hubbeam_ros.rig.plant.EFFECT_KEYS`),
    ``beam_b_stiffness`` (beam B's EI over beam A's, default 1), and optional
    ``n_modes``, ``geometry``, ``substep`` overriding the rig's ``standin`` section. Rig-level variants (tip mass, damping) are applied
    to ``rig`` by the caller with :func:`hubbeam_ros.rig.params.with_overrides`.
    """
    sec = dict(rig.source.get("standin", {}))
    n_modes = int(settings.get("n_modes", sec.get("n_modes", 5)))
    model = HubBeamModel(rig, n_modes, float(settings.get("beam_b_stiffness", 1.0)))
    spec = {"law": sec.get("friction_law", "lugre"), "v_stribeck": sec.get("v_stribeck", 1e-3)}
    spec.update(settings.get("friction", {}))
    friction = friction_from_spec(spec, rig, model.J_total)
    return HubBeamPlant(
        rig,
        model=model,
        friction=friction,
        geometry=str(settings.get("geometry", sec.get("geometry", "exact"))),
        substep=float(settings.get("substep", sec.get("substep", 2e-4))),
        effects=settings.get("effects", {}),
    )


def make_standin(rig: Mapping[str, Any] | Rig, seed: int) -> HubBeamPlant:
    """The default plant factory: hysteretic stiction drawn from ``seed``."""
    r = rig if isinstance(rig, Rig) else load_rig(rig)
    return standin_from_settings(r, {"friction": draw_friction(r, seed)})


def draw_imperfections(seed: int) -> dict[str, float]:
    """Imperfections for ``seed``: the set ``IMPERFECTION_SETS[seed % 10]``, each magnitude uniform in its range."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x1A9E7F]))
    return {k: float(rng.uniform(*IMPERFECTIONS[k])) for k in IMPERFECTION_SETS[int(seed) % len(IMPERFECTION_SETS)]}


def make_imperfect_standin(rig: Mapping[str, Any] | Rig, seed: int) -> HubBeamPlant:
    """A plug-in plant for rehearsing imperfect rigs: :func:`make_standin`'s friction for ``seed`` plus the
    imperfections :func:`draw_imperfections` draws for it (a dead band, an input delay, a motor gain off,
    beams of unequal stiffness)."""
    r = rig if isinstance(rig, Rig) else load_rig(rig)
    imp = draw_imperfections(seed)
    settings = {"friction": draw_friction(r, seed), "effects": {k: v for k, v in imp.items() if k not in STRUCTURAL}}
    settings.update({k: v for k, v in imp.items() if k in STRUCTURAL})
    return standin_from_settings(r, settings)


#: The PSD tilts a lab's mounting may leave (issue 10's identification experiment), degrees, uniform.
TILT_RANGE_DEG = (8.0, 20.0)


def draw_tilt(seed: int) -> float:
    """A hidden PSD tilt for ``seed``, rad, uniform in :data:`TILT_RANGE_DEG`."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x7117]))
    return float(np.radians(rng.uniform(*TILT_RANGE_DEG)))


def make_tilted_standin(rig: Mapping[str, Any] | Rig, seed: int) -> HubBeamPlant:
    """A plug-in plant whose PSD is inclined by :func:`draw_tilt` (readings scaled by 1/cos), otherwise
    :func:`make_standin`'s: what ``hubbeam identify`` must find from the identification experiment's bag."""
    r = rig if isinstance(rig, Rig) else load_rig(rig)
    return standin_from_settings(r, {"friction": draw_friction(r, seed), "effects": {"psd_tilt": draw_tilt(seed)}})


def make_no_stiction_standin(rig: Mapping[str, Any] | Rig, seed: int) -> HubBeamPlant:
    """A stand-in whose hub never sticks (the datasheet's sliding law), otherwise as rich."""
    r = rig if isinstance(rig, Rig) else load_rig(rig)
    return standin_from_settings(r, {"friction": {"law": "nominal"}})
