"""The transport model of the embedded runtime: latency, drops, order, clock offsets, timer jitter, seeds.

Each statistical test draws a few thousand deliveries from a fixed seed and
compares them with the configured distribution computed independently
(scipy.stats), at a tolerance that a correct model fails with probability
about 1e-3 for a random seed (so the fixed seed's pass is not luck-tuned),
while the errors a wrong model makes (a wrong scale, a lost order, a shared
loss across readers) are far outside it.
"""

import json
import math

import numpy as np
import pytest
from scipy import stats

from hubbeam_ros.nodes.base import NodeComponent, Port, QOS_RELIABLE, QOS_SENSOR
from hubbeam_ros.nodes.messages import MOTOR_COMMAND, motor_command, motor_command_values
from hubbeam_ros.runtime.embedded import EmbeddedRuntime, GraphError
from hubbeam_ros.runtime.transport import (
    Latency, TransportError, TransportModel, load_transport, parse_duration, parse_latency,
)

MS = 1_000_000
US = 1_000


class Source(NodeComponent):
    """Publishes on ``test/seq`` every ``period`` s: stamp = its clock, voltage = a counter."""

    node_name = "source"

    def __init__(self, qos=QOS_RELIABLE, period=1e-3, name="source"):
        self.publishes = (Port("test/seq", MOTOR_COMMAND, qos),)
        self._period = period
        self.node_name = name
        self.k = 0
        self.fired: list[int] = []
        super().__init__()

    @property
    def period(self):
        return self._period

    def on_timer(self, now):
        self.k += 1
        self.fired.append(now)
        return [("test/seq", motor_command(now, float(self.k)))]


class Sink(NodeComponent):
    """Records (its clock at receipt, stamp, counter) of every ``test/seq`` message."""

    def __init__(self, name, qos=QOS_RELIABLE):
        self.node_name = name
        self.subscribes = (Port("test/seq", MOTOR_COMMAND, qos),)
        self.got: list[tuple[int, int, int]] = []
        super().__init__()

    def on_message(self, topic, msg, now):
        v = motor_command_values(msg)
        self.got.append((now, v.stamp_ns, int(v.voltage)))
        return []


def run(spec, seconds=5.0, qos=QOS_RELIABLE, sinks=("sink",), period=1e-3):
    rt = EmbeddedRuntime(transport=load_transport(spec))
    src = rt.add(Source(qos, period))
    ss = [rt.add(Sink(n, qos)) for n in sinks]
    rt.run_until(int(round(seconds * 1e9)))
    return rt, src, ss


def ks_ok(x, cdf):
    """Kolmogorov-Smirnov at alpha = 1e-3 (critical D = 1.949 / sqrt(n), asymptotic)."""
    d = stats.kstest(x, cdf).statistic
    return d, 1.949 / math.sqrt(len(x))


# -- latency -----------------------------------------------------------------------
def test_uniform_latency_of_delivered_messages_matches_the_distribution():
    rt, src, (sink,) = run("seed=1; topic /hubbeam/test/seq latency=uniform(0.3ms,1.5ms) order=any")
    now, stamp, _ = np.array(sink.got).T
    delay = now - stamp
    assert src.k == 5000 and len(delay) >= 4998  # the last one or two may still be in flight
    d, crit = ks_ok(delay, stats.uniform(0.3 * MS, 1.2 * MS).cdf)
    assert d < crit, f"KS D={d:.4f} >= {crit:.4f}: delays are not uniform(0.3, 1.5) ms"
    assert delay.min() >= 0.3 * MS and delay.max() <= 1.5 * MS
    # the runtime's own count agrees with what the subscriber saw
    top = rt.transport_summary()["topics"]["/hubbeam/test/seq"]
    assert top["delivered"] == len(delay) and top["dropped"] == 0
    assert top["delay_us"]["p50"] == pytest.approx(np.median(delay) / US, abs=1e-3)
    # a wrong scale fails the same test: the check has teeth
    d_bad, _ = ks_ok(delay, stats.uniform(0.3 * MS, 1.4 * MS).cdf)
    assert d_bad > crit


