"""The simulated DAQ in a process of its own: the stand-in runs beside the graph, as a rig does.

On the bench the rig's physics costs the lab PC nothing: the hub turns and
the DAQ digitises on its own clock while the computer runs the graph. A
simulated DAQ that computes the stand-in inside the graph's process makes
the controllers pay for the physics too (on this project's 2-core machine,
about 0.3 ms of a 1 ms sample for the hysteretic stand-in and its sensor
chain). :class:`SimDaqProcess` gives the simulation the bench's arrangement:

* a child process (``python -m hubbeam_ros.rig.daq_process``) owns a
  :class:`~hubbeam_ros.rig.sim_daq.SimDaq` and keeps its own real-time
  schedule: at every sample instant it applies the voltages written during
  the period (at their instants, to 0.1 ms), advances the plant by one
  period and publishes the sample;
* the two processes share one small memory-mapped file (``/dev/shm`` where
  there is one): the latest sample under a sequence lock, and a ring of
  the writes with their monotonic instants;
* the first ``read()`` sets the phase: the DAQ's sample instants lie 0.75 of
  a period (``lead_fraction``) before the caller's reads, so that a caller on
  its own 1 kHz schedule finds each sample computed; ``read()`` returns the
  newest one, waiting (asleep, at most ``wait_fraction`` of a period) only
  when the child is behind. The child needs 0.4 to 0.6 ms (wake-up and
  compute, median, on this project's 2-core machine) for a sample, which
  real hardware does not: the simulated loop's latency from sample instant
  to command (the sample's stamp is its instant, so the nodes' age reports
  show it) is longer than the bench's by that lead.

The child exits when told (``close()``), when its parent has gone (it checks
every 0.1 s, so a killed graph leaves no orphan), or on an error, which it
writes where the parent reports it from. ``SIGINT`` is ignored in the child:
a Ctrl-C of the launch stops the graph, which then stops its DAQ.
"""

from __future__ import annotations

import json
import math
import mmap
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np

__all__ = ["SimDaqProcess"]

# layout of the shared file: int64 slots, then float64 slots, then the write ring, then text
_I_SEQ, _I_READY, _I_START, _I_STOP, _I_T0, _I_EPOCH, _I_STAMP, _I_COUNTER, _I_MISSED, _I_STALLS, _I_WHEAD, \
    _I_WRITES, _I_ERROR, _I_NTRUTH = range(14)
_NI = 16
_F_BASE = ("hub_angle", "strain_a", "strain_b", "x", "y", "in_range", "voltage")
_NF = 48  # the base readings and up to 41 truth values
_RING = 512  # writes in flight (one per sample is the graph's rate)
_TEXT = 4096  # truth keys at start, or the child's error
_SIZE = 8 * (_NI + _NF + 2 * _RING) + _TEXT


class _Shared:
    """Views of the shared file (both sides)."""

    def __init__(self, path: str, create: bool) -> None:
        self.path = path
        if create:
            with open(path, "wb") as f:
                f.truncate(_SIZE)
        self._f = open(path, "r+b")
        self.mm = mmap.mmap(self._f.fileno(), _SIZE)
        off = 0
        self.i = np.frombuffer(self.mm, dtype=np.int64, count=_NI, offset=off)
        off += 8 * _NI
        self.f = np.frombuffer(self.mm, dtype=np.float64, count=_NF, offset=off)
        off += 8 * _NF
        self.ring_t = np.frombuffer(self.mm, dtype=np.int64, count=_RING, offset=off)
        off += 8 * _RING
        self.ring_v = np.frombuffer(self.mm, dtype=np.float64, count=_RING, offset=off)
        off += 8 * _RING
        self._text_off = off

    def put_text(self, text: str) -> None:
        b = text.encode()[: _TEXT - 4]
        self.mm[self._text_off:self._text_off + 4] = len(b).to_bytes(4, "little")
        self.mm[self._text_off + 4:self._text_off + 4 + len(b)] = b

    def text(self) -> str:
        n = int.from_bytes(self.mm[self._text_off:self._text_off + 4], "little")
        return self.mm[self._text_off + 4:self._text_off + 4 + n].decode(errors="replace")

    def close(self) -> None:
        # the numpy views hold the buffer: drop them before the map
        self.i = self.f = self.ring_t = self.ring_v = None  # type: ignore[assignment]
        try:
            self.mm.close()
        except BufferError:  # a view still alive somewhere: the OS unmaps at exit
            pass
        self._f.close()


