"""Per-role Ed25519 keys in-process: a sender id bound to the key that signs it, the
receivers' per-channel allow-lists, roll-over of a role's key, trust and role key files,
the key tool's team commands, and replay state written on every accepted command."""
from __future__ import annotations

import argparse
import json
import os

import pytest

import lcmtypes
from mrobot_common import auth, keytool, replay_state, roles
from mrobot_common.daemon import ConfigError, FakeClock

MC = lcmtypes.motion_cmd_t
ROBOTS = [3, 5]


@pytest.fixture
def team(tmp_path):
    """Every role's key and the trust file, as `keytool team` makes them."""
    trust = roles.make_team_keys(tmp_path / "keys", ROBOTS)
    return tmp_path / "keys", trust


def signer(key_dir, sender, clock, default="x@y"):
    return auth.Signer(default, auth.KeySource(roles.key_path(key_dir, sender), clock.monotonic),
                       wall=clock.time, mono=clock.monotonic)


def arcosd(trust, clock, robot=3, **kw):
    """Robot ``robot``'s arcosd: only the trust file, and the team's default allow-lists."""
    allow = {ch: frozenset(ids) for ch, ids in roles.allow_for(robot).items()}
    return auth.Verifier(None, clock=clock.monotonic, name="arcosd", allow=allow,
                         trust=auth.KeySource(trust, clock.monotonic, loader=auth.load_trust), **kw)


def cmd(robot=3):
    m = MC()
    m.utime, m.seq, m.robot_id, m.mode, m.v_mps = 1, 1, robot, MC.MODE_VELOCITY, 0.2
    return m


def wire(m):
    return MC.decode(m.encode())


def test_role_signed_command_is_accepted_and_the_sender_id_is_plain_after_check(team):
    keys, trust = team
    c = FakeClock()
    s = signer(keys, "planner@base", c, default="planner@somehost")
    assert s.sender_id == "planner@base"            # the key file names the sender
    m = wire(s.sign(cmd()))
    assert m.auth.key_id < 0 and m.auth.sender_id.startswith("planner@base#")
    assert len(m.auth.sender_id) == len("planner@base#") + 43 and len(m.auth.mac) == 32
    v = arcosd(trust, c)
    assert v.check(m, "R3_MOTION_CMD") is None
    assert m.auth.sender_id == "planner@base" and v.counters["accepted"] == 1


@pytest.mark.parametrize("change", [
    lambda m: setattr(m, "v_mps", 0.9),
    lambda m: setattr(m.auth, "counter", m.auth.counter + 1),
    lambda m: setattr(m.auth, "mac", bytes(32)),
    # another canonical last character (it carries 4 bits: A, E, I, ...; never the same one)
    lambda m: setattr(m.auth, "sender_id", m.auth.sender_id[:-1]
                      + ("E" if m.auth.sender_id.endswith("A") else "A")),
    lambda m: setattr(m.auth, "sender_id", "planner@base"),          # signature removed
    lambda m: setattr(m.auth, "sender_id", m.auth.sender_id[:-1] + "!"),   # not base64url
    lambda m: setattr(m.auth, "sender_id", m.auth.sender_id[:-1]
                      + chr(ord(m.auth.sender_id[-1]) ^ 1)),   # other spelling / other bytes
])
def test_altered_role_signed_command_is_bad_mac(team, change):
    keys, trust = team
    c = FakeClock()
    m = wire(signer(keys, "planner@base", c).sign(cmd()))
    change(m)
    v = arcosd(trust, c)
    assert v.check(m, "R3_MOTION_CMD") == "bad_mac" and v.counters["bad_mac"] == 1


