"""mrobot_common.auth in-process: signatures, every rejection reason, freshness on the
receiver's own clock (never comparing two machines' clocks), key files, reload and
roll-over, replay state across a receiver restart, and the key tool."""
from __future__ import annotations

import argparse
import hashlib
import hmac
import json
import os
import stat

import pytest

import lcmtypes
from mrobot_common import auth, keytool
from mrobot_common.daemon import ConfigError, FakeClock

MC = lcmtypes.motion_cmd_t


class Clocks:
    """Sender and receiver clocks that do not agree (the receiver's is 1 h behind)."""

    def __init__(self, sender_offset_s=3600.0):
        self.rx = FakeClock(1_700_000_000.0)
        self.tx = FakeClock(1_700_000_000.0 + sender_offset_s)

    def advance(self, dt):
        self.rx.advance(dt)
        self.tx.advance(dt)


def keyfile(tmp_path, keys=None, active=1, name="team.key"):
    keys = keys or {1: bytes(range(32))}
    path = tmp_path / name
    auth.write_keyring(path, auth.Keyring(path, keys, active))
    return path


def cmd(robot=3, mode=MC.MODE_ACCEL, accel=0.1, utime=1, seq=1):
    m = MC()
    m.utime, m.seq, m.robot_id, m.mode, m.accel_mps2 = utime, seq, robot, mode, accel
    return m


def wire(m):
    """What a receiver gets: the message decoded from its bytes."""
    return MC.decode(m.encode())


@pytest.fixture
def rig(tmp_path):
    c = Clocks()
    path = keyfile(tmp_path)
    signer = auth.Signer("planner@base", auth.KeySource(path, c.tx.monotonic),
                         wall=c.tx.time, mono=c.tx.monotonic)
    ver = auth.Verifier(auth.KeySource(path, c.rx.monotonic), clock=c.rx.monotonic, name="arcosd")
    return c, path, signer, ver


def test_signed_command_is_accepted_and_mac_is_hmac_sha256_over_the_zeroed_message(rig):
    c, path, signer, ver = rig
    m = signer.sign(cmd())
    assert m.auth.key_id == 1 and m.auth.sender_id == "planner@base" and m.auth.counter > 0
    zeroed = wire(m)
    zeroed.auth.mac = bytes(32)
    assert m.auth.mac == hmac.new(bytes(range(32)), zeroed.encode(), hashlib.sha256).digest()
    assert ver.check(wire(m), "R3_MOTION_CMD") is None
    assert ver.counters["accepted"] == 1 and ver.rejected == 0


@pytest.mark.parametrize("field,value", [("accel_mps2", 0.9), ("mode", MC.MODE_VELOCITY),
                                         ("robot_id", 4), ("seq", 99), ("utime", 5)])
def test_altered_command_is_rejected_as_bad_mac(rig, field, value):
    c, path, signer, ver = rig
    m = wire(signer.sign(cmd()))
    setattr(m, field, value)
    assert ver.check(m) == "bad_mac"
    assert ver.counters["bad_mac"] == 1 and ver.counters["accepted"] == 0


def test_altered_auth_fields_are_rejected(rig):
    c, path, signer, ver = rig
    for mutate in (lambda a: setattr(a, "counter", a.counter + 10),
                   lambda a: setattr(a, "sender_id", "console@base"),
                   lambda a: setattr(a, "mac", bytes(32))):
        m = wire(signer.sign(cmd()))
        mutate(m.auth)
        assert ver.check(m) == "bad_mac"
    assert ver.counters["bad_mac"] == 3


def test_forged_with_another_key_of_the_same_id_is_rejected(rig, tmp_path):
    c, path, signer, ver = rig
    rogue_path = keyfile(tmp_path, {1: b"\x55" * 32}, name="rogue.key")
    rogue = auth.Signer("planner@base", auth.KeySource(rogue_path))
    assert ver.check(wire(rogue.sign(cmd()))) == "bad_mac"


def test_unknown_key_unsigned_and_malformed(rig, tmp_path):
    c, path, signer, ver = rig
    other = auth.Signer("x", auth.KeySource(keyfile(tmp_path, {7: b"\x01" * 32}, 7, "k7")))
    assert ver.check(wire(other.sign(cmd()))) == "unknown_key"
    insecure = auth.Signer("planner@base", None)
    assert ver.check(wire(insecure.sign(cmd()))) == "unsigned"
    assert ver.counters == {**ver.counters, "unknown_key": 1, "unsigned": 1, "accepted": 0}


