"""One BLAS thread for this package's small matrices.

numpy's OpenBLAS starts a thread per core and hands products of a few hundred
elements to them. Ours are that small (a 14-state Kalman filter, batched over
a grid's candidates), so the threads cost more than they give: on the 2-core
machine, :func:`hubbeam_ros.gap.diagnose` of the held-out benchmark case 880048
(a 30 s fit bag, two validation bags; called in one Python process) took 33.8 s
of CPU and 19.8 s of wall time with them, 18.1 s and 18.1 s with
``OPENBLAS_NUM_THREADS=1``, and 18.4 s and 18.4 s under this module's
decorator, for the same verdict and gap (measured in the issue 10 note).

:func:`single_blas_thread` limits BLAS to one thread around the package's
long-running entry points (the diagnosis, the embedded runtime, the ROS-free
runner, replay and re-simulation), through threadpoolctl, which changes the
limit of the loaded library at run time (environment variables such as
``OPENBLAS_NUM_THREADS`` act only before numpy is imported). Outside those
calls the caller's setting is restored. Without threadpoolctl everything
still runs, multi-threaded, with one warning saying what to install.
"""

from __future__ import annotations

import functools
import warnings
from contextlib import contextmanager
from typing import Callable, Iterator, TypeVar

__all__ = ["single_blas_thread", "blas_threads"]

F = TypeVar("F", bound=Callable)

_warned = False


@contextmanager
def _limit() -> Iterator[None]:
    global _warned
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        if not _warned:
            _warned = True
            warnings.warn("threadpoolctl is not installed, so BLAS keeps one thread per core and the diagnosis "
                          "takes about twice the CPU; install it: pip install 'threadpoolctl>=3.1' "
                          "(Ubuntu: apt install python3-threadpoolctl)", RuntimeWarning, stacklevel=4)
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def single_blas_thread(fn: F) -> F:
    """Decorator: run ``fn`` with BLAS limited to one thread (restored afterwards)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with _limit():
            return fn(*args, **kwargs)

    return wrapper  # type: ignore[return-value]


def blas_threads() -> int | None:
    """The threads the loaded BLAS would use now (None without threadpoolctl or a BLAS it knows)."""
    try:
        from threadpoolctl import threadpool_info
    except ImportError:
        return None
    n = [int(i["num_threads"]) for i in threadpool_info() if i.get("user_api") == "blas"]
    return max(n) if n else None
