"""LCM helpers on a real memq:// bus."""
import pytest

import lcmtypes
from mrobot_common import lcmbus


def _state(seq=None):
    m = lcmtypes.robot_state_t()
    m.robot_id = 1
    return m


def test_url_precedence():
    env = {"LCM_DEFAULT_URL": "udpm://239.1.2.3:7000?ttl=0"}
    assert lcmbus.resolve_url("memq://", env) == "memq://"
    assert lcmbus.resolve_url(None, env) == env["LCM_DEFAULT_URL"]
    assert lcmbus.resolve_url(None, {}) == lcmbus.TEAM_URL


def test_recv_buf_added_only_to_udpm():
    assert lcmbus.with_recv_buf("udpm://239.1.1.1:1?ttl=0", 4096) == \
        "udpm://239.1.1.1:1?ttl=0&recv_buf_size=4096"
    assert lcmbus.with_recv_buf("udpm://239.1.1.1:1", 4096) == "udpm://239.1.1.1:1?recv_buf_size=4096"
    assert lcmbus.with_recv_buf("memq://", 4096) == "memq://"
    assert lcmbus.with_recv_buf("udpm://x?recv_buf_size=1", 4096) == "udpm://x?recv_buf_size=1"


def test_bad_url_is_a_clear_oserror():
    with pytest.raises(OSError, match="cannot open LCM"):
        lcmbus.open_lcm("nosuchprovider://")


def test_publish_stamps_seq_and_counts_gaps_and_decode_errors(memq_lcm):
    bus = lcmbus.Bus(memq_lcm)
    got = []
    bus.subscribe("R1_STATE", lambda ch, m: got.append(m.seq), lcmtypes.robot_state_t)
    for _ in range(3):
        bus.publish("R1_STATE", _state())
    bus._pub_seq["R1_STATE"] = 9          # the publisher skips 7 messages
    bus.publish("R1_STATE", _state())
    memq_lcm.publish("R1_STATE", b"\x00garbage")           # malformed
    memq_lcm.publish("R1_STATE", lcmtypes.motion_cmd_t().encode())  # foreign type
    assert bus.drain(0.5) == 6
    assert got == [0, 1, 2, 10]
    st = bus.stats("R1_STATE")
    assert st.received == 4 and st.decode_errors == 2 and st.seq_gaps == 7
    assert "Decode error" in st.last_error or "fingerprint" in st.last_error.lower()


def test_registry_typed_regex_subscription(memq_lcm):
    bus = lcmbus.Bus(memq_lcm)
    got = []
    bus.subscribe("R[0-9]+_.*", lambda ch, m: got.append((ch, type(m).__name__)))
    bus.publish("R2_STATE", _state())
    bus.publish("R2_MOTION_CMD", lcmtypes.motion_cmd_t())
    memq_lcm.publish("R2_UNKNOWN", b"x")
    bus.drain(0.5)
    assert got == [("R2_STATE", "robot_state_t"), ("R2_MOTION_CMD", "motion_cmd_t")]
    assert bus.stats("R2_UNKNOWN").decode_errors == 1


def test_latest_wins(memq_lcm):
    t = [0.0]
    bus = lcmbus.Bus(memq_lcm, clock=lambda: t[0])
    slot = bus.subscribe_latest("R1_MOTION_CMD", lcmtypes.motion_cmd_t)
    for v in (0.1, 0.2, 0.3):
        m = lcmtypes.motion_cmd_t()
        m.v_mps = v
        bus.publish("R1_MOTION_CMD", m)
    t[0] = 5.0
    bus.drain(0.5)
    assert slot.peek().v_mps == 0.3 and slot.superseded == 2 and slot.received_at == 5.0
    assert slot.take().v_mps == 0.3 and slot.take() is None


def test_callback_exception_is_counted_and_propagates(memq_lcm):
    bus = lcmbus.Bus(memq_lcm)

    def bad(ch, m):
        raise RuntimeError("boom")
    bus.subscribe("R1_STATE", bad, lcmtypes.robot_state_t)
    bus.publish("R1_STATE", _state())
    with pytest.raises(RuntimeError):
        bus.drain(0.5)
    assert bus.callback_errors == 1


def test_drain_returns_without_messages(memq_lcm):
    assert lcmbus.Bus(memq_lcm).drain(0.0) == 0


def test_seq_tracker_resets_and_duplicates():
    tr = lcmbus.SeqTracker()
    for s in (5, 6, 6, 2, 3, 10):
        tr.update("X", s)
    st = tr.get("X")
    assert (st.duplicates, st.seq_resets, st.seq_gaps) == (1, 1, 6)
