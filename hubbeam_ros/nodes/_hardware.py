"""The rig's hardware seam: one DAQ object per process, shared by the nodes that use it.

A hardware spec is ``MODULE:FACTORY`` optionally followed by options,
``MODULE:FACTORY,key=value,key=value`` (values parsed as YAML scalars).
``FACTORY(rig: dict, options: dict)`` returns the hardware object:

* a DAQ *source* has ``read(now_ns) -> dict`` with the digitised readings of
  the latest sample: ``hub_angle`` (rad), ``strain_a``, ``strain_b``, ``x``,
  ``y`` (m), ``in_range`` (bool), and where the hardware has them its own
  ``stamp_ns`` (acquisition time, ns of ROS time) and ``counter`` (sample
  number); in simulation also ``truth`` (the plant's noise-free values);
* a DAC *sink* has ``write(volts)``; optional ``close()`` is called at exit.

One physical DAQ card is usually both: the ``daq`` node reads it and the
``amplifier_driver`` writes it. :func:`open_hardware` returns the same object
for the same spec within a process (the card is opened once), so those two
nodes must share a process (the rig process of the launch files). Two
processes naming the same spec would open two cards: on real hardware the
second open fails; a simulated DAQ would be a second, separate rig.
"""

from __future__ import annotations

import threading
from typing import Any, Mapping

import yaml

from ..plugins import PluginError, load_factory

__all__ = ["parse_spec", "open_hardware", "close_all"]

_OPEN: dict[str, Any] = {}
_LOCK = threading.Lock()


def parse_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """``'mod:fac,a=1,b=x'`` -> ``('mod:fac', {'a': 1, 'b': 'x'})``."""
    head, *opts = [p.strip() for p in str(spec).split(",")]
    options: dict[str, Any] = {}
    for o in opts:
        if not o:
            continue
        key, sep, val = o.partition("=")
        if not sep or not key:
            raise PluginError(f"hardware spec {spec!r}: option {o!r} is not key=value")
        options[key.strip()] = yaml.safe_load(val) if val.strip() else ""
    return head, options


def open_hardware(spec: str, rig: Mapping[str, Any], what: str) -> Any:
    """The process's hardware object for ``spec`` (opened on first use), checked for ``what``.

    ``what`` is ``'source'`` (needs ``read``) or ``'sink'`` (needs ``write``).
    """
    need = {"source": "read", "sink": "write"}[what]
    with _LOCK:
        hw = _OPEN.get(spec)
        if hw is None:
            head, options = parse_spec(spec)
            factory = load_factory(head, "DAQ")
            hw = factory(dict(rig), options)
            _OPEN[spec] = hw
    if not callable(getattr(hw, need, None)):
        raise PluginError(f"DAQ {spec} has no {need}() and cannot serve as a {what}")
    return hw


def close_all() -> None:
    """Close every hardware object opened in this process (``close()`` where it has one)."""
    with _LOCK:
        for hw in _OPEN.values():
            close = getattr(hw, "close", None)
            if callable(close):
                close()
        _OPEN.clear()
