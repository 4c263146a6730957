"""SampleSync: one acquisition per sample, joined by stamp with a tolerance and a deadline.

The properties checked are those the bench needs (issue: "joins that match
samples by counter or stamp with a tolerance and a deadline, that ride
through a lost message ... and fault only on sustained loss"): readings of
one sample from different publishers join even when their stamps differ by
less than half a period; a lost reading costs exactly one held sample; the
release order is the sample order; a late reading never rewinds the join.
"""

from __future__ import annotations

import numpy as np

from hubbeam_ros.nodes.base import SampleSync

P = 1_000_000  # 1 ms in ns
TOPICS = ("encoder", "strain", "psd")


def test_stamps_within_half_a_period_join_and_every_sample_is_released_once_in_order():
    rng = np.random.default_rng(3)
    sync = SampleSync(TOPICS, P)
    got = []
    for k in range(1, 2001):
        # three publishers whose stamps of one acquisition differ by up to +/-0.4 ms, arriving shuffled
        order = rng.permutation(3)
        for i in order:
            stamp = k * P + int(rng.uniform(-0.4, 0.4) * P)
            got += sync.offer(TOPICS[i], stamp, (k, TOPICS[i]))
    ks = [j.values["encoder"][0] for j in got]
    assert ks == list(range(1, 2001))
    assert all(j.values[t] == (ks[n], t) for n, j in enumerate(got) for t in TOPICS)
    assert sync.complete == 2000 and sync.held == 0 and sync.dropped == 0 and sync.late == 0


def test_a_lost_reading_is_ridden_through_with_its_last_value_and_counted():
    sync = SampleSync(TOPICS, P)
    out = []
    for k in range(1, 11):
        for t in TOPICS:
            if (k, t) == (5, "psd"):
                continue  # lost in transport
            out += sync.offer(t, k * P, k)
    assert [j.stamp // P for j in out] == list(range(1, 11))  # no sample lost, none out of order
    five = out[4]
    assert five.missing == ("psd",) and five.values["psd"] == 4 and five.values["encoder"] == 5
    assert sync.filled["psd"] == 1 and sync.complete == 9


def test_an_incomplete_sample_waits_at_most_the_deadline_and_a_late_reading_is_ignored():
    sync = SampleSync(("a", "b"), P, deadline=2)
    assert sync.offer("a", 1 * P, 1) == [] and sync.offer("b", 1 * P, 1)  # sample 1 complete
    assert sync.offer("a", 2 * P, 2) == []  # b of sample 2 is late
    assert sync.offer("a", 3 * P, 3) == []  # still within the deadline of 2 samples
    out = sync.offer("a", 4 * P, 4)  # 2 samples newer than sample 2: give up on it
    assert [j.stamp // P for j in out] == [2] and out[0].missing == ("b",) and out[0].values["b"] == 1
    assert sync.offer("b", 2 * P, 2) == [] and sync.late == 1  # arrives after release: ignored
    out = sync.offer("b", 3 * P, 3)
    assert [j.stamp // P for j in out] == [3] and out[0].missing == ()


def test_a_topic_never_seen_drops_the_sample_instead_of_inventing_a_value():
    sync = SampleSync(("a", "b"), P)
    for k in range(1, 5):
        assert sync.offer("a", k * P, k) == []
    assert sync.dropped == 2  # samples 1 and 2 given up, nothing to hold for b
    out = sync.offer("b", 3 * P, 3)
    assert [j.stamp // P for j in out] == [3]
