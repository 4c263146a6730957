"""Fixtures shared by the control tests (module-scoped, as they were in each module)."""

import os

import pytest

from hubbeam_ros.rig import load_rig


def _session_design_cache() -> None:
    """One design cache per test session (``hubbeam_ros.design_cache``), never the user's.

    Designs are computed once per session and found after that (child processes
    inherit it), and no entry left by another session or another checkout can
    stand in for a computation here. ``HUBBEAM_TEST_DESIGN_CACHE`` names a
    directory to keep between sessions instead.
    """
    import atexit
    import shutil
    import tempfile as _tf

    keep = os.environ.get("HUBBEAM_TEST_DESIGN_CACHE")
    if keep:
        os.environ["HUBBEAM_CACHE_DIR"] = keep
        return
    d = _tf.mkdtemp(prefix="hubbeam-test-designs-")
    os.environ["HUBBEAM_CACHE_DIR"] = d
    atexit.register(shutil.rmtree, d, True)


_session_design_cache()


@pytest.fixture(scope="module")
def rig():
    return load_rig()


@pytest.fixture(scope="module")
def coarse(rig):
    from hubbeam_ros.control.coarse import CoarseController

    return CoarseController(rig)


# -- real ROS 2: one ROS domain per session, child processes stopped and reported --------

import fcntl  # noqa: E402
import os  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

#: Domains a session may take (``HUBBEAM_TEST_DOMAINS=lo-hi`` to change;
#: ``HUBBEAM_TEST_DOMAIN_ID=N`` fixes one). Inside 0..101, safe on Linux.
DEFAULT_DOMAINS = "30-59"
_domain_lock = None


def _pick_domain() -> tuple[int, str]:
    """A ROS_DOMAIN_ID no other test session on this machine holds (a lock file per domain)."""
    global _domain_lock
    fixed = os.environ.get("HUBBEAM_TEST_DOMAIN_ID")
    if fixed:
        return int(fixed), "HUBBEAM_TEST_DOMAIN_ID"
    spec = os.environ.get("HUBBEAM_TEST_DOMAINS", DEFAULT_DOMAINS)
    try:
        lo, hi = (int(x) for x in spec.split("-"))
    except ValueError:
        raise pytest.UsageError(f"HUBBEAM_TEST_DOMAINS={spec!r}: expected LOW-HIGH, e.g. 30-59") from None
    n = hi - lo + 1
    for k in range(n):
        d = lo + (os.getpid() + k) % n
        path = os.path.join(tempfile.gettempdir(), f"hubbeam-ros-domain-{d}.lock")
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _domain_lock = fd  # held (open) until this process ends
        return d, f"locked {path}"
    raise pytest.UsageError(f"every ROS domain in {spec} is held by another test session "
                            "(/tmp/hubbeam-ros-domain-*.lock); set HUBBEAM_TEST_DOMAINS=LOW-HIGH")


def pytest_configure(config):
    domain, how = _pick_domain()
    os.environ["ROS_DOMAIN_ID"] = str(domain)  # in-process rclpy and every child process
    config._hubbeam_domain = (domain, how)


def pytest_report_header(config):
    domain, how = getattr(config, "_hubbeam_domain", (None, ""))
    return f"ROS_DOMAIN_ID={domain} for this session ({how})"


def pytest_runtest_setup(item):
    item._hubbeam_t0 = time.monotonic()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if not report.failed:
        return
    import sys

    harness = sys.modules.get("ros_harness")
    if harness is None:
        return
    t0 = getattr(item, "_hubbeam_t0", 0.0)
    for p in harness.STARTED:  # the processes that ran during this test
        if p.stopped_at is None or p.stopped_at >= t0:
            report.sections.append((f"output of {p.name} (pid {p.pid}, rc {p.returncode})",
                                    f"$ {' '.join(p.cmd)}\n{p.output()}"))


def pytest_sessionfinish(session):
    import sys

    harness = sys.modules.get("ros_harness")
    if harness is not None:
        harness.stop_everything()  # no child outlives the session (interrupted runs included)


@pytest.fixture
def ros_processes():
    """ros_harness.Processes of this test: every process it starts is stopped at teardown."""
    import ros_harness

    procs = ros_harness.Processes()
    yield procs
    procs.stop_all()
