"""The sender roles of a team, the per-channel allow-lists of its receivers, and a team's
per-role Ed25519 keys (docs/safety.md, "Per-role keys").

Each role signs with its own key, bound to its sender id in the team's trust file. A
robot's receivers accept a channel only from the roles listed for it: robot N's arcosd
takes motion from the planner, the console and robot N's own rmmt_daq, calibrate and
motion_test, never from another robot's. ``{id}`` in a channel or sender id is the
receiving robot's id.
"""
from __future__ import annotations

from pathlib import Path

from mrobot_common import auth

BASE_SENDERS = ("planner@base", "console@base", "rmmt-scan@base", "operator@cli")
ROBOT_SENDERS = ("rmmt_daq@robot{id}", "calibrate@robot{id}", "motion_test@robot{id}")

#: the default allow-lists: channel -> sender ids (a team file's [auth.allow] replaces them)
DEFAULT_ALLOW: dict[str, tuple[str, ...]] = {
    "R{id}_MOTION_CMD": ("planner@base", "console@base", "rmmt_daq@robot{id}",
                         "calibrate@robot{id}", "motion_test@robot{id}"),
    "R{id}_CALIB_WRITE": ("calibrate@robot{id}", "motion_test@robot{id}"),
    "R{id}_MOTOR_ENABLE": ("calibrate@robot{id}", "motion_test@robot{id}", "console@base"),
    "R{id}_RMMT_CMD": ("console@base", "rmmt-scan@base", "operator@cli"),
}

#: the sender id a launched daemon signs as (robot daemons: ``{id}`` is its robot)
DAEMON_SENDER = {"planner": "planner@base", "rmmt_daq": "rmmt_daq@robot{id}"}


def team_senders(robot_ids) -> list[str]:
    return list(BASE_SENDERS) + [s.format(id=r) for r in robot_ids for s in ROBOT_SENDERS]


def allow_for(robot_id: int, table: dict | None = None) -> dict[str, list[str]]:
    """The allow-lists of robot ``robot_id``'s receivers, ``{id}`` filled in."""
    table = DEFAULT_ALLOW if table is None else table
    return {ch.format(id=robot_id): [s.format(id=robot_id) for s in ids]
            for ch, ids in table.items()}


def allow_args(robot_id: int, table: dict | None = None) -> list[str]:
    out: list[str] = []
    for ch, ids in allow_for(robot_id, table).items():
        out += ["--allow", f"{ch}={','.join(ids)}"]
    return out


def key_path(key_dir: Path, sender: str) -> Path:
    return Path(key_dir) / f"{sender}.key"


def make_team_keys(key_dir, robot_ids, trust_path=None) -> Path:
    """A fresh Ed25519 key per role of the team in ``key_dir`` (``<sender>.key``, mode
    0600) and the trust file of their public keys (``trust.toml`` there by default)."""
    key_dir = Path(key_dir)
    key_dir.mkdir(parents=True, exist_ok=True)
    trust: dict[int, auth.TrustEntry] = {}
    for sender in team_senders(robot_ids):
        kid, seed = auth.new_role_key()
        path = key_path(key_dir, sender)
        auth.write_keyring(path, auth.Keyring(path, {kid: seed}, kid, sender))
        trust[kid] = auth.TrustEntry(sender, auth.public_key(seed))
    trust_path = Path(trust_path) if trust_path else key_dir / "trust.toml"
    auth.write_trust(trust_path, auth.Trust(trust_path, trust))
    return trust_path
