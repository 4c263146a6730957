"""Typed errors of the diagnosis (layer 5).

Bag-level problems (missing path, missing topic, wrong type, empty topic) are
raised by :mod:`hubbeam_ros.runtime.bag` with its own typed errors
(:class:`hubbeam_ros.errors.BagError` and subclasses); the errors
here are about a recording that reads fine but cannot be diagnosed.
"""

from __future__ import annotations

from ..errors import HubbeamError

__all__ = ["DiagnosisError", "RecordingError", "TooShortError", "NoExcitationError"]


class DiagnosisError(HubbeamError):
    """The diagnosis cannot run on the data it was given."""


class RecordingError(DiagnosisError, ValueError):
    """A recording is malformed: misaligned, non-finite or missing samples."""


class TooShortError(RecordingError):
    """A recording is too short to predict over even one window."""


class NoExcitationError(RecordingError):
    """The motor command never moves the rig: nothing to compare a model against."""