def _shm_dir() -> str:
    return "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else tempfile.gettempdir()


class SimDaqProcess:
    """The DAQ seam (``read``, ``write``, ``close``) over a :class:`SimDaq` running in a child process.

    Parameters
    ----------
    rig : mapping
        The rig as a plain dict (``Rig.to_dict()``).
    options : mapping
        The simulated DAQ's options (``seed``, ``initial_angle``, ``plant``).
    wait_fraction : float
        Longest wait in ``read()`` for a sample the child is still computing, as a fraction
        of the period; after it the newest sample is returned (a repeat of the last).
    lead_fraction : float
        The DAQ's sample instants lie this fraction of a period before the caller's reads
        (the first read sets the phase): the child wakes and computes a sample in 0.4 to
        0.6 ms here, so a caller that reads on its own period finds it ready instead of
        waiting for it, and the sample's age at the read (its stamp is its instant) says so.
    start_timeout : float
        Seconds to wait for the child to build its plant.
    """

    def __init__(self, rig: Mapping[str, Any], options: Mapping[str, Any], *, wait_fraction: float = 0.9,
                 lead_fraction: float = 0.75, start_timeout: float = 60.0) -> None:
        fd, path = tempfile.mkstemp(prefix="hubbeam-simdaq-", suffix=".shm", dir=_shm_dir())
        os.close(fd)
        self._sh = _Shared(path, create=True)
        spec = json.dumps({"rig": dict(rig), "options": {k: v for k, v in options.items() if k != "process"},
                           "parent": os.getpid()})
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "hubbeam_ros.rig.daq_process", path],
            stdin=subprocess.PIPE, close_fds=True)  # its stderr is ours: a traceback lands in the launch's log
        assert self._proc.stdin is not None
        self._proc.stdin.write(spec.encode())
        self._proc.stdin.close()
        deadline = time.monotonic() + start_timeout
        while not self._sh.i[_I_READY]:
            if self._proc.poll() is not None or self._sh.i[_I_ERROR]:
                raise RuntimeError(f"the simulated DAQ's process failed to start: {self._child_error()}")
            if time.monotonic() > deadline:
                self._kill()
                raise RuntimeError(f"the simulated DAQ's process did not start within {start_timeout:.0f} s")
            time.sleep(0.01)
        meta = json.loads(self._sh.text())
        self.period_ns = int(meta["period_ns"])
        self._truth_keys: list[str] = list(meta["truth_keys"])
        self._truth_bool = set(meta["truth_bool"])
        self.scheduling = str(meta.get("scheduling", "?"))  # the child's: 'fifo 50', or why not
        self._wait_ns = int(wait_fraction * self.period_ns)
        self._lead_ns = int(lead_fraction * self.period_ns)
        self._last_counter = -1
        self._last: dict[str, Any] | None = None
        self._started = False
        self._whead = 0
        self.writes = 0
        self.missed = 0  # sample instants no read came for (the counter jumped)
        self.stalls = 0  # the child could not keep its schedule (from the child)
        self.waits = 0  # reads that had to wait for the child
        self._closed = False

    # -- the seam ------------------------------------------------------------------------
    def read(self, now_ns: int | None = None) -> dict[str, Any]:
        """The newest sample (as :meth:`SimDaq.read`): the one whose instant passed last.

        If the child is still computing it, the read waits up to ``wait_fraction`` of a
        period, then returns the newest there is. Two reads within one period return
        the same sample (same counter).
        """
        sh = self._sh
        if not self._started:
            sh.i[_I_EPOCH] = (int(now_ns) if now_ns is not None else 0) - self._lead_ns
            sh.i[_I_T0] = time.monotonic_ns() - self._lead_ns
            sh.i[_I_START] = 1
            self._started = True
            self._t0 = int(sh.i[_I_T0])
            return self._await(0, 5_000_000_000)
        # the newest sample whose instant has passed; the child may still be computing it
        due = (time.monotonic_ns() - self._t0) // self.period_ns
        return self._await(due, self._wait_ns)

    def write(self, volts: float) -> None:
        """Hold ``volts`` at the amplifier from now on (the child saturates and applies it at this instant)."""
        v = float(volts)
        if not math.isfinite(v):
            v = 0.0
        sh = self._sh
        j = self._whead % _RING
        sh.ring_t[j] = time.monotonic_ns()
        sh.ring_v[j] = v
        self._whead += 1
        sh.i[_I_WHEAD] = self._whead
        self.writes += 1

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.write(0.0)
            self._sh.i[_I_STOP] = 1
            try:
                self._proc.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                self._kill()
        finally:
            self._sh.close()
            try:
                os.unlink(self._sh.path)
            except OSError:
                pass

    def __del__(self) -> None:  # pragma: no cover - a safety net; close() is the way
        try:
            self.close()
        except Exception:  # noqa: BLE001
            pass

    # -- internals -------------------------------------------------------------------------
    def _await(self, counter: int, wait_ns: int) -> dict[str, Any]:
        t_end = time.monotonic_ns() + wait_ns
        waited = False
        while True:
            s = self._snapshot()
            if s is not None and s["counter"] >= counter:
                break
            if time.monotonic_ns() >= t_end:
                if self._proc.poll() is not None:
                    raise RuntimeError(f"the simulated DAQ's process ended: {self._child_error()}")
                if s is None:
                    if self._last is None:
                        raise RuntimeError("the simulated DAQ gave no first sample within 5 s")
                    return dict(self._last)
                break
            waited = True
            time.sleep(100e-6)  # asleep: the GIL is free for the rest of the process
        self.waits += waited
        c = s["counter"]
        if self._last_counter >= 0 and c > self._last_counter + 1:
            self.missed += c - self._last_counter - 1
        self._last_counter = max(self._last_counter, c)
        self.stalls = int(self._sh.i[_I_STALLS])
        self._last = s
        return dict(s)

    def _snapshot(self) -> dict[str, Any] | None:
        sh = self._sh
        for _ in range(100):
            s1 = int(sh.i[_I_SEQ])
            if s1 == 0:
                return None
            if s1 & 1:
                continue
            f = sh.f.tolist()
            stamp, counter = int(sh.i[_I_STAMP]), int(sh.i[_I_COUNTER])
            if int(sh.i[_I_SEQ]) == s1:
                break
        else:
            return None
        n = len(_F_BASE)
        truth = {k: (bool(f[n + j]) if k in self._truth_bool else f[n + j]) for j, k in enumerate(self._truth_keys)}
        return {"stamp_ns": stamp, "counter": counter, "hub_angle": f[0], "strain_a": f[1], "strain_b": f[2],
                "x": f[3], "y": f[4], "in_range": bool(f[5]), "voltage": f[6], "truth": truth}

    def _child_error(self) -> str:
        try:
            text = self._sh.text() if self._sh.i[_I_ERROR] else ""
        except Exception:  # noqa: BLE001
            text = ""
        return text or f"exit code {self._proc.poll()} (its traceback, if any, is on stderr above)"

    def _kill(self) -> None:
        try:
            self._proc.kill()
            self._proc.wait(timeout=2.0)
        except Exception:  # noqa: BLE001
            pass


