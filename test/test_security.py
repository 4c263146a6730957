"""The SROS2 policy (hubbeam_ros/security.py): only the supervisor's processes may publish motor/cmd.

Checked here without ROS: the policy's structure against the graph's own ports, and that the shipped
config/sros2/policy.xml is the generated one. Under DDS security on the real core: test_sros2_real.py.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from hubbeam_ros.nodes.graph import GRAPH, component_class
from hubbeam_ros.security import MOTOR_WRITERS, enclaves, policy_xml

ROOT = Path(__file__).resolve().parents[1]


def _publish_lists(xml: str) -> dict[str, set[str]]:
    out = {}
    for enc in ET.fromstring(xml.split("\n", 1)[1]).iter("enclave"):
        pubs = set()
        for topics in enc.iter("topics"):
            if topics.get("publish") == "ALLOW":
                pubs |= {t.text for t in topics.iter("topic")}
            assert topics.get("publish") != "DENY"  # Cyclone DDS would refuse the topic to subscribers too
        out[enc.get("path")] = pubs
    return out


@pytest.mark.parametrize("ns", ["/hubbeam", "/bench1/hubbeam"])
def test_only_the_supervisor_and_its_host_may_publish_motor_cmd(ns):
    pubs = _publish_lists(policy_xml(ns))
    assert sorted(pubs) == sorted(enclaves())
    writers = {path.rsplit("/", 1)[1] for path, topics in pubs.items() if f"{ns}/motor/cmd" in topics}
    assert writers == set(MOTOR_WRITERS) == {"supervisor", "rig_host"}
    # no wildcard that would let motor/cmd through another enclave's publish list
    assert not any("*" in t or "?" in t for topics in pubs.values() for t in topics)
    # every node may publish what it publishes (else the graph would not run under the policy)
    for n in GRAPH:
        own = {p.topic if p.topic.startswith("/") else f"{ns}/{p.topic}" for p in component_class(n).publishes}
        assert own <= pubs[f"/hubbeam/{n.name}"], n.name
        assert own <= pubs["/hubbeam/rig_host"]


def test_the_shipped_policy_is_the_generated_one():
    assert (ROOT / "config" / "sros2" / "policy.xml").read_text() == policy_xml("/hubbeam"), \
        "regenerate it: hubbeam security-policy --out config/sros2/policy.xml"


def test_a_namespace_that_is_not_plain_is_refused():
    for bad in ("/", "/hub*", "a b"):
        with pytest.raises(ValueError, match="namespace"):
            policy_xml(bad)
