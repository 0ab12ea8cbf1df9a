"""Contract: every log and param name that cfclient 2026.8.1 and cflib's helpers request is
in the TOCs ``nanoflie serve`` serves (no GUI needed).

``tests/data/cfclient_names.json`` lists the names with where each comes from (paths inside
the cfclient wheel and cflib); ``needed: always`` ones are requested on a bare CF2.1, the
``deck`` ones only when a deck is attached. The ``cf2`` vehicle must serve every ``always``
name with its kind; the ``cf1_2014`` vehicle keeps its thesis-era TOC but must carry the
``deck`` flags cfclient reads on connect (without them cfclient's param callback raises
``KeyError: 'deck'`` and every later param request hangs).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.system

NAMES = json.loads((Path(__file__).parent.parent / "data" / "cfclient_names.json").read_text())


def served_names(scenario: str) -> tuple[set[tuple[str, str]], object]:
    from nanoflie.scenario import load_scenario
    from nanoflie.serve.server import SimServer

    srv = SimServer(load_scenario(scenario), port=0)  # built, not started: no sockets
    svc = srv.peer.service
    names = {("log", e.full_name) for e in svc.log_toc.entries}
    names |= {("param", e.full_name) for e in svc.param_toc.entries}
    return names, srv


def test_the_list_is_sourced():
    entries = NAMES["names"]
    assert len(entries) > 90 and NAMES["cfclient"] == "2026.8.1"
    for e in entries:
        assert e["kind"] in ("log", "param") and e["needed"] in ("always", "deck"), e
        assert e["sources"] and all(s.startswith(("cfclient/", "cflib/")) for s in e["sources"])
        assert e["needed"] == "always" or e.get("why"), e


def test_cf2_serves_every_name_cfclient_requests():
    from nanoflie.crtp.cf2_bridge import find_stack

    served, srv = served_names("serve_cf2")
    if find_stack(srv.vehicle) is None:
        pytest.skip("the cf2 vehicle has no onboard Cf2Stack: the current firmware's runtime "
                    "is not in this tree")
    missing = [(e["kind"], e["name"], e["sources"][0]) for e in NAMES["names"]
               if e["needed"] == "always" and (e["kind"], e["name"]) not in served]
    assert missing == []
    svc = srv.peer.service
    mask = svc.param_toc.index_of("hlCommander.groupmask")
    assert mask is not None  # the high-level commander's group mask is a param
    persistent = [e.full_name for e in svc.param_toc.entries if e.persistent]
    assert "pm.lowVoltage" in persistent and "deck.bcFlow2" not in persistent
    assert all(e.read_only for e in svc.param_toc.entries if e.group == "deck")


def test_cf1_carries_the_deck_flags_cfclient_reads():
    served, _ = served_names("hover_mocap")
    decks = [e["name"] for e in NAMES["names"] if e["name"].startswith("deck.")]
    assert decks and all(("param", name) in served for name in decks)
    assert ("log", "stabilizer.roll") in served and ("param", "pid_rate.roll_kp") in served
