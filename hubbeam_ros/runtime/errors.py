"""Moved to :mod:`hubbeam_ros.errors` (used by every layer)."""

from ..errors import *  # noqa: F401,F403
from ..errors import __all__  # noqa: F401
