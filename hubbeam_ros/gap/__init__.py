"""Layer 5, the gap: the sim-to-real diagnosis (``hubbeam diagnose``) and its benchmark.

Built on the rig layer (the nominal model, friction laws, sensors), reading
bags through :mod:`hubbeam_ros.runtime.bag`; it never reads the plant
stand-in's hidden settings nor ``/hubbeam/plant/truth``.

The gap metric is defined in :mod:`hubbeam_ros.gap.metric`: the RMS of the
re-anchored multi-step-ahead prediction error in units of the datasheet
floor, pooled over channels (about 1 for a model as good as the datasheet
allows).
"""

from .candidates import EFFECTS, VOCABULARY, Candidate, Param, candidates
from .diagnosis import Diagnosis, diagnose
from .errors import DiagnosisError, NoExcitationError, RecordingError, TooShortError
from .model import ModelSpec, nominal_spec
from .recording import Recording, recording_from_bag, recording_from_outputs, write_bag
from .report import write_report
from .model_file import load_model, save_model

__all__ = [
    "EFFECTS", "VOCABULARY", "Candidate", "Param", "candidates",
    "Diagnosis", "diagnose",
    "DiagnosisError", "NoExcitationError", "RecordingError", "TooShortError",
    "ModelSpec", "nominal_spec",
    "Recording", "recording_from_bag", "recording_from_outputs", "write_bag",
    "write_report", "load_model", "save_model",
]
