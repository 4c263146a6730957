"""Moved to :mod:`hubbeam_ros.nodes.messages` (the layer that declares topics and types)."""

from ..nodes.messages import *  # noqa: F401,F403
from ..nodes.messages import __all__  # noqa: F401
