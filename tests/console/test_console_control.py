"""The control model: one holder per resource, watchers refused, dead-man on a
closed page or a missing heartbeat, no action on a voluntary release."""
import pytest

from host.console.control import ControlArbiter
from mrobot_common.daemon import FakeClock


@pytest.fixture
def arb():
    clock = FakeClock()
    a = ControlArbiter(clock, timeout_s=1.0)
    a.lost = []
    a.add_resource("team", lambda r, c, why: a.lost.append((r, c, why)))
    a.add_resource("scanner:R3", lambda r, c, why: a.lost.append((r, c, why)))
    a.clock_ = clock
    for cid in ("a", "b"):
        a.connect(cid)
    return a


def test_one_holder_others_watch(arb):
    assert arb.request("a", "team") == (True, "a")
    assert arb.request("b", "team") == (False, "a")
    assert arb.may_command("a", "team") and not arb.may_command("b", "team")
    assert arb.refused == 1
    # resources are independent: b may hold the scanner while a holds the team
    assert arb.request("b", "scanner:R3") == (True, "b")
    assert not arb.may_command("a", "scanner:R3")


def test_voluntary_release_runs_no_action_and_frees_the_resource(arb):
    arb.request("a", "team")
    assert not arb.release("b", "team")           # not b's to release
    assert arb.release("a", "team")
    assert arb.lost == [] and arb.holder("team") is None
    assert arb.request("b", "team") == (True, "b")


def test_closed_page_fires_the_dead_man_for_everything_it_held(arb):
    arb.request("a", "team")
    arb.request("a", "scanner:R3")
    assert arb.disconnect("a") == ["scanner:R3", "team"]
    assert sorted(r for r, _, _ in arb.lost) == ["scanner:R3", "team"]
    assert all(c == "a" and "closed" in why for _, c, why in arb.lost)
    assert arb.holder("team") is None
    assert arb.disconnect("a") == []              # twice: nothing more


def test_heartbeat_keeps_control_silence_loses_it(arb):
    arb.request("a", "team")
    for _ in range(20):                           # 2 s of heartbeats every 0.1 s
        arb.clock_.advance(0.1)
        arb.heartbeat("a")
        assert arb.check() == []
    arb.clock_.advance(0.99)
    assert arb.check() == []                      # within the timeout
    arb.clock_.advance(0.02)
    assert arb.check() == [("team", "a")]
    assert arb.lost[0][0] == "team" and "heartbeat" in arb.lost[0][2]
    assert arb.holder("team") is None
    assert arb.check() == []                      # fired once
    # the page comes back: it is a watcher now and must ask again
    arb.heartbeat("a")
    assert not arb.may_command("a", "team")
    assert arb.request("b", "team") == (True, "b")


def test_silent_watchers_lose_nothing(arb):
    arb.request("a", "team")
    arb.clock_.advance(5.0)
    arb.heartbeat("a")
    assert arb.check() == []                      # b never sent a heartbeat: no action
    assert arb.lost == []


def test_unknown_resource_and_client_are_errors(arb):
    with pytest.raises(KeyError):
        arb.request("a", "kitchen")
    with pytest.raises(KeyError):
        arb.request("zz", "team")
    with pytest.raises(ValueError):
        ControlArbiter(FakeClock(), timeout_s=0)
