"""Parameter specifications and ROS 2 parameter files (ROS-free, layer 0).

A tunable number of a node has one home: that node's parameter file
``config/<node_name>.yaml`` in the ROS 2 ``ros__parameters`` format, which
``ros2 run ... --ros-args --params-file`` and ``hubbeam sim`` both read. Code
declares *what* a parameter is (:class:`ParamSpec`: type, range, unit,
description); the file says what it *is set to*.

File layout (the node-name key uses the ``/**/`` wildcard so the file fits
any namespace)::

    /**/coarse_controller:
      ros__parameters:
        slew_time: 4.0
"""

from __future__ import annotations

import math
import numbers
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import yaml

__all__ = ["ParamSpec", "ParameterError", "config_dir", "param_file", "load_param_file", "load_graph_params",
           "write_graph_params", "node_defaults", "check_params"]

_TYPES = {"bool": bool, "int": int, "float": float, "str": str, "float_array": list}


class ParameterError(ValueError):
    """A parameter value was rejected: wrong type, out of range, unknown or read-only."""


@dataclass(frozen=True)
class ParamSpec:
    """What a parameter is.

    Parameters
    ----------
    name : str
    type : {'bool', 'int', 'float', 'str', 'float_array'}
    description : str
    low, high : float, optional
        Closed range for numbers (becomes a FloatingPointRange/IntegerRange).
    read_only : bool
        Settable only at start-up.
    unit : str
    """

    name: str
    type: str
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = False
    unit: str = ""

    def __post_init__(self) -> None:
        if self.type not in _TYPES:
            raise ValueError(f"ParamSpec {self.name}: type must be one of {sorted(_TYPES)}")

    def check(self, value: Any, node: str = "") -> Any:
        """Return ``value`` as this parameter's type, or raise ParameterError.

        Typed as rcl types a ROS parameter: a ``'float'`` (ROS double) refuses
        an integer (``2``; write ``2.0``), an ``'int'`` refuses a float
        (``2.0``; write ``2``), a ``'float_array'`` refuses integer elements,
        and ``bool`` is neither an int nor a float. ``node`` names the node in
        the messages.
        """
        t = self.type
        who = f"parameter '{self.name}'" + (f" of node '{node}'" if node else "")
        if t == "float" and _is_integer(value):
            raise ParameterError(f"{who} is a double; write {int(value)}.0, not {int(value)}")
        if t == "int" and isinstance(value, float) and value.is_integer():
            raise ParameterError(f"{who} is an integer; write {int(value)}, not {value!r}")
        if t == "float_array" and isinstance(value, (list, tuple)) and any(_is_integer(x) for x in value):
            fixed = ", ".join(f"{float(x)!r}" if _is_integer(x) else repr(x) for x in value)
            raise ParameterError(f"{who} is a double array; write [{fixed}], not {list(value)!r}")
        try:
            if t == "bool":
                if not isinstance(value, bool):
                    raise TypeError
                v: Any = value
            elif t == "int":
                if not _is_integer(value):
                    raise TypeError
                v = int(value)
            elif t == "float":
                if isinstance(value, (bool, str)):
                    raise TypeError
                v = float(value)
            elif t == "str":
                if not isinstance(value, str):
                    raise TypeError
                v = value
            else:
                if isinstance(value, (str, bytes)) or any(isinstance(x, (bool, str, bytes)) for x in value):
                    raise TypeError
                v = [float(x) for x in value]
        except (TypeError, ValueError):
            raise ParameterError(f"{who} must be of type {t}, got {value!r}") from None
        nums = v if isinstance(v, list) else [v] if t in ("int", "float") else []
        unit = f" {self.unit}" if self.unit else ""
        for x in nums:
            if isinstance(x, float) and not math.isfinite(x):
                raise ParameterError(f"{who} must be finite, got {x}")
            if self.low is not None and x < self.low:
                raise ParameterError(f"{who} = {x}{unit} is below its range [{self.low}, {self.high}]")
            if self.high is not None and x > self.high:
                raise ParameterError(f"{who} = {x}{unit} is above its range [{self.low}, {self.high}]")
        return v


def _is_integer(value: Any) -> bool:
    """An integer value that is not a bool (Python int, numpy integer)."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def config_dir() -> Path:
    """The ``config/`` directory: source tree, else an installed ``share/hubbeam_ros/config``."""
    env = os.environ.get("HUBBEAM_CONFIG")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    cands = [here.parents[1] / "config"]
    cands += [p / "share" / "hubbeam_ros" / "config" for p in here.parents]
    cands.append(Path(sys.prefix) / "share" / "hubbeam_ros" / "config")
    for c in cands:
        if (c / "rig.yaml").is_file():
            return c
    raise ParameterError("hubbeam_ros config/ directory not found (set HUBBEAM_CONFIG to it)")


def param_file(node_name: str) -> Path:
    """Path of a node's parameter file, ``config/<node_name>.yaml``."""
    return config_dir() / f"{node_name}.yaml"