def test_a_forged_sender_id_signed_with_another_roles_key_is_rejected(team, tmp_path):
    """Robot 5's laptop holds rmmt_daq@robot5's key: it signs a command claiming to be
    planner@base (validly, with its own key) -- rejected as wrong_key, counted."""
    keys, trust = team
    c = FakeClock()
    ring = auth.load_keyring(roles.key_path(keys, "rmmt_daq@robot5"))
    forged_path = tmp_path / "forged.key"
    auth.write_keyring(forged_path, ring)
    forger = auth.Signer("planner@base", auth.KeySource(forged_path), wall=c.time,
                         mono=c.monotonic)
    forger.sender_id = "planner@base"                # the claim, signed with robot 5's key
    m = wire(forger.sign(cmd()))
    v = arcosd(trust, c)
    assert v.check(m, "R3_MOTION_CMD") == "wrong_key"
    assert v.counters["wrong_key"] == 1 and v.counters["accepted"] == 0
    assert "signed with the key of rmmt_daq@robot5" in v.last_rejection
    st = v.status(3)
    assert "wrong_key=1" in st.last_rejection and st.accepted == 0
    # and the team HMAC key is no way around it: a receiver with only a trust file
    hm = tmp_path / "team.key"
    auth.write_keyring(hm, auth.Keyring(hm, {1: os.urandom(32)}, 1))
    m2 = wire(auth.Signer("planner@base", auth.KeySource(hm), wall=c.time,
                          mono=c.monotonic).sign(cmd()))
    assert v.check(m2, "R3_MOTION_CMD") == "unknown_key"


def test_robot_to_robot_motion_is_not_allowed(team):
    """Robot 5's own rmmt_daq, correctly signed as itself, commanding robot 3."""
    keys, trust = team
    c = FakeClock()
    v3, v5 = arcosd(trust, c, 3), arcosd(trust, c, 5)
    s = signer(keys, "rmmt_daq@robot5", c)
    assert v3.check(wire(s.sign(cmd(3))), "R3_MOTION_CMD") == "not_allowed"
    assert "rmmt_daq@robot5" in v3.last_rejection and v3.counters["not_allowed"] == 1
    assert v5.check(wire(s.sign(cmd(5))), "R5_MOTION_CMD") is None
    # every role the allow-list names is accepted on robot 3, on its channel only
    for sender in roles.allow_for(3)["R3_MOTION_CMD"]:
        assert v3.check(wire(signer(keys, sender, c).sign(cmd(3))), "R3_MOTION_CMD") is None
    assert v3.check(wire(signer(keys, "planner@base", c).sign(cmd(3))),
                    "R3_CALIB_WRITE") == "not_allowed"
    assert v3.check(wire(signer(keys, "planner@base", c).sign(cmd(3))),
                    "R3_SOMETHING_ELSE") == "not_allowed"   # no list: nobody
    assert "no allow-list" in v3.last_rejection


def test_role_key_roll_over_without_restarting_anyone(team):
    """add (a new key in the role's file), trust (its public key to every receiver),
    activate, then untrust and retire the old one: nothing legitimate is rejected."""
    keys, trust = team
    c = FakeClock()
    pfile = roles.key_path(keys, "planner@base")
    s = auth.Signer("planner@base", auth.KeySource(pfile, c.monotonic), wall=c.time,
                    mono=c.monotonic)
    v = arcosd(trust, c)
    old = s.keys.current().active

    def step(*argv):
        assert keytool.main([*argv]) == 0
        c.advance(1.1)                       # both re-read their files within a second
        for _ in range(3):
            assert v.check(wire(s.sign(cmd())), "R3_MOTION_CMD") is None
            c.advance(0.1)

    step("add", str(pfile))
    new = (set(auth.load_keyring(pfile).keys) - {old}).pop()
    step("trust", str(trust), str(pfile))
    step("activate", str(pfile), str(new))
    assert wire(s.sign(cmd())).auth.key_id == new
    c.advance(0.1)
    step("untrust", str(trust), str(old))
    step("retire", str(pfile), str(old))
    assert v.rejected == 0 and v.counters["accepted"] == 15
    assert v.trust.reloads == 2 and s.keys.reloads == 3
    assert old not in auth.load_trust(trust).keys


def test_a_command_signed_with_a_retired_key_is_unknown(team):
    keys, trust = team
    c = FakeClock()
    pfile = roles.key_path(keys, "planner@base")
    m = wire(signer(keys, "planner@base", c).sign(cmd()))
    keytool.main(["untrust", str(trust), str(m.auth.key_id)])
    v = arcosd(trust, c)
    assert v.check(m, "R3_MOTION_CMD") == "unknown_key"
    assert pfile.exists()


