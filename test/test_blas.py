"""BLAS limited to one thread inside the long-running entry points, and restored after them."""

import builtins
import warnings

import numpy as np
import pytest

from hubbeam_ros import blas
from hubbeam_ros.blas import blas_threads, single_blas_thread


def test_limit_inside_and_restored_after():
    pytest.importorskip("threadpoolctl")
    before = blas_threads()
    if before is None:
        pytest.skip("threadpoolctl finds no BLAS in this numpy")

    @single_blas_thread
    def inside():
        a = np.random.default_rng(0).standard_normal((200, 200))
        return blas_threads(), float(np.trace(a @ a))

    n, tr = inside()
    assert n == 1
    assert blas_threads() == before
    a = np.random.default_rng(0).standard_normal((200, 200))
    assert tr == pytest.approx(float(np.trace(a @ a)), rel=1e-12)  # the same product, one thread or more


def test_entry_points_are_limited():
    from hubbeam_ros.control.closed_loop import run_closed_loop
    from hubbeam_ros.gap.diagnosis import diagnose
    from hubbeam_ros.runtime.replay import replay
    from hubbeam_ros.runtime.sim import run_sim

    for fn in (diagnose, run_sim, run_closed_loop, replay):
        assert getattr(fn, "__wrapped__", None) is not None, fn.__name__


def test_runs_without_threadpoolctl(monkeypatch):
    real_import = builtins.__import__

    def no_tpc(name, *args, **kwargs):
        if name == "threadpoolctl":
            raise ImportError("no threadpoolctl")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_tpc)
    monkeypatch.setattr(blas, "_warned", False)

    @single_blas_thread
    def work(x):
        return x + 1

    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        assert work(1) == 2
        assert work(2) == 3
    msgs = [str(x.message) for x in w if issubclass(x.category, RuntimeWarning)]
    assert len(msgs) == 1 and "pip install" in msgs[0]
    assert blas_threads() is None