# ---------------------------------------------------------------------------------------------
# the child
# ---------------------------------------------------------------------------------------------
def _child(path: str) -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the graph stops us (close) or we see it gone
    spec = json.loads(sys.stdin.read())
    sh = _Shared(path, create=False)
    parent = int(spec["parent"])
    try:
        from .sim_daq import make_sim_daq

        daq = make_sim_daq(spec["rig"], {**spec["options"], "process": 0})
        P = daq.period_ns
        _warm_up(daq)
        probe = daq.plant.outputs()
        keys = list(probe) + ["hub_rate", "hub_stuck"]
        if len(_F_BASE) + len(keys) > _NF:
            raise RuntimeError(f"the plant has {len(keys)} outputs; the simulated DAQ carries at most {_NF - len(_F_BASE)}")
        from ..realtime import freeze_startup_objects, set_realtime

        freeze_startup_objects()  # a full collection of the start-up objects would stall the plant tens of ms

        sh.put_text(json.dumps({"period_ns": P, "truth_keys": keys, "truth_bool": ["hub_stuck"],
                                "scheduling": set_realtime(int(spec["options"].get("realtime_priority", 50)))}))
        sh.i[_I_READY] = 1
        while not sh.i[_I_START]:
            if sh.i[_I_STOP] or not _alive(parent):
                return 0
            time.sleep(0.001)
        sample = daq.begin(int(sh.i[_I_T0]), int(sh.i[_I_EPOCH]))
        _publish(sh, sample, keys)
        tail = 0
        check = 0
        while not sh.i[_I_STOP]:
            nxt = daq._t0 + (daq.k + 1) * P
            d = nxt - time.monotonic_ns()
            if d > 0:
                time.sleep(d * 1e-9)
            head = int(sh.i[_I_WHEAD])
            while tail < head:
                j = tail % _RING
                daq.write(float(sh.ring_v[j]), int(sh.ring_t[j]))
                tail += 1
            sample = daq.read()
            _publish(sh, sample, keys)
            sh.i[_I_STALLS] = daq.stalls
            check += 1
            if check >= 100:
                check = 0
                if not _alive(parent):
                    break
        return 0
    except BaseException as exc:  # noqa: BLE001 - reported to the parent
        sh.put_text(f"{type(exc).__name__}: {exc}")
        sh.i[_I_ERROR] = 1
        raise
    finally:
        if not _alive(parent):
            try:
                os.unlink(path)  # the parent went without closing: nobody else will
            except OSError:
                pass
        sh.close()


