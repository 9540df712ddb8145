"""``python -m mrobot_common.keytool``: create and rotate command-signing key files.

    new FILE              a key file with one fresh key (id 1), active
    add FILE [--id N]     add a fresh key (not active yet): receivers accept it at once
    activate FILE ID      senders sign with key ID from now on
    retire FILE ID        remove key ID (not the active one)
    list FILE [--json]    key ids, fingerprints and the active id (never the secrets)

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
from pathlib import Path

from mrobot_common import auth
from mrobot_common.cliargs import int_range
from mrobot_common.daemon import EXIT_CODES_HELP, ConfigError, run_main

key_id = int_range(1, auth.MAX_KEY_ID)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m mrobot_common.keytool",
                                description="Create and rotate command-signing key files.",
                                epilog=EXIT_CODES_HELP + ". See docs/safety.md.")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    s = sub.add_parser("new", help="create a key file with one fresh key, active")
    s.add_argument("file", type=Path)
    s.add_argument("--id", type=key_id, default=1, help="key id (default %(default)s)")
    s.add_argument("--force", action="store_true", help="overwrite an existing file")
    s = sub.add_parser("add", help="add a fresh key (receivers accept it; senders keep the active one)")
    s.add_argument("file", type=Path)
    s.add_argument("--id", type=key_id, default=None, help="key id (default: highest + 1)")
    s = sub.add_parser("activate", help="make senders sign with this key id")
    s.add_argument("file", type=Path)
    s.add_argument("id", type=key_id)
    s = sub.add_parser("retire", help="remove a key id that is no longer active")
    s.add_argument("file", type=Path)
    s.add_argument("id", type=key_id)
    s = sub.add_parser("list", help="key ids, fingerprints, active id")
    s.add_argument("file", type=Path)
    s.add_argument("--json", action="store_true")
    return p


def _fresh() -> bytes:
    return secrets.token_bytes(auth.KEY_BYTES)


def run(a) -> int:
    if a.cmd == "new":
        if a.file.exists() and not a.force:
            raise ConfigError(f"{a.file}: exists (use --force to overwrite)")
        ring = auth.Keyring(a.file, {a.id: _fresh()}, a.id)
        auth.write_keyring(a.file, ring)
        print(f"{a.file}: key {a.id} ({ring.fingerprint(a.id)}) created, active")
        return 0
    ring = auth.load_keyring(a.file)
    keys = dict(ring.keys)
    if a.cmd == "add":
        kid = a.id if a.id is not None else max(keys) + 1
        if kid in keys:
            raise ConfigError(f"{a.file}: key {kid} exists")
        keys[kid] = _fresh()
        new = auth.Keyring(a.file, keys, ring.active)
        auth.write_keyring(a.file, new)
        print(f"{a.file}: key {kid} ({new.fingerprint(kid)}) added; active is still {ring.active}")
    elif a.cmd == "activate":
        if a.id not in keys:
            raise ConfigError(f"{a.file}: no key {a.id} (have {', '.join(map(str, sorted(keys)))})")
        auth.write_keyring(a.file, auth.Keyring(a.file, keys, a.id))
        print(f"{a.file}: senders now sign with key {a.id}")
    elif a.cmd == "retire":
        if a.id not in keys:
            raise ConfigError(f"{a.file}: no key {a.id}")
        if a.id == ring.active:
            raise ConfigError(f"{a.file}: key {a.id} is active; activate another key first")
        del keys[a.id]
        auth.write_keyring(a.file, auth.Keyring(a.file, keys, ring.active))
        print(f"{a.file}: key {a.id} retired; keys now {', '.join(map(str, sorted(keys)))}")
    else:  # list
        rows = [{"id": k, "fingerprint": ring.fingerprint(k), "active": k == ring.active}
                for k in sorted(keys)]
        if a.json:
            print(json.dumps({"file": str(a.file), "active": ring.active, "keys": rows}))
        else:
            for r in rows:
                print(f"{r['id']:>6}  {r['fingerprint']}  {'active' if r['active'] else ''}")
    return 0


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    return run_main(lambda: run(a))


if __name__ == "__main__":
    sys.exit(main())