def test_trust_file_writable_by_others_or_wrong_is_refused_naming_it(team, tmp_path):
    keys, trust = team
    os.chmod(trust, 0o664)
    with pytest.raises(auth.AuthConfigError, match=r"trust.toml: trust file is writable by "
                                                   r"group or others \(mode 0664\)"):
        auth.load_trust(trust)
    os.chmod(trust, 0o644)
    auth.load_trust(trust)                   # public: readable by all is fine
    bad = tmp_path / "bad.toml"
    text = trust.read_text()
    kid = next(iter(auth.load_trust(trust).keys))
    bad.write_text(text.replace(str(kid), str(kid - 1), 1))
    with pytest.raises(auth.AuthConfigError, match=r"bad.toml:\d+: keys.-\d+: the id does not "
                                                   r"belong to this public key"):
        auth.load_trust(bad)
    bad.write_text('[keys]\n-5 = { sender = "planner@base", public = "12" }\n')
    with pytest.raises(auth.AuthConfigError, match="public: must be 64 hex digits"):
        auth.load_trust(bad)
    role = tmp_path / "role.key"
    role.write_text('sender = "planner@base"\nactive = 3\n[keys]\n3 = "' + "00" * 32 + '"\n')
    os.chmod(role, 0o600)
    with pytest.raises(auth.AuthConfigError, match=r"role.key:4: keys.3: an Ed25519 key id must "
                                                   r"be an integer"):
        auth.load_keyring(role)


def _args(**kw):
    a = dict(key_file=None, insecure=False, trust_file=None, allow=None, auth_state=None,
             cmd_freshness=1.0, first_contact_age=10.0)
    a.update(kw)
    return argparse.Namespace(**a)


def test_verifier_from_args_role_key_trust_file_and_allow(team, monkeypatch):
    """rmmt_daq: --key-file is its own role key (it signs), --trust-file verifies."""
    keys, trust = team
    monkeypatch.delenv(auth.ENV_KEY_FILE, raising=False)
    monkeypatch.delenv(auth.ENV_TRUST_FILE, raising=False)
    own = str(roles.key_path(keys, "rmmt_daq@robot3"))
    with pytest.raises(ConfigError, match="a role key .* signs; to verify commands give the "
                                          "team's --trust-file"):
        auth.verifier_from_args(_args(key_file=own))
    allow = roles.allow_args(3)[1::2]
    v = auth.verifier_from_args(_args(key_file=own, trust_file=str(trust), allow=allow))
    assert v.keys is None and v.trust is not None
    assert v.allow["R3_MOTION_CMD"] == frozenset(roles.allow_for(3)["R3_MOTION_CMD"])
    v = auth.verifier_from_args(_args(trust_file=str(trust)))      # arcosd: public keys only
    assert v.keys is None and v.status(3).n_keys == len(roles.team_senders(ROBOTS))
    with pytest.raises(ConfigError, match="--allow 'R3_MOTION_CMD': expected CHANNEL=SENDER"):
        auth.verifier_from_args(_args(trust_file=str(trust), allow=["R3_MOTION_CMD"]))
    s = auth.signer_from_args(_args(key_file=own), "rmmt_daq@robot3")
    assert s.sender_id == "rmmt_daq@robot3" and s.keys.current().ed25519