def test_lognormal_latency_has_the_configured_median_and_p99():
    rt, _, (sink,) = run("seed=2; topic * latency=lognormal(400us,2ms) order=any", seconds=8.0)
    now, stamp, _ = np.array(sink.got).T
    delay = now - stamp
    sigma = math.log(2e6 / 4e5) / stats.norm.ppf(0.99)  # independent of the code: scipy's quantile
    ref = stats.lognorm(s=sigma, scale=4e5)
    d, crit = ks_ok(delay, ref.cdf)
    assert d < crit, f"KS D={d:.4f} >= {crit:.4f}"
    assert ref.ppf(0.99) == pytest.approx(2e6, rel=1e-9)
    # the empirical 99th percentile: binomial rank bounds at 99.9 %
    n = len(delay)
    lo, hi = stats.binom.interval(0.999, n, 0.99)
    srt = np.sort(delay)
    assert srt[int(lo) - 1] <= 2e6 <= srt[int(hi) - 1]


def test_constant_latency_and_clock_offsets_are_seen_in_stamps_and_receipt_times():
    spec = ("topic * latency=0.5ms; node source offset=3ms; node sink offset=-2ms")
    rt, src, (sink,) = run(spec, seconds=1.0)
    now, stamp, k = np.array(sink.got).T
    # the source stamps with its clock: global k ms plus its 3 ms offset
    assert np.array_equal(stamp, k * MS + 3 * MS)
    # the sink's clock reads global - 2 ms at receipt, 0.5 ms after publication
    assert np.array_equal(now - stamp, np.full(len(k), 500 * US - 2 * MS - 3 * MS))
    assert rt.transport_summary()["nodes"]["source"]["clock_offset_us"] == 3000.0


# -- drops -------------------------------------------------------------------------
def test_drop_rate_is_binomial_and_per_reader():
    rt, src, sinks = run("seed=5; topic * latency=0.1ms drop=0.05", seconds=4.0, sinks=("a", "b", "c"))
    # messages whose fate is known everywhere (the last one may still be in flight)
    n = src.k - (1 if any(s.got and s.got[-1][2] != src.k for s in sinks) else 0)
    lo, hi = stats.binom.interval(0.999, n, 0.05)
    lost_sets = []
    for s in sinks:
        seen = {g[2] for g in s.got if g[2] <= n}
        lost = n - len(seen)
        assert lo <= lost <= hi, f"reader {s.node_name}: {lost} of {n} lost, 99.9 % interval {lo:.0f}..{hi:.0f}"
        lost_sets.append(set(range(1, n + 1)) - seen)
    # losses are per reader: independent readers share about p^2 n losses, not p n
    both = len(lost_sets[0] & lost_sets[1])
    assert both <= stats.binom.ppf(0.999, n, 0.05 ** 2)
    top = rt.transport_summary()["topics"]["/hubbeam/test/seq"]
    assert top["deliveries"] == 3 * src.k
    assert top["delivered"] + top["dropped"] + top["in_flight"] == 3 * src.k


# -- order ------------------------------------------------------------------------
# uniform(0.3, 1.5) ms at a 1 ms period: message k+1 overtakes k when L_k - L_k+1 > 1 ms,
# probability (0.2 / 1.2)^2 / 2 = 1/72 (the triangle of the difference of two uniforms).
P_OVERTAKE = (0.2 / 1.2) ** 2 / 2
SPEC_OVERTAKE = "seed=9; topic * latency=uniform(0.3ms,1.5ms)"


def inversions(seq):
    return int(np.sum(np.diff(seq) < 0))


def test_reliable_topics_keep_order_by_waiting_behind_earlier_messages():
    rt, src, (sink,) = run(SPEC_OVERTAKE, seconds=10.0, qos=QOS_RELIABLE)
    k = np.array([g[2] for g in sink.got])
    assert np.array_equal(k, np.arange(1, len(k) + 1))  # every message, in order
    assert len(k) >= src.k - 2


def test_best_effort_topics_discard_a_message_a_newer_one_overtook():
    rt, src, (sink,) = run(SPEC_OVERTAKE, seconds=10.0, qos=QOS_SENSOR)
    k = np.array([g[2] for g in sink.got])
    assert inversions(k) == 0 and np.all(np.diff(k) > 0)
    top = rt.transport_summary()["topics"]["/hubbeam/test/seq"]
    n = top["deliveries"] - top["in_flight"]
    assert top["stale"] == n - len(k) > 0
    lo, hi = stats.binom.interval(0.999, n, P_OVERTAKE)
    assert lo <= top["stale"] <= hi, f"{top['stale']} stale of {n}; expected {lo:.0f}..{hi:.0f}"