def test_replays_are_rejected_and_a_newer_command_still_accepted(rig):
    c, path, signer, ver = rig
    first = signer.sign(cmd())
    c.advance(0.2)
    second = signer.sign(cmd())
    assert ver.check(wire(first)) is None
    assert ver.check(wire(first)) == "replayed"
    assert ver.check(wire(second)) is None
    assert ver.check(wire(first)) == "replayed"
    assert ver.check(wire(second)) == "replayed"
    c.advance(0.2)
    assert ver.check(wire(signer.sign(cmd()))) is None
    assert ver.counters["accepted"] == 3 and ver.counters["replayed"] == 3


def test_freshness_does_not_compare_the_two_machines_clocks(tmp_path):
    """The issue's case: a base station 1 s behind (or an hour ahead) of the robot.
    Every command is accepted; a restarted sender is accepted at once. A sender a day
    behind is accepted once the receiver's first-contact age allows it (by default a
    first contact is at most 10 s old: see the next test)."""
    for offset, first in ((-1.0, 10.0), (3600.0, 10.0), (-86400.0, 2 * 86400.0)):
        c = Clocks(sender_offset_s=offset)
        path = keyfile(tmp_path)
        ver = auth.Verifier(auth.KeySource(path, c.rx.monotonic), clock=c.rx.monotonic,
                            first_contact_s=first)
        for restart in range(3):
            signer = auth.Signer("planner@base", auth.KeySource(path, c.tx.monotonic),
                                 wall=c.tx.time, mono=c.tx.monotonic)
            for _ in range(20):
                assert ver.check(wire(signer.sign(cmd()))) is None
                c.advance(0.2)
            c.advance(1.5)          # the sender is down for 1.5 s, then restarts
        assert ver.counters["accepted"] == 60 and ver.rejected == 0


def test_first_contact_refuses_an_arbitrarily_old_command(tmp_path):
    """A command withheld for a minute, released to a receiver that has never heard from
    its sender (a fresh receiver, or one that lost its state), is stale; one a second old
    is accepted; the limit is the receiver's --first-contact-age."""
    c = Clocks(sender_offset_s=0.0)
    path = keyfile(tmp_path)
    signer = auth.Signer("planner@base", auth.KeySource(path, c.tx.monotonic),
                         wall=c.tx.time, mono=c.tx.monotonic)
    old = wire(signer.sign(cmd()))
    c.advance(60.0)
    ver = auth.Verifier(auth.KeySource(path, c.rx.monotonic), clock=c.rx.monotonic)
    assert ver.check(old) == "stale" and "first contact" in ver.last_rejection
    recent = wire(signer.sign(cmd()))
    c.advance(1.0)
    assert ver.check(recent) is None
    lax = auth.Verifier(auth.KeySource(path, c.rx.monotonic), clock=c.rx.monotonic,
                        first_contact_s=120.0)
    assert lax.check(old) is None


def test_command_withheld_and_released_late_is_stale_on_the_receivers_clock(rig):
    c, path, signer, ver = rig
    assert ver.check(wire(signer.sign(cmd()))) is None
    c.advance(0.1)
    held = signer.sign(cmd())               # captured by an attacker, delivery withheld
    c.advance(1.4)
    assert ver.check(wire(held)) == "stale"  # 1.4 s later than its counter says
    assert ver.check(wire(signer.sign(cmd()))) is None
    assert ver.counters["stale"] == 1


def test_network_delay_within_the_window_is_accepted(rig):
    c, path, signer, ver = rig
    assert ver.check(wire(signer.sign(cmd()))) is None
    for delay in (0.05, 0.5, 0.9):
        m = signer.sign(cmd())
        c.advance(delay)
        assert ver.check(wire(m)) is None
        c.advance(0.2)


def test_clock_rate_difference_within_the_allowed_drift(tmp_path):
    """Sender clock running 500 ppm slow for 10 minutes of commands: still fresh."""
    c = Clocks()
    path = keyfile(tmp_path)
    ver = auth.Verifier(auth.KeySource(path, c.rx.monotonic), clock=c.rx.monotonic)
    signer = auth.Signer("s", auth.KeySource(path, c.tx.monotonic), wall=c.tx.time,
                         mono=c.tx.monotonic)
    for _ in range(3000):
        assert ver.check(wire(signer.sign(cmd()))) is None
        c.rx.advance(0.2)
        c.tx.advance(0.2 * (1 - 500e-6))


def test_insecure_receiver_accepts_unsigned_and_counts_them(tmp_path):
    clock = FakeClock()
    ver = auth.Verifier(None, insecure=True, clock=clock.monotonic, name="arcosd")
    s = auth.Signer("console@base", None, wall=clock.time, mono=clock.monotonic)
    for _ in range(3):
        assert ver.check(wire(s.sign(cmd()))) is None
        clock.advance(0.1)
    legacy = cmd(utime=clock.utime())        # no counter at all: its utime is the counter
    assert ver.check(wire(legacy)) is None
    assert ver.check(wire(legacy)) == "replayed"
    assert ver.check(wire(cmd(utime=0))) == "malformed"
    st = ver.status(3)
    assert st.mode == st.MODE_INSECURE and st.accepted_unsigned == 4 and st.accepted == 0


