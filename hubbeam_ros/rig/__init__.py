"""Layer 1, the rig: ROS-free physics of the hub-beam rig.

Parameters come from ``config/rig.yaml`` (:func:`load_rig`). The public surface:
"""

from .beam import CantileverModes, cantilever_modes
from .friction import LuGre, MaxwellSlip, NominalFriction, SpringStiction, friction_from_spec
from .model import INPUTS, OUTPUTS, HubBeamModel, LinearModel, Mode, zoh
from .params import Rig, RigConfigError, load_rig, load_rig_dict, with_overrides
from .plant import EFFECT_KEYS, HubBeamPlant, simulate
from .sensors import Dac, Encoder, Psd, StrainGauges, quantize, spot_exact, spot_first_order
from .standin import draw_friction, make_no_stiction_standin, make_standin, standin_from_settings

__all__ = [
    "CantileverModes", "cantilever_modes",
    "LuGre", "MaxwellSlip", "NominalFriction", "SpringStiction", "friction_from_spec",
    "INPUTS", "OUTPUTS", "HubBeamModel", "LinearModel", "Mode", "zoh",
    "Rig", "RigConfigError", "load_rig", "load_rig_dict", "with_overrides",
    "EFFECT_KEYS", "HubBeamPlant", "simulate",
    "Dac", "Encoder", "Psd", "StrainGauges", "quantize", "spot_exact", "spot_first_order",
    "draw_friction", "make_no_stiction_standin", "make_standin", "standin_from_settings",
    "mode_table",
]

SENSOR_OF_OUTPUT = {"hub_angle": "encoder", "strain_a": "strain_a", "strain_b": "strain_b", "spot_x": "psd"}


def mode_table(rig: Rig | None = None, n_modes: int = 2) -> dict:
    """The model's modes with the hub free, on its nominal presliding spring, and clamped.

    Returns the ``hubbeam model --json`` document: for each condition a list
    of modes (lowest first) with ``hz`` (damped natural frequency),
    ``turns_hub``, ``controllable`` (from the motor voltage) and
    ``observable`` (by sensor: encoder, strain_a, strain_b, psd).
    """
    r = rig if rig is not None else load_rig()
    m = HubBeamModel(r, n_modes)
    doc: dict = {
        "n_modes_per_beam": n_modes,
        "hub_inertia_total": m.J_total,
        "presliding_stiffness": r.presliding_stiffness,
    }
    for key, cond in (("hub_free", "free"), ("hub_spring", "spring"), ("hub_clamped", "clamped")):
        modes = []
        for mode in m.modes(cond):
            d = mode.as_dict()
            d["observable"] = {SENSOR_OF_OUTPUT[k]: v for k, v in d["observable"].items()}
            modes.append(d)
        doc[key] = modes
    return doc