def test_order_any_delivers_as_the_latencies_fall():
    rt, src, (sink,) = run(SPEC_OVERTAKE + " order=any", seconds=10.0, qos=QOS_RELIABLE)
    k = np.array([g[2] for g in sink.got])
    n = len(k)
    lo, hi = stats.binom.interval(0.999, n, P_OVERTAKE)
    assert lo <= inversions(k) <= hi
    assert sorted(k) == list(range(1, n + 1))


# -- timers ---------------------------------------------------------------------------
def test_timer_jitter_is_late_never_early_and_the_schedule_does_not_drift():
    rt, src, (sink,) = run("seed=3; node source jitter=0.2ms", seconds=20.0005)  # the 20000th is due at 20 s
    fired = np.array(src.fired)
    k = np.arange(1, len(fired) + 1)
    late = fired - k * MS  # no offset: the source's clock is the global one
    assert len(fired) == 20000
    assert late.min() >= 0 and late.max() <= 200 * US
    # uniform [0, 0.2 ms]: KS on the lateness, and the 20000th firing still within its period
    d, crit = ks_ok(late, stats.uniform(0, 200 * US).cdf)
    assert d < crit
    assert 0 <= fired[-1] - 20000 * MS <= 200 * US
    node = rt.transport_summary()["nodes"]["source"]
    assert node["timer_firings"] == 20000 and node["skipped_periods"] == 0