def test_verifier_without_keys_must_be_explicitly_insecure():
    with pytest.raises(ValueError):
        auth.Verifier(None)


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660, 0o601])
def test_key_file_readable_by_group_or_world_is_refused_naming_it(tmp_path, mode):
    path = keyfile(tmp_path)
    os.chmod(path, mode)
    with pytest.raises(auth.AuthConfigError) as e:
        auth.load_keyring(path)
    assert str(path) in str(e.value) and f"{mode:04o}" in str(e.value)
    assert "chmod 600" in str(e.value)


@pytest.mark.parametrize("body,where", [
    (b"active = 1\n[keys]\n1 = \"zz\"\n", ":3: keys.1: must be a string of hex digits"),
    (b"active = 1\n[keys]\n1 = \"00ff\"\n", ":3: keys.1: key too short"),
    (b"active = 2\n[keys]\n1 = \"" + b"ab" * 32 + b"\"\n", ":1: active: key 2 is not in [keys]"),
    (b"active = 1\n[keys]\n0 = \"" + b"ab" * 32 + b"\"\n", ":3: keys.0: key id must be"),
    (b"active = 1\n", "keys: needs a [keys] table"),
    (b"activ = 1\n", ":1: activ: unknown field"),
    (b"active = [\n", "TOML syntax error"),
    (b"active = 1\n\xff\xfe[keys]\n", "not UTF-8"),
])
def test_bad_key_file_names_file_line_and_field(tmp_path, body, where):
    path = tmp_path / "k.key"
    path.write_bytes(body)
    os.chmod(path, 0o600)
    with pytest.raises(auth.AuthConfigError) as e:
        auth.load_keyring(path)
    assert str(e.value).startswith(str(path)) and where in str(e.value), str(e.value)


def test_missing_key_file_and_no_choice_are_config_errors(tmp_path):
    ns = argparse.Namespace(key_file=str(tmp_path / "nope.key"), insecure=False)
    with pytest.raises(ConfigError, match="nope.key: key file not found"):
        auth.signer_from_args(ns, "planner@base")
    ns = argparse.Namespace(key_file=None, insecure=False)
    env = os.environ.pop(auth.ENV_KEY_FILE, None)
    try:
        with pytest.raises(ConfigError, match="--insecure"):
            auth.verifier_from_args(ns)
        ns.insecure = True
        assert auth.verifier_from_args(ns).insecure
    finally:
        if env is not None:
            os.environ[auth.ENV_KEY_FILE] = env


def test_key_roll_over_without_restarting_anyone(tmp_path):
    """Two key ids valid during the roll-over; nothing legitimate rejected at any step."""
    clock = FakeClock()
    base, robot = tmp_path / "base.key", tmp_path / "robot.key"
    k1, k2 = b"\x11" * 32, b"\x22" * 32
    for p in (base, robot):
        auth.write_keyring(p, auth.Keyring(p, {1: k1}, 1))
    signer = auth.Signer("planner@base", auth.KeySource(base, clock.monotonic),
                         wall=clock.time, mono=clock.monotonic)
    ks = auth.KeySource(robot, clock.monotonic)
    ver = auth.Verifier(ks, clock=clock.monotonic)
    used = []

    def send(n):
        for _ in range(n):
            m = signer.sign(cmd())
            used.append(m.auth.key_id)
            assert ver.check(wire(m)) is None
            clock.advance(0.2)

    send(10)
    for p in (robot, base):                      # 1. every host gets key 2 (inactive)
        auth.write_keyring(p, auth.Keyring(p, {1: k1, 2: k2}, 1))
    send(10)
    assert list(ver.status(3).key_ids) == [1, 2]
    auth.write_keyring(base, auth.Keyring(base, {1: k1, 2: k2}, 2))   # 2. sign with 2
    send(10)
    for p in (robot, base):                      # 3. retire key 1
        auth.write_keyring(p, auth.Keyring(p, {2: k2}, 2))
    send(10)
    assert ver.counters["accepted"] == 40 and ver.rejected == 0
    assert used[:10] == [1] * 10 and used[-5:] == [2] * 5
    assert ks.reloads == 2 and list(ver.status(3).key_ids) == [2]
    # a command signed with the retired key is now an unknown key
    p1 = keyfile(tmp_path, {1: k1}, 1, "k1.key")
    assert ver.check(wire(auth.Signer("x", auth.KeySource(p1)).sign(cmd()))) == "unknown_key"


