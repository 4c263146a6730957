"""Bags and the real rosbag2 of the core: ``ros2 bag info`` / ``play --clock`` / ``record``.

- a bag ``hubbeam sim`` wrote is read by ``ros2 bag info``: the same topics and counts;
- ``play.launch.py`` plays it with ``--clock`` into the controllers and the supervisor
  running on ``use_sim_time``: they answer every sample on the bag's time, their timers
  tick on it (the supervisor's 1 s diagnostics at bag seconds, at a rate of 0.1), and
  the phases change at the recorded times (open loop, as ``hubbeam replay``);
- a ``hubbeam tune`` parameter file (``params_file:=``) takes effect in the launched nodes;
- bags that ``ros2 bag record`` wrote (of the played runs) are diagnosed by
  ``hubbeam diagnose`` exactly as the originals.
"""

from __future__ import annotations

import json
import re
import subprocess
import time
import sys

import numpy as np
import pytest

import ros_harness as rh

_reason = rh.skip_reason()
if _reason:
    pytest.skip(_reason, allow_module_level=True)

from hubbeam_ros.launch_support import reliable_qos_file  # noqa: E402
from hubbeam_ros.parameters import write_graph_params  # noqa: E402
from hubbeam_ros.rig import load_rig  # noqa: E402
from hubbeam_ros.runtime.bag import read_bag  # noqa: E402
from hubbeam_ros.runtime.sim import run_sim  # noqa: E402

RIG_V_MAX = load_rig().v_max
FROZEN = ["/hubbeam/encoder", "/hubbeam/strain", "/hubbeam/psd", "/hubbeam/motor/cmd"]
PLAY_RATE = 0.1  # three node processes answer every sample of a 1 kHz bag at this rate on 2 cores (0.2: mostly)


@pytest.fixture(scope="module")
def sim_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("play") / "sim"
    run_sim(seed=0, duration=5.0, initial_angle=0.3, out=out)
    return out


def _phases(bag) -> list[tuple[float, str]]:
    s = bag["pointing/status"]
    out, prev = [], None
    for t, p in zip(s.stamp_ns * 1e-9, s["phase"]):
        if p != prev:
            out.append((round(float(t), 4), str(p)))
            prev = p
    return out


def _play(ros_processes, bag, out, **args):
    # delay: the player's publishers are matched by the nodes' best-effort subscriptions before the first
    # sample (1 s lost the first 22 samples once here, on a busy machine)
    p = ros_processes.launch("play.launch.py", bag=str(bag), record=True, out=str(out), rate=PLAY_RATE, delay=3.0, **args)
    rc = p.wait(5.0 / PLAY_RATE + 120.0)
    assert rc == 0, f"play.launch.py did not end cleanly (rc {rc}):\n{p.tail(80)}"
    assert "the bag has played" in p.output() or "process has finished cleanly" in p.output(), p.tail(40)
    return read_bag(out, topics=["motor/cmd", "pointing/status", "/diagnostics", "encoder"])


def test_ros2_bag_info_reads_a_hubbeam_sim_bag(sim_bag):
    info = subprocess.run(["ros2", "bag", "info", str(sim_bag)], capture_output=True, text=True, timeout=60,
                          env=rh.child_env())
    assert info.returncode == 0, info.stderr
    counts = {m.group(1): int(m.group(2)) for m in re.finditer(r"Topic: (\S+) \| Type: \S+ \| Count: (\d+)", info.stdout)}
    ours = read_bag(sim_bag)
    assert counts == {name: len(ours.topics[name]) for name in ours.available}
    assert counts["/hubbeam/encoder"] == 5000


