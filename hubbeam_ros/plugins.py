"""Loading ``MODULE:FACTORY`` plug-ins (plant simulators, DAQ sources), with clear errors."""

from __future__ import annotations

import importlib
from typing import Any, Callable

__all__ = ["PluginError", "load_factory"]


class PluginError(ImportError):
    """A ``MODULE:FACTORY`` plug-in could not be loaded."""


def load_factory(spec: str, what: str = "plug-in") -> Callable[..., Any]:
    """Import ``MODULE`` (from ``sys.path`` as it stands) and return its attribute ``FACTORY``."""
    if not isinstance(spec, str) or spec.count(":") != 1 or not all(spec.split(":")):
        raise PluginError(f"{what} must be given as MODULE:FACTORY (e.g. mypkg.rigsim:make_plant), got {spec!r}")
    mod_name, attr = spec.split(":")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as e:
        raise PluginError(f"{what} {spec}: cannot import module '{mod_name}': {e}. Is it on sys.path (PYTHONPATH)?") from e
    obj = mod
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise PluginError(f"{what} {spec}: module '{mod_name}' has no attribute '{attr}'") from None
    if not callable(obj):
        raise PluginError(f"{what} {spec}: '{attr}' is not callable")
    return obj