def load_param_file(path: str | os.PathLike[str], node_name: str) -> dict[str, Any]:
    """Read one node's ``ros__parameters`` from a ROS 2 parameter file.

    Keys matching the node are ``<name>``, ``/<name>``, ``/**/<name>``, ``/**``,
    or ``/<ns>/<name>``; later, more specific entries win, as in rcl.
    """
    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
    except OSError as e:
        raise ParameterError(f"cannot read parameter file {p}: {e}") from e
    except yaml.YAMLError as e:
        raise ParameterError(f"parameter file {p} is not valid YAML: {e}") from e
    if not isinstance(doc, dict):
        raise ParameterError(f"parameter file {p}: top level must be a mapping of node names")
    out: dict[str, Any] = {}
    order = []
    for key, body in doc.items():
        k = str(key)
        if k in ("/**",):
            rank = 0
        elif k in (f"/**/{node_name}",):
            rank = 1
        elif k in (node_name, f"/{node_name}") or (k.startswith("/") and k.rsplit("/", 1)[-1] == node_name):
            rank = 2
        else:
            continue
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise ParameterError(f"parameter file {p}: entry '{k}' lacks 'ros__parameters'")
        order.append((rank, body["ros__parameters"] or {}))
    for _, params in sorted(order, key=lambda x: x[0]):
        out.update(params)
    return out


def load_graph_params(path: str | os.PathLike[str], node_names: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Per-node values from one ROS 2 parameter file that sets several nodes (``hubbeam sim --params``).

    Each node gets what :func:`load_param_file` gives it (``/**`` entries
    included); nodes the file does not mention get nothing. A key that names
    no node of ``node_names`` is an error (a typo would otherwise be ignored).
    """
    p = Path(path)
    if not p.is_file():
        raise ParameterError(f"parameter file {p}: no such file")
    try:
        doc = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError as e:
        raise ParameterError(f"parameter file {p} is not valid YAML: {e}") from e
    if not isinstance(doc, dict):
        raise ParameterError(f"parameter file {p}: top level must be a mapping of node names")
    names = set(node_names)
    for key in doc:
        k = str(key)
        if k != "/**" and k.rsplit("/", 1)[-1] not in names:
            raise ParameterError(f"parameter file {p}: '{k}' names no node of the graph ({', '.join(sorted(names))})")
    return {n: v for n in node_names if (v := load_param_file(p, n))}


def write_graph_params(path: str | os.PathLike[str], values: Mapping[str, Mapping[str, Any]], header: str = "") -> Path:
    """Write per-node values as one ROS 2 parameter file (``/**/<node>`` keys: any namespace).

    ``ros2 run ... --ros-args --params-file FILE`` and ``hubbeam sim --params FILE`` both read it.
    ``header`` becomes comment lines at the top.
    """
    p = Path(path)
    doc = {f"/**/{node}": {"ros__parameters": {k: _plain(v) for k, v in vals.items()}} for node, vals in values.items() if vals}
    text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text + yaml.safe_dump(doc, sort_keys=False, default_flow_style=False), encoding="utf-8")
    return p


def _plain(v: Any) -> Any:
    """A value YAML writes as its ROS type (numpy scalars as Python ones; floats keep their point)."""
    if isinstance(v, bool):
        return v
    if _is_integer(v):
        return int(v)
    if isinstance(v, numbers.Real):
        return float(v)
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    return v


def node_defaults(node_name: str, specs: Sequence[ParamSpec], *, subset: bool = False) -> dict[str, Any]:
    """The values of a node's declared parameters from its file in ``config/``.

    Every declared parameter must be set there (one home for each value);
    a missing or unknown one is an error naming it. ``subset=True`` is for a
    component that takes only some of its node's parameters (the node itself
    declares and checks the rest): other keys in the file are then ignored.
    """
    path = param_file(node_name)
    if not path.is_file():
        raise ParameterError(f"node '{node_name}' has no parameter file {path}")
    vals = load_param_file(path, node_name)
    if subset:
        names = {s.name for s in specs}
        vals = {k: v for k, v in vals.items() if k in names}
    return check_params(node_name, specs, vals, require_all=True, source=str(path))


def check_params(node_name: str, specs: Sequence[ParamSpec], values: Mapping[str, Any], *, require_all: bool = False, source: str = "") -> dict[str, Any]:
    """Validate ``values`` against ``specs``; return the coerced dict."""
    by = {s.name: s for s in specs}
    unknown = sorted(set(values) - set(by) - {"use_sim_time"})
    where = f" in {source}" if source else ""
    if unknown:
        raise ParameterError(f"node '{node_name}' has no parameter(s) {', '.join(unknown)}{where}; known: {', '.join(sorted(by))}")
    if require_all:
        missing = sorted(set(by) - set(values))
        if missing:
            raise ParameterError(f"node '{node_name}': parameter(s) {', '.join(missing)} not set{where}")
    return {k: by[k].check(v, node_name) for k, v in values.items() if k in by}