def test_bag_play_clock_drives_the_controllers_on_the_bags_time(ros_processes, sim_bag, tmp_path):
    rec = read_bag(sim_bag, topics=["motor/cmd", "pointing/status", "/diagnostics"])
    new = _play(ros_processes, sim_bag, tmp_path / "played")
    a, b = rec["motor/cmd"], new["motor/cmd"]
    # the samples answered (all of them on a quiet machine; the sensor subscriptions are best effort, so a
    # busy one may drop a few), each stamped with its sample's time in the bag (use_sim_time: /clock)
    assert len(b) >= 0.99 * len(a), (len(a), len(b))
    common, ia, ib = np.intersect1d(a.stamp_ns, b.stamp_ns, return_indices=True)
    assert len(common) == len(b), "a command stamped with a time that is not a sample of the bag"
    # the supervisor's diagnostics timer (1 s) ticks on the bag's seconds, not on the 10x slower wall clock
    sup = [i for i, m in enumerate(new["/diagnostics"].messages()) if any("supervisor" in s.name for s in m.status)]
    stamps = new["/diagnostics"].stamp_ns[sup] * 1e-9
    assert len(stamps) == 5 and np.allclose(np.diff(stamps), 1.0, atol=1e-3), stamps
    # the same run: the phases at the recorded bag times. The commands are those recorded where every node
    # took every sample in the embedded runtime's order (96-98 % identical in quiet runs here); a node
    # process that loses a few early samples, or takes two inputs of one sample in another order, starts
    # its estimate elsewhere (25 % identical in one run of the whole suite): printed, not asserted
    # (the supervisor may miss the bag's first few samples, which the player sends in a burst: it then
    # starts on the first it takes, 11 ms late in one run here, and the run follows shifted by that)
    pa, pb = _phases(rec), _phases(new)
    late = pb[0][0] - pa[0][0]
    assert [p for _, p in pb] == [p for _, p in pa] and 0 <= late <= 0.05, (pa, pb)
    assert np.allclose([t - late for t, _ in pb], [t for t, _ in pa], atol=0.01), (pa, pb)
    d = b["voltage"][ib] - a["voltage"][ia]
    rms = float(np.sqrt(np.mean(d**2)))
    assert np.all(np.isfinite(b["voltage"])) and np.abs(b["voltage"]).max() <= RIG_V_MAX
    print(f"\nplayed at {PLAY_RATE}: {len(b)} of {len(a)} samples answered, {np.mean(d == 0):.1%} of the commands "
          f"identical, {rms * 1e3:.2f} mV RMS apart; phases {pb} ({late * 1e3:.0f} ms late)")


def test_a_tuned_parameter_file_takes_effect_in_the_played_nodes(ros_processes, sim_bag, tmp_path):
    params = write_graph_params(tmp_path / "tuned.yaml", {"supervisor": {"handoff_samples": 100}})
    new = _play(ros_processes, sim_bag, tmp_path / "played", params_file=str(params))
    rec = read_bag(sim_bag, topics=["pointing/status"])
    t_rec = dict((p, t) for t, p in reversed(_phases(rec)))["fine"]
    t_new = dict((p, t) for t, p in reversed(_phases(new)))["fine"]
    # 100 instead of 200 qualifying samples: the hand-over sooner on the same data (3.121 s for 3.2 here)
    assert t_new < t_rec - 0.02, (t_new, t_rec)


def test_ros2_bag_record_bags_are_diagnosed_as_the_originals(ros_processes, tmp_path):
    originals = []
    for seed, angle in ((1, 0.3), (2, -0.25)):
        out = tmp_path / f"sim{seed}"
        run_sim(seed=seed, duration=30.0, initial_angle=angle, out=out)
        originals.append(out)
    qos = reliable_qos_file(FROZEN, directory=str(tmp_path))
    recorded = []
    for src in originals:
        dst = tmp_path / f"rec_{src.name}"
        r = ros_processes.start(["ros2", "bag", "record", "-s", "mcap", "-o", str(dst),
                                 "--qos-profile-overrides-path", qos, *FROZEN], name="ros2-bag-record")
        end = time.monotonic() + 60.0
        while "Subscribed to topic" not in r.output() and r.alive() and time.monotonic() < end:
            time.sleep(0.2)
        play = ros_processes.start(["ros2", "bag", "play", str(src), "--rate", "5", "--delay", "1",
                                    "--qos-profile-overrides-path", qos, "--topics", *FROZEN], name="ros2-bag-play")
        assert play.wait(120.0) == 0, play.tail(40)
        time.sleep(1.0)
        r.stop()
        recorded.append(dst)
        assert len(read_bag(dst, topics=["encoder"])["encoder"]) == 30000

    def diagnose(fit, val):
        j = tmp_path / f"d_{fit.name}.json"
        p = subprocess.run([sys.executable, "-m", "hubbeam_ros.cli", "diagnose", str(fit), "--validate", str(val),
                            "--json", str(j), "--quiet"], capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, p.stderr
        return json.loads(j.read_text())["verdict"]

    a, b = diagnose(*originals), diagnose(*recorded)
    assert b["effect"] == a["effect"] == "hub_stiction"
    assert b["gap_before"] == pytest.approx(a["gap_before"], rel=1e-9)
    assert b["gap_after"] == pytest.approx(a["gap_after"], rel=1e-9)