def test_a_firing_later_than_a_period_skips_the_missed_periods_as_rcl_does():
    rt, src, _ = run("seed=4; node source jitter=uniform(0ms,2.5ms)", seconds=5.0)
    fired = np.array(src.fired)
    assert np.all(np.diff(fired) > 0)
    due = (fired // MS) * MS  # each firing belongs to the last due time before it
    assert np.all(fired - due < 2.5 * MS)
    node = rt.transport_summary()["nodes"]["source"]
    # every period of the 5 s is either fired or skipped
    assert node["skipped_periods"] > 0
    assert node["timer_firings"] + node["skipped_periods"] >= 4997


# -- seeds -------------------------------------------------------------------------
def test_a_seed_reproduces_a_run_and_another_seed_does_not():
    spec = "topic * latency=lognormal(0.3ms,1ms) drop=0.02; node * jitter=0.2ms offset=1ms"
    runs = [run(f"seed={s}; {spec}", seconds=2.0, qos=QOS_SENSOR, sinks=("a", "b"))[2] for s in (7, 7, 8)]
    got = [[s.got for s in sinks] for sinks in runs]
    assert got[0] == got[1]
    assert got[0] != got[2]


# -- the zero model and the whole graph --------------------------------------------------
def test_zero_model_run_is_bit_identical_to_the_run_without_a_model(tmp_path):
    from hubbeam_ros.runtime.sim import run_sim

    zero = TransportModel.from_spec("seed=3; topic * latency=0ns drop=0; node * offset=0ms jitter=0ms")
    assert zero.is_zero
    res = {}
    for name, tr in (("none", None), ("zero", zero)):
        r = run_sim(seed=2, duration=3.0, initial_angle=0.2, out=tmp_path / name / "bag", transport=tr)
        res[name] = r.summary
    tr_doc = res["zero"].pop("transport")
    for s in res.values():
        for k in ("cpu_s", "realtime_ratio", "bag"):
            s.pop(k)
    assert json.dumps(res["none"], sort_keys=True) == json.dumps(res["zero"], sort_keys=True)
    assert res["none"]["captured_at"] is not None  # the run did something worth comparing
    a = (tmp_path / "none" / "bag" / "bag.mcap").read_bytes()
    b = (tmp_path / "zero" / "bag" / "bag.mcap").read_bytes()
    assert a == b
    assert tr_doc["totals"]["dropped"] == 0 and tr_doc["totals"]["delivered"] == tr_doc["totals"]["deliveries"]


def test_services_and_parameters_work_under_a_transport():
    from hubbeam_ros.nodes import messages as M
    from hubbeam_ros.runtime.sim import build_graph, run_overrides

    rt = EmbeddedRuntime(transport=load_transport("seed=1; topic * latency=uniform(0.3ms,1.5ms) drop=0.01; "
                                                   "node *_driver offset=2ms; node * jitter=0.2ms"))
    build_graph(rt, run_overrides(0, 0.1, None))
    status = []
    rt.tap("pointing/status", lambda m, t: status.append(M.pointing_status_values(m).phase))
    rt.run_until(300 * MS)
    resp = rt.call("supervisor", "stop", M.trigger_request())
    assert resp.success, resp.message
    rt.set_parameters("supervisor", {"status_decimation": 5})
    assert rt.node("supervisor").params["status_decimation"] == 5
    rt.run_until(400 * MS)
    assert status and status[-1] == "idle"
    s = rt.transport_summary()
    assert s["topics"]["/hubbeam/psd"]["dropped"] > 0
    assert s["topics"]["/hubbeam/motor/cmd"]["delay_us"]["p50"] > 300
    with pytest.raises(GraphError, match="replay"):
        rt.inject("psd", None, rt.now)


# -- loading ------------------------------------------------------------------------
def test_yaml_file_and_compact_spec_give_the_same_model(tmp_path):
    f = tmp_path / "tr.yaml"
    f.write_text("""
seed: 4
topics:
  - match: /hubbeam/psd
    latency: {dist: lognormal, median: 0.4ms, p99: 2ms}
    drop: 0.02
    order: stale
  - match: "*"
    latency: uniform(300us, 1.5ms)
    drop: 0.01
nodes:
  - match: "*_driver"
    clock_offset: -3ms
    timer_jitter: 200000
""")
    a = load_transport(f)
    b = load_transport("seed=4; topic /hubbeam/psd latency=lognormal(0.4ms, 2ms) drop=0.02 order=stale; "
                       "topic * latency=uniform(0.3ms,1.5ms) drop=0.01; node *_driver offset=-3ms jitter=0.2ms")
    assert a == b
    assert a.topic_rule("/hubbeam/psd").drop == 0.02 and a.topic_rule("/hubbeam/encoder").drop == 0.01
    assert a.node_rule("psd_driver").timer_jitter == Latency("uniform", 0, 200 * US)
    assert a.node_rule("supervisor") is None
    assert parse_duration("1.5ms") == 1_500_000 and parse_duration(250) == 250 and parse_duration("2s") == 2 * 10**9
    assert parse_latency("1ms") == Latency("constant", MS, MS)


@pytest.mark.parametrize("spec, says", [
    ("topic * latency=uniform(2ms,1ms)", "low <= high"),
    ("topic * drop=1.5", "probability"),
    ("topic * latency=fast", "duration"),
    ("topic * order=sorted", "order must be one of"),
    ("topic * colour=red", "unknown or malformed"),
    ("wire * latency=1ms", "topic PATTERN"),
    ("topic * latency=lognormal(2ms,1ms)", "median < p99"),
    ("seed=x", "integer"),
])
def test_bad_specs_say_what_is_wrong(spec, says):
    with pytest.raises(TransportError, match=says):
        load_transport(spec)


def test_missing_yaml_file_is_named(tmp_path):
    with pytest.raises(TransportError, match="not found"):
        load_transport(tmp_path / "nope.yaml")


def test_sim_cli_refuses_a_bad_transport_before_writing_a_bag(tmp_path, capsys):
    from hubbeam_ros.cli import main

    rc = main(["sim", "--duration", "1", "--quiet", "--out", str(tmp_path / "bag"), "--transport", "topic * drop=2"])
    assert rc == 2
    assert "drop: expected a probability in [0, 1)" in capsys.readouterr().err
    assert not (tmp_path / "bag").exists()


def test_messages_are_recorded_at_publication_time_on_the_publishing_side():
    class Recorder:  # the BagWriter surface the runtime uses
        def __init__(self):
            self.topics, self.rows = {}, []

        def add_topic(self, name, msgtype, qos=None):
            self.topics[name] = msgtype

        def write(self, topic, msg, t):
            self.rows.append((topic, t, motor_command_values(msg).stamp_ns))

    rec = Recorder()
    rt = EmbeddedRuntime(recorder=rec, transport=load_transport("topic * latency=1ms drop=0.5; node source offset=3ms"))
    rt.add(Source())
    sink = rt.add(Sink("sink"))
    rt.run_until(100 * MS)
    t = np.array([r[1] for r in rec.rows])
    assert np.array_equal(t, np.arange(1, 101) * MS)  # every message, lost or not, at its global publication time
    assert all(stamp == tt + 3 * MS for _, tt, stamp in rec.rows)
    assert 20 < len(sink.got) < 80  # half of them lost on the way to the sink, none lost to the recorder