def _warm_up(daq: Any) -> None:
    """Step the plant once over every segment length a period can hold (0.1 ms quanta), at rest and driven.

    A plant that caches its step matrices by length (the stand-in does) then has
    them before the first sample, instead of computing a matrix exponential per
    new length (1-3 ms each here) while it should keep its period. ``begin`` resets
    the plant afterwards, so the run starts where it would have.
    """
    q = 100_000
    for v in (0.0, daq.rig.v_max, -daq.rig.v_max):
        for k in range(1, daq.period_ns // q + 1):
            daq.plant.advance(v, k * q * 1e-9)


def _publish(sh: _Shared, s: Mapping[str, Any], keys: list[str]) -> None:
    truth = s["truth"]
    vals = [s["hub_angle"], s["strain_a"], s["strain_b"], s["x"], s["y"], 1.0 if s["in_range"] else 0.0, s["voltage"]]
    vals += [float(truth.get(k, math.nan)) for k in keys]
    sh.i[_I_SEQ] += 1  # odd: writing
    sh.f[: len(vals)] = vals
    sh.i[_I_STAMP] = s["stamp_ns"]
    sh.i[_I_COUNTER] = s["counter"]
    sh.i[_I_SEQ] += 1  # even: a whole sample


def _alive(pid: int) -> bool:
    if os.getppid() != pid:
        return False
    try:
        os.kill(pid, 0)
    except OSError:
        return False
    return True


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print("usage: python -m hubbeam_ros.rig.daq_process SHARED_FILE (spec as JSON on stdin); "
              "started by SimDaqProcess, not by hand", file=sys.stderr)
        sys.exit(2)
    sys.exit(_child(sys.argv[1]))
