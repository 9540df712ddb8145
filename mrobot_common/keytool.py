"""``python -m mrobot_common.keytool``: create and rotate command-signing key files.

    new FILE              a key file with one fresh key (id 1), active
    new FILE --sender ID  a role's own Ed25519 key file (signs as ID; negative key ids)
    add FILE [--id N]     add a fresh key (not active yet): receivers accept it at once
                          (a role key: once its public key is in the trust file)
    activate FILE ID      senders sign with key ID from now on
    retire FILE ID        remove key ID (not the active one)
    list FILE [--json]    key ids, fingerprints and the active id (never the secrets);
                          of a trust file: key ids, sender ids, fingerprints
    trust TRUST KEYFILE.. put the public keys of role key files into a trust file
    untrust TRUST ID      remove a public key from a trust file
    team DIR --robots IDS every role's key (DIR/<sender>.key) and DIR/trust.toml

Every write is atomic with mode 0600; running daemons pick the change up within a
second. A roll-over without stopping the team: ``add`` on one host and copy the file to
every host; ``activate`` the new id on every host; ``retire`` the old id everywhere
(docs/safety.md).
"""
from __future__ import annotations

import argparse
import json
import secrets
import sys
import tomllib
from pathlib import Path

from mrobot_common import auth, roles
from mrobot_common.cliargs import int_range
from mrobot_common.daemon import EXIT_CODES_HELP, ConfigError, run_main

key_id = int_range(1, auth.MAX_KEY_ID)
_any_id = int_range(-auth.MAX_ED_ID, auth.MAX_KEY_ID)


def any_key_id(text: str) -> int:
    """A team key id (1..) or a role key id (negative, Ed25519); never 0."""
    kid = _any_id(text)
    if kid == 0:
        raise argparse.ArgumentTypeError("0 is no key id (it means unsigned)")
    return kid


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m mrobot_common.keytool",
                                description="Create and rotate command-signing key files.",
                                epilog=EXIT_CODES_HELP + ". See docs/safety.md.")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    s = sub.add_parser("new", help="create a key file with one fresh key, active")
    s.add_argument("file", type=Path)
    s.add_argument("--id", type=key_id, default=1, help="key id (default %(default)s)")
    s.add_argument("--force", action="store_true", help="overwrite an existing file")
    s.add_argument("--sender", default=None, metavar="ID",
                   help="make an Ed25519 key of the role that signs as ID (its id is derived "
                        "from the public key)")
    s = sub.add_parser("add", help="add a fresh key (receivers accept it; senders keep the active one)")
    s.add_argument("file", type=Path)
    s.add_argument("--id", type=key_id, default=None, help="key id (default: highest + 1)")
    s = sub.add_parser("activate", help="make senders sign with this key id")
    s.add_argument("file", type=Path)
    s.add_argument("id", type=any_key_id)
    s = sub.add_parser("retire", help="remove a key id that is no longer active")
    s.add_argument("file", type=Path)
    s.add_argument("id", type=any_key_id)
    s = sub.add_parser("list", help="key ids, fingerprints, active id")
    s.add_argument("file", type=Path)
    s.add_argument("--json", action="store_true")
    s = sub.add_parser("trust", help="add the public keys of role key files to a trust file")
    s.add_argument("trust_file", type=Path)
    s.add_argument("key_files", type=Path, nargs="+")
    s = sub.add_parser("untrust", help="remove a public key from a trust file")
    s.add_argument("trust_file", type=Path)
    s.add_argument("id", type=int_range(-auth.MAX_ED_ID, -1))
    s = sub.add_parser("team", help="a fresh key for every role of a team, and its trust file")
    s.add_argument("dir", type=Path)
    s.add_argument("--robots", required=True, type=_robot_ids, metavar="IDS",
                   help="robot ids, e.g. 0-9 or 0,2,5")
    s.add_argument("--force", action="store_true", help="overwrite existing files")
    return p


def _robot_ids(text: str) -> list[int]:
    ids: list[int] = []
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            ids += range(int(lo), int(hi or lo) + 1)
    except ValueError:
        raise argparse.ArgumentTypeError(f"robot ids like 0-9 or 0,2,5, got {text!r}") from None
    if not ids or min(ids) < 0:
        raise argparse.ArgumentTypeError(f"robot ids like 0-9 or 0,2,5, got {text!r}")
    return sorted(set(ids))


def _fresh() -> bytes:
    return secrets.token_bytes(auth.KEY_BYTES)


def _exists(path: Path, force: bool) -> None:
    if path.exists() and not force:
        raise ConfigError(f"{path}: exists (use --force to overwrite)")


