"""``--save-model``: the nominal model plus the winning effect, as YAML.

The file holds what ``hubbeam sim`` and offline tools need to rebuild the
model, and nothing of the stand-in::

    format: hubbeam-model/1
    effect: hub_stiction            # the verdict
    params: {breakaway_ratio: 1.14, presliding: 7.5e-06}
    param_sigma: {...}
    param_interval_95: {breakaway_ratio: [1.02, 1.26], presliding: [...]}   # Student's quantile over few bags
    rig_overrides: {beam.point_mass: 0.031}     # dotted paths of config/rig.yaml
    friction: {law: spring, k_p: ..., breakaway: ..., coulomb: ..., viscous: ..., damping: ..., damping_ratio: ...}
    effects: {motor_gain: 1.0, deadzone: 0.0, input_delay: 0.0, strain_gain: 1.0, psd_tilt: 0.0}
    n_modes: 2
    line_of_sight: first_order
    gap: {before: ..., after: ..., floor: ...}

``friction`` is a :func:`hubbeam_ros.rig.friction.friction_from_spec` dict
(``law: spring`` or ``nominal``); ``rig_overrides`` go through
:func:`hubbeam_ros.rig.params.with_overrides`; ``effects`` has the keys of
:data:`hubbeam_ros.rig.plant.EFFECT_KEYS`, so a plant can be built with
``HubBeamPlant(rig, friction=friction_from_spec(...), effects=doc['effects'])``. :func:`load_model` rebuilds the
:class:`~hubbeam_ros.gap.model.ModelSpec`.
"""

from __future__ import annotations

import math
from pathlib import Path

import yaml

from ..rig.friction import NominalFriction, SpringStiction
from ..rig.params import Rig, load_rig
from .model import ModelSpec, nominal_spec

__all__ = ["save_model", "load_model", "model_document", "model_plant", "nominal_plant", "nominal_converged_plant",
           "STRUCTURES", "FORMAT"]

FORMAT = "hubbeam-model/1"


def model_document(spec: ModelSpec, verdict: dict | None = None) -> dict:
    doc = {"format": FORMAT}
    if verdict:
        doc["effect"] = verdict.get("effect")
        doc["params"] = {k: float(v) for k, v in (verdict.get("params") or {}).items()}
        doc["param_sigma"] = {k: (None if v is None else float(v)) for k, v in (verdict.get("param_sigma") or {}).items()}
        if verdict.get("param_interval_95") is not None:
            doc["param_interval_95"] = {k: (None if v is None else [float(x) for x in v])
                                        for k, v in verdict["param_interval_95"].items()}
        doc["gap"] = {"before": verdict.get("gap_before"), "after": verdict.get("gap_after"), "floor": verdict.get("floor")}
    doc.update(spec.describe())
    return doc


def save_model(diagnosis, path: str | Path) -> Path:
    """Write the diagnosis' model (nominal if the verdict is none/unexplained)."""
    v = diagnosis.doc["verdict"]
    spec = diagnosis.winner_spec or nominal_spec(diagnosis.rig)
    doc = model_document(spec, v)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def load_model(path: str | Path, rig: Rig | None = None) -> ModelSpec:
    """Rebuild the :class:`ModelSpec` of a ``--save-model`` file."""
    doc = yaml.safe_load(Path(path).read_text())
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"{path} is not a {FORMAT} file")
    base = rig if rig is not None else load_rig()
    over = tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in (doc.get("rig_overrides") or {}).items())
    fr = doc.get("friction") or {"law": "nominal"}
    if fr.get("law") == "spring":
        friction = SpringStiction(fr["k_p"], fr["breakaway"], fr["coulomb"], fr["viscous"], fr.get("damping", 0.0))
    else:
        friction = NominalFriction(fr.get("coulomb", base.coulomb), fr.get("viscous", base.viscous), fr.get("tanh_velocity", base.tanh_velocity))
    e = doc.get("effects") or {}
    return ModelSpec(
        base=base,
        rig_overrides=over,
        friction=friction,
        gain=float(e.get("motor_gain", 1.0)),
        deadzone=float(e.get("deadzone", 0.0)),
        delay=float(e.get("input_delay", 0.0)),
        strain_gain=float(e.get("strain_gain", 1.0)),
        psd_scale=1.0 / math.cos(float(e.get("psd_tilt", 0.0))),
        n_modes=int(doc.get("n_modes", 2)),
        label=str(doc.get("effect", "model")),
    )


#: The beam structures a model file can be simulated on: ``fitted``, the one the diagnosis fitted the
#: effect on (the file's ``n_modes``, first-order line of sight); ``converged``, the datasheet's rig
#: converged (the floor's :data:`~hubbeam_ros.gap.floor.FLOOR_MODES` modes per beam, exact line of sight),
#: which the diagnosis takes for the rig up to its floor.
STRUCTURES = ("fitted", "converged")


def model_plant(path: str | Path, rig: Rig | None = None, structure: str = "fitted"):
    """A plant (:class:`~hubbeam_ros.rig.plant.HubBeamPlant`) that simulates a ``--save-model`` file:
    its rig overrides, friction law and effects on the beam ``structure`` (:data:`STRUCTURES`; the model
    the diagnosis found, not the stand-in). ``hubbeam resim`` and plant_sim's ``model_file`` use it."""
    doc = yaml.safe_load(Path(path).read_text())
    spec = load_model(path, rig)
    effects = {k: float(v) for k, v in (doc.get("effects") or {}).items()}
    return _plant(spec.rig, spec.n_modes, spec.friction_law, effects, structure)


def _plant(rig: Rig, n_modes: int, friction, effects: dict, structure: str):
    from ..rig.plant import HubBeamPlant
    from .floor import FLOOR_MODES
    from .model import hub_beam_model

    if structure == "fitted":
        return HubBeamPlant(rig, n_modes=n_modes, friction=friction, geometry="first_order", effects=effects)
    if structure == "converged":
        return HubBeamPlant(rig, model=hub_beam_model(rig, FLOOR_MODES), friction=friction, geometry="exact",
                            effects=effects)
    raise ValueError(f"model structure {structure!r} is none of {', '.join(STRUCTURES)}")


def nominal_plant(rig, seed: int = 0):
    """Plant factory (``FACTORY(rig: dict, seed)``) of the nominal model: 2 modes per beam, the
    datasheet's sliding friction law, first-order line of sight (what the controllers are designed on)."""
    r = rig if isinstance(rig, Rig) else load_rig(rig)
    return _plant(r, 2, None, {}, "fitted")


def nominal_converged_plant(rig, seed: int = 0):
    """Plant factory of the datasheet's rig converged: the nominal friction law on the ``converged``
    structure (:data:`STRUCTURES`)."""
    r = rig if isinstance(rig, Rig) else load_rig(rig)
    return _plant(r, 2, None, {}, "converged")
