"""hubbeam_ros.design_cache: designs kept on disk are the designs computed, and a warm start needs no python-control."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from hubbeam_ros import design_cache as dc


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("HUBBEAM_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("HUBBEAM_CACHE", raising=False)
    return tmp_path / "cache"


def test_the_key_is_exact():
    a = np.array([1.0, 2.0])
    assert dc.digest({"x": 1.0, "y": a}) == dc.digest({"y": a.copy(), "x": 1.0})  # dict order does not matter
    assert dc.digest([0.1 + 0.2]) != dc.digest([0.3])  # floats by their bits
    assert dc.digest([a]) != dc.digest([a.astype(np.float32)])  # dtype is part of it
    assert dc.digest([a]) != dc.digest([a.reshape(2, 1)])  # and shape
    assert dc.digest([1]) != dc.digest([1.0]) != dc.digest(["1"])
    with pytest.raises(TypeError, match="cannot key"):
        dc.digest([object()])


def test_computed_once_then_read_and_a_bad_entry_is_computed_again(cache):
    calls = []

    def compute():
        calls.append(1)
        return {"K": np.arange(3.0)}

    src = [dc.__file__]
    v1 = dc.cached("t", [1.0], compute, src)
    v2 = dc.cached("t", [1.0], compute, src)
    assert len(calls) == 1 and np.array_equal(v1["K"], v2["K"])
    dc.cached("t", [2.0], compute, src)  # another key: computed
    assert len(calls) == 2
    entries = sorted(p for p in cache.iterdir() if p.name.startswith("t-"))
    assert len(entries) == 2
    for p in cache.iterdir():
        p.write_bytes(b"\x80\x05 cut short")  # every entry damaged
    errors = dc.STATS["errors"]
    v3 = dc.cached("t", [1.0], compute, src)
    assert len(calls) == 3 and np.array_equal(v3["K"], v1["K"]) and dc.STATS["errors"] == errors + 1
    assert dc.cached("t", [1.0], compute, src) is not None and len(calls) == 3  # rewritten whole
    # the entry read again was rewritten whole; the other (not read since) is still the damaged one
    assert sorted(p.stat().st_size > 20 for p in entries) == [False, True]


def test_off_and_unwritable_both_just_compute(cache, monkeypatch, tmp_path):
    calls = []
    monkeypatch.setenv("HUBBEAM_CACHE", "off")
    for _ in range(2):
        dc.cached("t", [0], lambda: calls.append(1) or 5, [dc.__file__])
    assert len(calls) == 2 and not cache.exists()
    monkeypatch.delenv("HUBBEAM_CACHE")
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("HUBBEAM_CACHE_DIR", str(blocker / "cache"))
    assert dc.cached("t", [0], lambda: calls.append(1) or 7, [dc.__file__]) == 7


def test_designs_from_the_cache_are_the_designs_computed(cache, monkeypatch):
    from hubbeam_ros.control.coarse import CoarseController
    from hubbeam_ros.control.fine import FineController
    from hubbeam_ros.rig import load_rig

    rig = load_rig()
    monkeypatch.setenv("HUBBEAM_CACHE", "off")
    c0, f0 = CoarseController(rig), FineController(rig)
    monkeypatch.delenv("HUBBEAM_CACHE")
    CoarseController(rig), FineController(rig)  # fills the cache
    hits = dc.STATS["hits"]
    c1, f1 = CoarseController(rig), FineController(rig)
    assert dc.STATS["hits"] >= hits + 3  # coarse design, the fine stage's free and hold LQGs
    for a, b in ((c0.d.Kx, c1.d.Kx), (c0.d.Mk, c1.d.Mk), (f0.free_design.K, f1.free_design.K),
                 (f0.hold_design.K, f1.hold_design.K), (f0.hold_design.M, f1.hold_design.M)):
        assert np.array_equal(a, b)  # bit for bit


def test_a_warm_start_imports_no_python_control(cache):
    code = textwrap.dedent("""
        import sys
        from hubbeam_ros.runtime.embedded import EmbeddedRuntime
        from hubbeam_ros.runtime.sim import build_graph
        build_graph(EmbeddedRuntime(namespace="/hubbeam"))
        print("control" in sys.modules)
    """)
    env = {**os.environ, "HUBBEAM_CACHE_DIR": str(cache)}
    cold = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    warm = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert cold.returncode == 0 and warm.returncode == 0, cold.stderr + warm.stderr
    assert cold.stdout.split()[-1] == "True"  # designing needs it
    assert warm.stdout.split()[-1] == "False"  # finding the designs does not