def run(a) -> int:
    if a.cmd == "new":
        _exists(a.file, a.force)
        if a.sender is not None:
            if not auth.SENDER_RE.fullmatch(a.sender):
                raise ConfigError(f"--sender {a.sender!r}: 1-64 letters, digits or _.@:+-")
            kid, seed = auth.new_role_key()
            ring = auth.Keyring(a.file, {kid: seed}, kid, a.sender)
        else:
            ring = auth.Keyring(a.file, {a.id: _fresh()}, a.id)
        auth.write_keyring(a.file, ring)
        print(f"{a.file}: key {ring.active} ({ring.fingerprint(ring.active)}) created, active"
              + (f"; signs as {a.sender} (put it in the trust file: keytool trust)"
                 if a.sender else ""))
        return 0
    if a.cmd in ("trust", "untrust", "team"):
        return _run_trust(a)
    if a.cmd == "list" and _is_trust_file(a.file):
        return _list_trust(a)
    ring = auth.load_keyring(a.file)
    keys = dict(ring.keys)
    if a.cmd == "add":
        if ring.ed25519:
            if a.id is not None:
                raise ConfigError("--id: a role key's id is derived from its public key")
            kid, keys_new = auth.new_role_key()
            keys[kid] = keys_new
        else:
            kid = a.id if a.id is not None else max(keys) + 1
            if kid in keys:
                raise ConfigError(f"{a.file}: key {kid} exists")
            keys[kid] = _fresh()
        new = auth.Keyring(a.file, keys, ring.active, ring.sender)
        auth.write_keyring(a.file, new)
        print(f"{a.file}: key {kid} ({new.fingerprint(kid)}) added; active is still {ring.active}")
    elif a.cmd == "activate":
        if a.id not in keys:
            raise ConfigError(f"{a.file}: no key {a.id} (have {', '.join(map(str, sorted(keys)))})")
        auth.write_keyring(a.file, auth.Keyring(a.file, keys, a.id, ring.sender))
        print(f"{a.file}: senders now sign with key {a.id}")
    elif a.cmd == "retire":
        if a.id not in keys:
            raise ConfigError(f"{a.file}: no key {a.id}")
        if a.id == ring.active:
            raise ConfigError(f"{a.file}: key {a.id} is active; activate another key first")
        del keys[a.id]
        auth.write_keyring(a.file, auth.Keyring(a.file, keys, ring.active, ring.sender))
        print(f"{a.file}: key {a.id} retired; keys now {', '.join(map(str, sorted(keys)))}")
    else:  # list
        rows = [{"id": k, "fingerprint": ring.fingerprint(k), "active": k == ring.active}
                for k in sorted(keys)]
        if a.json:
            print(json.dumps({"file": str(a.file), "active": ring.active, "keys": rows,
                              **({"sender": ring.sender} if ring.sender else {})}))
        else:
            if ring.sender:
                print(f"Ed25519 role key of {ring.sender} (public fingerprints)")
            for r in rows:
                print(f"{r['id']:>6}  {r['fingerprint']}  {'active' if r['active'] else ''}")
    return 0


def _is_trust_file(path: Path) -> bool:
    """A trust file has [keys] of public keys and no active key."""
    try:
        raw = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False                      # load_keyring names the problem
    return "active" not in raw and "sender" not in raw and "keys" in raw


def _list_trust(a) -> int:
    trust = auth.load_trust(a.file)
    rows = [{"id": k, "sender": e.sender, "fingerprint": trust.fingerprint(k)}
            for k, e in sorted(trust.keys.items(), key=lambda kv: (kv[1].sender, kv[0]))]
    if a.json:
        print(json.dumps({"file": str(a.file), "trust": rows}))
    else:
        for r in rows:
            print(f"{r['id']:>11}  {r['fingerprint']}  {r['sender']}")
    return 0


def _run_trust(a) -> int:
    if a.cmd == "team":
        for sender in roles.team_senders(a.robots) + ["trust"]:
            _exists(a.dir / f"{sender}.{'toml' if sender == 'trust' else 'key'}", a.force)
        path = roles.make_team_keys(a.dir, a.robots)
        print(f"{a.dir}: a key for each of {len(roles.team_senders(a.robots))} roles; public "
              f"keys in {path}. Copy each <sender>.key (0600) to the host that runs that "
              f"sender only, and {path.name} to every host.")
        return 0
    trust = auth.load_trust(a.trust_file) if a.trust_file.exists() else None
    keys = dict(trust.keys) if trust else {}
    if a.cmd == "untrust":
        if a.id not in keys:
            raise ConfigError(f"{a.trust_file}: no key {a.id}")
        gone = keys.pop(a.id)
        print(f"{a.trust_file}: key {a.id} of {gone.sender} removed")
    else:
        for kf in a.key_files:
            ring = auth.load_keyring(kf)
            if not ring.ed25519:
                raise ConfigError(f"{kf}: not a role key file (no sender): a team HMAC key "
                                  f"is never put in a trust file")
            for kid, seed in ring.keys.items():
                keys[kid] = auth.TrustEntry(ring.sender, auth.public_key(seed))
            print(f"{a.trust_file}: {ring.sender}: key ids {', '.join(map(str, sorted(ring.keys)))}")
    if not keys:
        raise ConfigError(f"{a.trust_file}: would be empty; a receiver then accepts nothing")
    auth.write_trust(a.trust_file, auth.Trust(a.trust_file, keys))
    return 0


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    return run_main(lambda: run(a))


if __name__ == "__main__":
    sys.exit(main())