def test_broken_key_file_change_keeps_the_previous_keys(tmp_path):
    clock = FakeClock()
    path = keyfile(tmp_path)
    ks = auth.KeySource(path, clock.monotonic)
    ver = auth.Verifier(ks, clock=clock.monotonic)
    signer = auth.Signer("s", auth.KeySource(path, clock.monotonic), wall=clock.time,
                         mono=clock.monotonic)
    path.write_text("active = [\n")              # half-written by hand
    clock.advance(1.5)
    assert ver.check(wire(signer.sign(cmd()))) is None
    os.chmod(path, 0o644)
    clock.advance(1.5)
    assert ver.check(wire(signer.sign(cmd()))) is None
    st = ver.status(3)
    assert ks.errors == 2 and st.key_errors == 2 and str(path) in st.key_error
    assert "0644" in st.key_error


def test_replay_state_survives_a_receiver_restart(tmp_path):
    clock = FakeClock()
    path = keyfile(tmp_path)
    state = tmp_path / "arcosd.auth.json"
    signer = auth.Signer("planner@base", auth.KeySource(path), wall=clock.time,
                         mono=clock.monotonic)
    recorded = []
    ver = auth.Verifier(auth.KeySource(path), clock=clock.monotonic, state_path=state)
    for _ in range(10):
        m = signer.sign(cmd())
        recorded.append(m.encode())
        assert ver.check(wire(m)) is None
        clock.advance(0.2)
    ver.save_state(force=True)
    assert ver.read_state()["last_counter"]["planner@base"] > 0
    # the receiver restarts (new process, new monotonic clock): old commands stay dead
    clock2 = FakeClock()
    ver2 = auth.Verifier(auth.KeySource(path), clock=clock2.monotonic, state_path=state)
    assert all(ver2.check(MC.decode(b)) == "replayed" for b in recorded)
    assert ver2.check(wire(signer.sign(cmd()))) is None
    # without the state file a restarted receiver would take the first replay
    ver3 = auth.Verifier(auth.KeySource(path), clock=clock2.monotonic)
    assert ver3.check(MC.decode(recorded[0])) is None


def test_sender_table_is_bounded(rig):
    c, path, signer, ver = rig
    for i in range(200):
        s = auth.Signer(f"s{i}", auth.KeySource(path, c.tx.monotonic), wall=c.tx.time,
                        mono=c.tx.monotonic)
        assert ver.check(wire(s.sign(cmd()))) is None
        c.advance(0.01)
    assert ver.status(3).senders == ver.max_senders


def test_signer_publish_signs_what_goes_on_the_wire(rig):
    import lcm
    from mrobot_common.lcmbus import Bus
    c, path, signer, ver = rig
    lc = lcm.LCM("memq://")
    bus = Bus(lc, c.tx.monotonic, c.tx.utime)
    got = []
    bus.subscribe("R3_MOTION_CMD", lambda ch, m: got.append((ch, m)), MC)
    for _ in range(3):
        signer.publish(bus, "R3_MOTION_CMD", cmd(utime=0))
        bus.drain(0.05)
    assert [m.seq for _, m in got] == [0, 1, 2] and all(m.utime > 0 for _, m in got)
    assert [ver.check(m, ch) for ch, m in got] == [None] * 3


def test_status_message_round_trips(rig):
    c, path, signer, ver = rig
    ver.check(wire(signer.sign(cmd())))
    ver.check(wire(auth.Signer("x", None).sign(cmd())))
    st = lcmtypes.auth_status_t.decode(ver.status(3, 123).encode())
    assert (st.robot_id, st.receiver, st.mode, st.accepted, st.unsigned_rejected) == \
        (3, "arcosd", st.MODE_VERIFY, 1, 1)
    assert st.key_file == str(path) and list(st.key_ids) == [1]
    assert "unsigned" in st.last_rejection and "x" in st.last_rejection


def test_keytool_new_add_activate_retire_list(tmp_path, capsys):
    path = tmp_path / "team.key"
    assert keytool.main(["new", str(path)]) == 0
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert keytool.main(["add", str(path)]) == 0
    assert keytool.main(["retire", str(path), "1"]) == 2          # active: refused
    assert keytool.main(["activate", str(path), "2"]) == 0
    assert keytool.main(["retire", str(path), "1"]) == 0
    assert keytool.main(["new", str(path)]) == 2                  # exists
    capsys.readouterr()
    assert keytool.main(["list", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["active"] == 2 and [k["id"] for k in out["keys"]] == [2]
    ring = auth.load_keyring(path)
    assert len(ring.keys[2]) == 32 and ring.keys[2].hex() not in json.dumps(out)
    os.chmod(path, 0o644)
    assert keytool.main(["list", str(path)]) == 2
    assert "chmod 600" in capsys.readouterr().err
