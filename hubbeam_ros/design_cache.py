"""Controller designs and beam modes kept on disk, keyed by everything they are computed from.

Every start of a node, of ``hubbeam sim`` or of a test computes the same
designs from the same rig and parameters. Measured on this project's 2-core
machine: importing python-control (which pulls in scipy.signal and
scipy.stats) takes 2 to 5 s, the beam-mode search 0.6 to 0.7 s, the coarse
and fine designs a few tenths; a start-up that finds its designs here skips
all of it (python-control is imported only when a design is computed).

:func:`cached` stores a result as a pickle under the cache directory, named
by a SHA-256 of

* the key (the design's inputs: rig values, parameters, matrices),
* the source files of the code that computes it (a change of the code is a
  new entry, never a stale result), and
* the versions of numpy, scipy and python-control.

The directory is ``$HUBBEAM_CACHE_DIR``, else ``$XDG_CACHE_HOME/hubbeam_ros``,
else ``~/.cache/hubbeam_ros``; ``HUBBEAM_CACHE=off`` turns the cache off. An
entry that cannot be read (cut short, another Python) is computed again and
rewritten; a directory that cannot be written is simply not used. Entries
are written to a temporary file and renamed, so concurrent processes never
read half an entry.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import pickle
import tempfile
from pathlib import Path
from typing import Any, Callable, Iterable, TypeVar

import numpy as np

__all__ = ["cached", "cache_dir", "digest", "STATS"]

T = TypeVar("T")

#: Counts of this process: ``hits``, ``misses`` (computed), ``errors`` (an entry unreadable, or unwritable).
STATS = {"hits": 0, "misses": 0, "errors": 0}

_SOURCE_HASHES: dict[str, str] = {}
_VERSIONS: str | None = None


def cache_dir() -> Path | None:
    """Where entries live, or None when the cache is off."""
    if os.environ.get("HUBBEAM_CACHE", "").strip().lower() in ("off", "0", "no", "false"):
        return None
    d = os.environ.get("HUBBEAM_CACHE_DIR")
    if d:
        return Path(d)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "hubbeam_ros"


def _feed(h: Any, obj: Any) -> None:
    if obj is None or isinstance(obj, (bool, int, str)):
        h.update(f"{type(obj).__name__}:{obj!r};".encode())
    elif isinstance(obj, float):
        h.update(f"f:{obj.hex()};".encode())
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        h.update(f"a:{a.dtype.str}:{a.shape};".encode())
        h.update(a.tobytes())
    elif isinstance(obj, np.generic):
        _feed(h, obj.item())
    elif isinstance(obj, dict):
        h.update(b"{")
        for k in sorted(obj, key=repr):
            _feed(h, k)
            _feed(h, obj[k])
        h.update(b"}")
    elif isinstance(obj, (list, tuple)):
        h.update(b"[")
        for v in obj:
            _feed(h, v)
        h.update(b"]")
    else:
        raise TypeError(f"design cache: cannot key on a {type(obj).__name__}; pass plain values, dicts, lists or arrays")


def digest(obj: Any) -> str:
    """SHA-256 of a structure of plain values, dicts, lists and numpy arrays (exact: floats by their bits)."""
    h = hashlib.sha256()
    _feed(h, obj)
    return h.hexdigest()


def _source_hash(path: str) -> str:
    s = _SOURCE_HASHES.get(path)
    if s is None:
        s = hashlib.sha256(Path(path).read_bytes()).hexdigest()
        _SOURCE_HASHES[path] = s
    return s


def _versions() -> str:
    global _VERSIONS
    if _VERSIONS is None:
        parts = []
        for dist in ("numpy", "scipy", "control"):
            try:
                parts.append(f"{dist}={importlib.metadata.version(dist)}")
            except importlib.metadata.PackageNotFoundError:
                parts.append(f"{dist}=none")
        _VERSIONS = ",".join(parts)
    return _VERSIONS


def cached(kind: str, key: Any, compute: Callable[[], T], sources: Iterable[str]) -> T:
    """``compute()``, or its result stored under (``kind``, ``key``, ``sources``' contents, library versions)."""
    d = cache_dir()
    if d is None:
        STATS["misses"] += 1
        return compute()
    name = digest([kind, key, [_source_hash(s) for s in sources], _versions()])
    path = d / f"{kind}-{name[:40]}.pkl"
    if path.is_file():
        try:
            with open(path, "rb") as f:
                value = pickle.load(f)
            STATS["hits"] += 1
            return value
        except Exception:  # noqa: BLE001 - a cut or foreign entry: computed again below
            STATS["errors"] += 1
    value = compute()
    STATS["misses"] += 1
    try:
        d.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{kind}-", dir=d)
        with os.fdopen(fd, "wb") as f:
            pickle.dump(value, f, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, path)
    except OSError:
        STATS["errors"] += 1
    return value