def test_keytool_team_trust_untrust_list(tmp_path, capsys):
    d = tmp_path / "team"
    assert keytool.main(["team", str(d), "--robots", "0-2"]) == 0
    senders = roles.team_senders([0, 1, 2])
    for s in senders:
        p = roles.key_path(d, s)
        assert oct(os.stat(p).st_mode & 0o777) == "0o600"
        assert auth.load_keyring(p).sender == s
    assert oct(os.stat(d / "trust.toml").st_mode & 0o777) == "0o644"
    capsys.readouterr()
    assert keytool.main(["list", str(d / "trust.toml"), "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)["trust"]
    assert sorted(r["sender"] for r in listed) == sorted(senders)
    seeds = "".join(roles.key_path(d, s).read_text() for s in senders)
    assert all(r["fingerprint"] not in seeds for r in listed)
    assert keytool.main(["team", str(d), "--robots", "0-2"]) == 2       # no overwrite
    assert keytool.main(["new", str(tmp_path / "c.key"), "--sender", "console@lab"]) == 0
    capsys.readouterr()
    assert keytool.main(["list", str(tmp_path / "c.key"), "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert listed["sender"] == "console@lab" and listed["keys"][0]["active"]
    assert keytool.main(["new", str(tmp_path / "d.key"), "--sender", "bad id"]) == 2
    assert keytool.main(["trust", str(d / "trust.toml"), str(tmp_path / "c.key")]) == 0
    assert "console@lab" in {e.sender for e in auth.load_trust(d / "trust.toml").keys.values()}
    hm = tmp_path / "team.key"
    keytool.main(["new", str(hm)])
    assert keytool.main(["trust", str(d / "trust.toml"), str(hm)]) == 2  # a secret, never


def test_state_file_survives_a_torn_write_and_reads_the_old_format(tmp_path):
    """A write cut short (a kill -9 inside pwrite) leaves the other slot: the loader takes
    the newest intact copy. A state file of the older one-document format still loads."""
    p = tmp_path / "s.auth.json"
    f = replay_state.StateFile(p)
    f.write({"last_counter": {"a": 1}})
    f.write({"last_counter": {"a": 2}})
    assert replay_state.StateFile(p).load()["last_counter"] == {"a": 2}
    raw = bytearray(p.read_bytes())
    raw[replay_state.SLOT + 5] ^= 0xFF          # the newest copy (slot 1) torn
    p.write_bytes(bytes(raw))
    assert replay_state.StateFile(p).load()["last_counter"] == {"a": 1}
    g = replay_state.StateFile(p)
    g.load()
    g.write({"last_counter": {"a": 3}})        # goes to the torn slot, not over the good one
    assert replay_state.StateFile(p).load()["last_counter"] == {"a": 3}
    old = tmp_path / "old.auth.json"
    old.write_text(json.dumps({"last_counter": {"planner@base": 42}}))
    c = FakeClock()
    v = auth.Verifier(auth.KeySource(_hmac_key(tmp_path)), clock=c.monotonic, state_path=old)
    assert v._senders["planner@base"].last == 42


def _hmac_key(tmp_path):
    hm = tmp_path / "team.key"
    auth.write_keyring(hm, auth.Keyring(hm, {1: os.urandom(32)}, 1))
    return hm


def test_replay_state_is_written_on_every_accept_not_once_a_second(team, tmp_path):
    """A receiver killed right after accepting (no save_state call at all): its successor
    rejects every command already accepted, and one withheld before the kill is stale
    (the learned offset survives), while the live sender goes on at once."""
    keys, trust = team
    c = FakeClock()
    state = tmp_path / "arcosd_r3.auth.json"
    s = signer(keys, "planner@base", c)
    v = arcosd(trust, c, state_path=state)
    sent = []
    for _ in range(10):
        m = s.sign(cmd())
        sent.append(m.encode())
        assert v.check(MC.decode(m.encode()), "R3_MOTION_CMD") is None
        c.advance(0.1)
    withheld = s.sign(cmd()).encode()         # signed after the last accepted one
    assert oct(os.stat(state).st_mode & 0o777) == "0o600"
    del v                                     # kill -9: nothing else written
    c.advance(3.0)
    v2 = arcosd(trust, c, state_path=state)
    assert [v2.check(MC.decode(b), "R3_MOTION_CMD") for b in sent] == ["replayed"] * 10
    assert v2.check(MC.decode(withheld), "R3_MOTION_CMD") == "stale"
    assert v2.check(wire(s.sign(cmd())), "R3_MOTION_CMD") is None
    # another boot: the offsets are on the old boot's monotonic clock, so they are
    # dropped; the counters stay (nothing accepted twice), and first contact rules apply
    f = replay_state.StateFile(state)
    data = f.load()
    data["boot_id"] = "another-boot"
    f.write(data)
    f.close()
    v3 = arcosd(trust, c, state_path=state)
    assert v3.check(MC.decode(sent[-1]), "R3_MOTION_CMD") == "replayed"
    assert v3._senders["planner@base"].offset_us is None


def test_rmmt_operator_commands_accept_the_base_roles_only(team):
    """rmmt_daq's R<id>_RMMT_CMD list: the console, the autonomous scan, the send tool;
    another robot's rmmt_daq and the planner are not allowed. The command's own seq is
    signed as it is (sign, not publish) and the sender id is plain after check."""
    keys, trust = team
    c = FakeClock()
    allow = {ch: frozenset(ids) for ch, ids in roles.allow_for(3).items()}
    v = auth.Verifier(None, clock=c.monotonic, allow=allow, name="rmmt_daq",
                      trust=auth.KeySource(trust, c.monotonic, loader=auth.load_trust))
    R = lcmtypes.rmmt_cmd_t

    def op(sender, seq):
        m = R()
        m.utime, m.seq, m.robot_id = 1, seq, 3
        return R.decode(signer(keys, sender, c).sign(m).encode())

    for i, sender in enumerate(("console@base", "rmmt-scan@base", "operator@cli")):
        m = op(sender, i + 1)
        assert v.check(m, "R3_RMMT_CMD") is None and m.auth.sender_id == sender and m.seq == i + 1
    assert v.check(op("rmmt_daq@robot5", 9), "R3_RMMT_CMD") == "not_allowed"
    assert v.check(op("planner@base", 10), "R3_RMMT_CMD") == "not_allowed"
    assert v.counters["accepted"] == 3 and v.counters["not_allowed"] == 2


TEAM_HEAD = '[team]\nname = "t"\nlog_dir = "{out}"\n[base]\ndaemons = ["planner"]\n'
TEAM_ROBOT = ('[[robot]]\nid = 2\nmodel = "p3dx"\ndaemons = ["arcosd"]\n'
              'links = { arcos = "/dev/ttyUSB0" }\n')


def _team(tmp_path, auth_text):
    p = tmp_path / "team.toml"
    p.write_text(TEAM_HEAD.format(out=tmp_path / "out") + auth_text + TEAM_ROBOT)
    return p


@pytest.mark.parametrize("auth_text, where", [
    ('[auth]\nroles = true\ntrust_file = "/k/trust.toml"\n', r"team.toml:7: auth.key_dir: roles = true needs key_dir"),
    ('[auth]\nroles = true\nkey_file = "/k/team.key"\nephemeral = false\n', r"auth.key_file: roles = true signs with a key per role"),
    ('[auth]\nkey_dir = "/k"\nkey_file = "/k/team.key"\n', r"auth.key_dir: only with roles = true"),
    ('[auth]\nroles = "yes"\n', r"auth.roles: must be true or false"),
    ('[auth]\nroles = true\nephemeral = true\n[auth.allow]\n"R{id}_MOTION_CMD" = "planner@base"\n',
     r"auth.allow.R\{id\}_MOTION_CMD: must be a list of sender ids"),
])
def test_team_file_auth_errors_name_the_field(tmp_path, auth_text, where):
    from mrobot_launch import team as team_mod
    from mrobot_launch.table import DAEMONS
    with pytest.raises(ConfigError, match=where):
        team_mod.load(_team(tmp_path, auth_text), known_daemons=DAEMONS)


def test_launcher_passes_each_daemon_its_role_key_trust_file_and_allow_lists(tmp_path):
    from mrobot_launch import team as team_mod
    from mrobot_launch.__main__ import plan
    from mrobot_launch.table import DAEMONS
    p = _team(tmp_path, '[auth]\nroles = true\nkey_dir = "/k"\ntrust_file = "/k/trust.toml"\n'
                        '[auth.allow]\n"R{id}_MOTION_CMD" = ["planner@base", "console@base"]\n')
    t = team_mod.load(p, known_daemons=DAEMONS)
    specs = {s.name: s.argv for s in plan(t, "all", "memq://", tmp_path / "out")}
    a, pl = specs["arcosd@r2"], specs["planner"]
    assert a[a.index("--trust-file") + 1] == "/k/trust.toml" and "--key-file" not in a
    allows = [a[i + 1] for i, x in enumerate(a) if x == "--allow"]
    assert "R2_MOTION_CMD=planner@base,console@base" in allows           # the team's list
    assert "R2_CALIB_WRITE=calibrate@robot2,motion_test@robot2" in allows  # the default
    assert pl[pl.index("--key-file") + 1] == "/k/planner@base.key" and "--trust-file" not in pl
