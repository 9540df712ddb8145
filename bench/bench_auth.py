"""Cost of command authentication per command, in process (no bus).

What a receiver pays per accepted ``motion_cmd_t``:

* baseline: HMAC-SHA256 team key, replay state only in memory (the scheme before the
  state was written on every accept);
* HMAC + state written on every accept (one pwrite into a two-slot file, no fsync:
  survives a kill -9 of the receiver) -- what the receivers do now;
* HMAC + state written as a new file renamed over the old one on every accept (no
  fsync; the first version of this, not kept: ext4 flushes data on such a rename);
* HMAC + state written and fsync'd on every accept (the alternative not taken: it
  would also survive a power cut, at a disk flush per command);
* Ed25519 role key verified against a trust file, state written on every accept;

and what a sender pays to sign (HMAC, Ed25519). The planner sends each robot 2 commands
per 0.2 s period (10 per second), so a receiver needs well under 100 ms per second.

Usage: python -m bench.bench_auth [--quick] [--dir DIR]   (DIR: where the state file
goes, default a temporary folder under ./out, i.e. on the disk the daemons' log_dir uses)
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import lcmtypes
from mrobot_common import auth, roles
from mrobot_common.daemon import FakeClock

MC = lcmtypes.motion_cmd_t


def _cmd():
    m = MC()
    m.utime, m.seq, m.robot_id, m.mode, m.v_mps, m.valid_for_s = 1, 1, 3, MC.MODE_VELOCITY, 0.2, 0.4
    return m


def _signed(signer, clock, n):
    out = []
    for _ in range(n):
        out.append(signer.sign(_cmd()).encode())
        clock.advance(0.001)
    return out


class _SyncedVerifier(auth.Verifier):
    """An alternative measured: fsync on every accepted command."""

    def _persist(self):
        self._file.write(self._state())
        self._file.sync()


class _RenameVerifier(auth.Verifier):
    """An alternative measured: a new file renamed over the old one per command."""

    def _persist(self):
        auth._write_atomic(self.state_path, json.dumps(self._state()), 0o600, sync=False)


def _time_checks(ver, datagrams, channel="R3_MOTION_CMD") -> float:
    t0 = time.perf_counter()
    for d in datagrams:
        if ver.check(MC.decode(d), channel) is not None:
            raise RuntimeError(f"rejected: {ver.last_rejection}")
    return (time.perf_counter() - t0) / len(datagrams)


def run(n: int, work: Path) -> dict:
    c = FakeClock()
    team_key = work / "team.key"
    auth.write_keyring(team_key, auth.Keyring(team_key, {1: os.urandom(32)}, 1))
    trust = roles.make_team_keys(work / "keys", [3])
    hm = auth.Signer("planner@base", auth.KeySource(team_key, c.monotonic), wall=c.time,
                     mono=c.monotonic)
    ed = auth.Signer("x", auth.KeySource(roles.key_path(work / "keys", "planner@base"),
                                         c.monotonic), wall=c.time, mono=c.monotonic)
    res = {}
    t0 = time.perf_counter()
    hm_data = _signed(hm, c, n)
    res["sign_hmac_us"] = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    ed_data = _signed(ed, c, n)
    res["sign_ed25519_us"] = (time.perf_counter() - t0) / n * 1e6
    keys = auth.KeySource(team_key, c.monotonic)
    allow = {ch: frozenset(v) for ch, v in roles.allow_for(3).items()}
    cases = {
        "hmac_memory_only (baseline)": auth.Verifier(keys, clock=c.monotonic),
        "hmac_state_on_accept": auth.Verifier(keys, clock=c.monotonic,
                                              state_path=work / "a.auth.json"),
        "hmac_rename_on_accept": _RenameVerifier(keys, clock=c.monotonic,
                                                 state_path=work / "d.auth.json"),
        "hmac_state_fsync_on_accept": _SyncedVerifier(keys, clock=c.monotonic,
                                                      state_path=work / "b.auth.json"),
        "ed25519_state_on_accept": auth.Verifier(
            None, clock=c.monotonic, state_path=work / "c.auth.json", allow=allow,
            trust=auth.KeySource(trust, c.monotonic, loader=auth.load_trust)),
    }
    for name, ver in cases.items():
        data = ed_data if name.startswith("ed25519") else hm_data
        k = n if "fsync" not in name and "rename" not in name else max(20, n // 10)
        res[name] = _time_checks(ver, data[:k]) * 1e6
    return res


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.bench_auth", description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--dir", type=Path, default=Path("out"))
    a = p.parse_args(argv)
    a.dir.mkdir(parents=True, exist_ok=True)
    n = 300 if a.quick else 2000
    with tempfile.TemporaryDirectory(dir=a.dir, prefix="bench_auth.") as d:
        res = run(n, Path(d))
    base = res["hmac_memory_only (baseline)"]
    print(f"bench_auth: {n} commands, state files in {a.dir.resolve()}")
    print(f"  sign   HMAC-SHA256           {res['sign_hmac_us']:8.1f} us/command")
    print(f"  sign   Ed25519               {res['sign_ed25519_us']:8.1f} us/command")
    for name in ("hmac_memory_only (baseline)", "hmac_state_on_accept", "hmac_rename_on_accept",
                 "hmac_state_fsync_on_accept", "ed25519_state_on_accept"):
        us = res[name]
        print(f"  check  {name:30s} {us:8.1f} us/command  x{us / base:6.2f} baseline  "
              f"{us * 10 / 1e3:7.2f} ms per second at 10 commands/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
