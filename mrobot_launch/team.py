"""Team files: one TOML file describing robots, their links and which daemons run where.

Example (see ``teams/demo.toml``)::

    [team]
    name = "lab"
    lcm_url = "udpm://239.255.76.67:7667?ttl=1"   # optional; else --lcm-url / env
    log_dir = "out/lab"                            # where logs and child output go

    [base]                       # the base station
    daemons = ["planner", "logger"]

    [sim]                        # only in simulation
    daemons = ["sim_arcos"]

    [[robot]]
    id = 0
    model = "p3dx-sh"
    daemons = ["arcosd"]
    [robot.links]
    arcos = "socket://127.0.0.1:8101"

    [daemon.planner]             # per-daemon overrides
    args = ["--desired-distance", "1.3"]
    restart = "on-failure"

    [auth]                       # command signing (docs/safety.md)
    key_file = "/etc/mrobot/team.key"   # every host; [base] / [[robot]] key_file override
    # insecure = true            # unsigned commands (loudly); or --insecure
    # ephemeral = true           # simulation: a fresh key in log_dir at every start
    # roles = true               # a key per sender role (Ed25519), allow-lists per channel:
    # key_dir = "/etc/mrobot/keys"        #   <sender>.key of the roles this host runs
    # trust_file = "/etc/mrobot/trust.toml"   # their public keys (every host)
    # [auth.allow]               # replaces a channel's default list ({id}: the robot)
    # "R{id}_MOTION_CMD" = ["planner@base", "console@base", "rmmt_daq@robot{id}"]

Every error names the file, the line and the field.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from mrobot_common import tomlfile
from mrobot_common.channels import MAX_ROBOT_ID
from mrobot_common.daemon import ConfigError

MODELS = ("p3dx", "p3dx-sh", "amigo", "amigo-sh", "patrolbot", "patrolbot-sh")
RESTART_POLICIES = ("always", "on-failure", "never")


@dataclass
class Robot:
    id: int
    model: str
    daemons: list[str]
    links: dict[str, str]
    radius_m: float | None = None
    start: tuple[float, float, float] | None = None   # x_m, y_m, theta_deg (sim)
    extra: dict = field(default_factory=dict)
    key_file: str | None = None                       # this robot's key file


@dataclass
class AuthSettings:
    """[auth]: how commands are signed. ``key_file`` is every host's default."""
    key_file: str | None = None
    base_key_file: str | None = None
    insecure: bool = False
    ephemeral: bool = False
    roles: bool = False                  # per-role Ed25519 keys and allow-lists
    key_dir: str | None = None           # <sender>.key of each role (roles, not ephemeral)
    trust_file: str | None = None        # the roles' public keys
    allow: dict = field(default_factory=dict)   # channel template -> sender templates

    def key_file_for(self, robot: "Robot | None") -> str | None:
        if robot is not None:
            return robot.key_file or self.key_file
        return self.base_key_file or self.key_file


@dataclass
class DaemonOverride:
    args: list[str] = field(default_factory=list)
    restart: str | None = None
    env: dict[str, str] = field(default_factory=dict)
    start_delay_s: float = 0.0


@dataclass
class CustomProcess:
    """A process given by its command line rather than by the daemon table."""
    name: str
    cmd: list[str]
    where: str                  # "base", "sim" or "robot:ID"
    restart: str = "on-failure"
    env: dict[str, str] = field(default_factory=dict)
    start_delay_s: float = 0.0


@dataclass
class Team:
    path: Path
    name: str
    lcm_url: str | None
    log_dir: Path
    robots: list[Robot]
    base_daemons: list[str]
    sim_daemons: list[str]
    overrides: dict[str, DaemonOverride]
    raw: dict
    processes: list[CustomProcess] = field(default_factory=list)
    auth: AuthSettings = field(default_factory=AuthSettings)

    def robot(self, rid: int) -> Robot:
        for r in self.robots:
            if r.id == rid:
                return r
        raise KeyError(rid)


def _err(path: Path, text: str, where: str, table: str, index, key, msg) -> ConfigError:
    return ConfigError(f"{tomlfile.position(path, text, table, key, index)}: {where}: {msg}")


def _str_list(v) -> bool:
    return isinstance(v, list) and all(isinstance(x, str) for x in v)


def load(path: str | Path, known_daemons=None) -> Team:
    """Parse and validate a team file. Raises ConfigError naming file, line and field."""
    path = Path(path)
    text, raw = tomlfile.load(path, ConfigError, "team file")

    def err(where, table, index, key, msg):
        return _err(path, text, where, table, index, key, msg)

    for k in raw:
        if k not in SECTIONS:
            raise err(k, k, None, None,
                      f"unknown section [{k}] (expected {', '.join(SECTIONS)})")
    name, lcm_url, log_dir = _team_table(raw, path, err)
    base_daemons = _daemons_of(raw, "base", known_daemons, err)
    sim_daemons = _daemons_of(raw, "sim", known_daemons, err)
    robots = _robots(raw, known_daemons, err)
    overrides = _overrides(raw, known_daemons, err)
    processes = _processes(raw, err)
    return Team(path, name, lcm_url, Path(log_dir), robots, base_daemons, sim_daemons,
                overrides, raw, processes, auth_settings(raw, err))


def _team_table(raw: dict, path: Path, err) -> tuple[str, str | None, str]:
    """[team]: name (default: the file's stem), lcm_url, log_dir."""
    team = raw.get("team", {})
    if not isinstance(team, dict):
        raise err("team", "team", None, None, "must be a table")
    name = team.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise err("team.name", "team", None, "name", "must be a non-empty string")
    lcm_url = team.get("lcm_url")
    if lcm_url is not None and (not isinstance(lcm_url, str) or "://" not in lcm_url):
        raise err("team.lcm_url", "team", None, "lcm_url", f"not an LCM URL: {lcm_url!r}")
    log_dir = team.get("log_dir", f"out/{name}")
    if not isinstance(log_dir, str):
        raise err("team.log_dir", "team", None, "log_dir", "must be a string path")
    for k in team:
        if k not in ("name", "lcm_url", "log_dir"):
            raise err(f"team.{k}", "team", None, k, "unknown field")
    return name, lcm_url, log_dir


def _daemons_of(raw: dict, sec: str, known_daemons, err) -> list[str]:
    """The daemon list of [base] or [sim]."""
    tbl = raw.get(sec, {})
    if not isinstance(tbl, dict):
        raise err(sec, sec, None, None, "must be a table")
    for k in tbl:
        if k not in ("daemons", "key_file") or (k == "key_file" and sec != "base"):
            raise err(f"{sec}.{k}", sec, None, k, "unknown field")
    ds = tbl.get("daemons", [])
    if not _str_list(ds):
        raise err(f"{sec}.daemons", sec, None, "daemons", "must be a list of daemon names")
    for d in ds:
        if known_daemons is not None and d not in known_daemons:
            raise err(f"{sec}.daemons", sec, None, "daemons",
                      f"unknown daemon {d!r} (known: {', '.join(sorted(known_daemons))})")
    return list(ds)


def _run_options(o: dict, where: str, table: str, index, default_restart, err):
    """restart, env and start_delay_s of a [daemon.NAME] or [[process]] table."""
    restart = o.get("restart", default_restart)
    if restart is not None and restart not in RESTART_POLICIES:
        raise err(f"{where}.restart", table, index, "restart",
                  f"must be one of {', '.join(RESTART_POLICIES)}, got {restart!r}")
    env = o.get("env", {})
    if not isinstance(env, dict) or not all(isinstance(v, str) for v in env.values()):
        raise err(f"{where}.env", table, index, "env", "must be a table of strings")
    delay = o.get("start_delay_s", 0.0)
    if isinstance(delay, bool) or not isinstance(delay, (int, float)) or delay < 0:
        raise err(f"{where}.start_delay_s", table, index, "start_delay_s", "must be a number >= 0")
    return restart, env, delay


ROBOT_FIELDS = ("id", "model", "daemons", "links", "radius_m", "start", "key_file")


def _robots(raw: dict, known_daemons, err) -> list[Robot]:
    """The [[robot]] tables, ids unique."""
    rlist = raw.get("robot", [])
    if not isinstance(rlist, list):
        raise err("robot", "robot", None, None, "use [[robot]] (an array of tables)")
    seen: set[int] = set()
    return [_robot(r, i, seen, known_daemons, err) for i, r in enumerate(rlist)]


def _robot(r: dict, i: int, seen: set, known_daemons, err) -> Robot:
    """One [[robot]] table (the ``i``-th); ``seen``: the ids before it (this one is added)."""
    where = f"robot[{i}]"
    rid = r.get("id")
    if isinstance(rid, bool) or not isinstance(rid, int) or not 0 <= rid <= MAX_ROBOT_ID:
        raise err(f"{where}.id", "robot", i, "id", f"must be an integer 0..{MAX_ROBOT_ID}, got {rid!r}")
    if rid in seen:
        raise err(f"{where}.id", "robot", i, "id", f"duplicate robot id {rid}")
    seen.add(rid)
    model = r.get("model")
    if model not in MODELS:
        raise err(f"{where}.model", "robot", i, "model",
                  f"unknown model {model!r} (known: {', '.join(MODELS)})")
    ds = r.get("daemons", [])
    if not _str_list(ds):
        raise err(f"{where}.daemons", "robot", i, "daemons", "must be a list of daemon names")
    for d in ds:
        if known_daemons is not None and d not in known_daemons:
            raise err(f"{where}.daemons", "robot", i, "daemons", f"unknown daemon {d!r}")
    links = r.get("links", {})
    if not isinstance(links, dict) or not all(isinstance(v, str) for v in links.values()):
        raise err(f"{where}.links", "robot.links", i, None, "must be a table of name = URL strings")
    radius = r.get("radius_m")
    if radius is not None and (not isinstance(radius, (int, float)) or not 0 < radius < 5):
        raise err(f"{where}.radius_m", "robot", i, "radius_m", f"must be a number in (0, 5), got {radius!r}")
    start = r.get("start")
    if start is not None:
        if (not isinstance(start, list) or len(start) != 3
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in start)):
            raise err(f"{where}.start", "robot", i, "start", "must be [x_m, y_m, theta_deg]")
        start = tuple(float(x) for x in start)
    kf = r.get("key_file")
    if kf is not None and (not isinstance(kf, str) or not kf):
        raise err(f"{where}.key_file", "robot", i, "key_file", "must be a file path")
    extra = {k: v for k, v in r.items() if k not in ROBOT_FIELDS}
    return Robot(rid, model, list(ds), dict(links),
                 float(radius) if radius is not None else None, start, extra, kf)


def _overrides(raw: dict, known_daemons, err) -> dict[str, DaemonOverride]:
    """The [daemon.NAME] tables."""
    overrides = {}
    dtbl = raw.get("daemon", {})
    if not isinstance(dtbl, dict):
        raise err("daemon", "daemon", None, None, "must be a table of [daemon.NAME] tables")
    for dname, o in dtbl.items():
        where = tname = f"daemon.{dname}"
        if known_daemons is not None and dname not in known_daemons:
            raise err(where, tname, None, None, f"unknown daemon {dname!r}")
        if not isinstance(o, dict):
            raise err(where, tname, None, None, "must be a table")
        args = o.get("args", [])
        if not _str_list(args):
            raise err(f"{where}.args", tname, None, "args", "must be a list of strings")
        restart, env, delay = _run_options(o, where, tname, None, None, err)
        for k in o:
            if k not in ("args", "restart", "env", "start_delay_s"):
                raise err(f"{where}.{k}", tname, None, k, "unknown field")
        overrides[dname] = DaemonOverride(list(args), restart, dict(env), float(delay))
    return overrides


PROCESS_FIELDS = ("name", "cmd", "where", "restart", "env", "start_delay_s")


def _processes(raw: dict, err) -> list[CustomProcess]:
    """The [[process]] tables, names unique."""
    plist = raw.get("process", [])
    if not isinstance(plist, list):
        raise err("process", "process", None, None, "use [[process]] (an array of tables)")
    processes, names = [], set()
    for i, o in enumerate(plist):
        where = f"process[{i}]"
        pname = o.get("name")
        if not isinstance(pname, str) or not re.match(r"^[A-Za-z0-9_.\-]+$", pname or ""):
            raise err(f"{where}.name", "process", i, "name", "must be a name of letters, digits, _ . -")
        if pname in names:
            raise err(f"{where}.name", "process", i, "name", f"duplicate process name {pname!r}")
        names.add(pname)
        cmd = o.get("cmd")
        if not _str_list(cmd) or not cmd:
            raise err(f"{where}.cmd", "process", i, "cmd", "must be a non-empty list of strings")
        pw = o.get("where", "base")
        if not isinstance(pw, str) or not (pw in ("base", "sim") or re.match(r"^robot:[0-9]+$", pw)):
            raise err(f"{where}.where", "process", i, "where", f"must be base, sim or robot:ID, got {pw!r}")
        restart, env, delay = _run_options(o, where, "process", i, "on-failure", err)
        for k in o:
            if k not in PROCESS_FIELDS:
                raise err(f"{where}.{k}", "process", i, k, "unknown field")
        processes.append(CustomProcess(pname, list(cmd), pw, restart, dict(env), float(delay)))
    return processes


SECTIONS = ("team", "base", "sim", "robot", "daemon", "process", "auth")


AUTH_FIELDS = ("key_file", "insecure", "ephemeral", "roles", "key_dir", "trust_file", "allow")


def auth_settings(raw: dict, err) -> AuthSettings:
    a = raw.get("auth", {})
    if not isinstance(a, dict):
        raise err("auth", "auth", None, None, "must be a table")
    for k in a:
        if k not in AUTH_FIELDS:
            raise err(f"auth.{k}", "auth", None, k,
                      f"unknown field (expected {', '.join(AUTH_FIELDS)})")
    paths = {}
    for k in ("key_file", "key_dir", "trust_file"):
        v = paths[k] = a.get(k)
        if v is not None and (not isinstance(v, str) or not v):
            raise err(f"auth.{k}", "auth", None, k, "must be a file path")
    kf = paths["key_file"]
    flags = {}
    for k in ("insecure", "ephemeral", "roles"):
        v = a.get(k, False)
        if not isinstance(v, bool):
            raise err(f"auth.{k}", "auth", None, k, f"must be true or false, got {v!r}")
        flags[k] = v
    if flags["ephemeral"] and kf:
        raise err("auth.ephemeral", "auth", None, "ephemeral",
                  "ephemeral makes its own key: remove key_file or ephemeral")
    _check_roles(flags, paths, err)
    bkf = raw.get("base", {}).get("key_file") if isinstance(raw.get("base"), dict) else None
    if bkf is not None and (not isinstance(bkf, str) or not bkf):
        raise err("base.key_file", "base", None, "key_file", "must be a file path")
    return AuthSettings(kf, bkf, flags["insecure"], flags["ephemeral"], flags["roles"],
                        paths["key_dir"], paths["trust_file"], _allow_table(a, err))


def _check_roles(flags: dict, paths: dict, err) -> None:
    if not flags["roles"]:
        for k in ("key_dir", "trust_file"):
            if paths[k]:
                raise err(f"auth.{k}", "auth", None, k, "only with roles = true")
        return
    if paths["key_file"]:
        raise err("auth.key_file", "auth", None, "key_file",
                  "roles = true signs with a key per role: remove the team key_file")
    if flags["ephemeral"]:
        for k in ("key_dir", "trust_file"):
            if paths[k]:
                raise err(f"auth.{k}", "auth", None, k, "ephemeral makes its own keys: remove it")
    elif not (paths["key_dir"] and paths["trust_file"]):
        missing = "key_dir" if not paths["key_dir"] else "trust_file"
        raise err(f"auth.{missing}", "auth", None, "roles",
                  "roles = true needs key_dir and trust_file (python -m mrobot_common.keytool "
                  "team DIR makes them), or ephemeral = true in a simulation")


def _allow_table(a: dict, err) -> dict:
    tbl = a.get("allow", {})
    if not isinstance(tbl, dict):
        raise err("auth.allow", "auth", None, "allow", "must be a table CHANNEL = [SENDERS]")
    for ch, ids in tbl.items():
        if (not isinstance(ids, list) or not ids
                or not all(isinstance(i, str) and re.fullmatch(r"[A-Za-z0-9_.@:+{}*-]+", i)
                           for i in ids)):
            raise err(f"auth.allow.{ch}", "auth.allow", None, ch,
                      "must be a list of sender ids ({id}: the receiving robot's id)")
    if tbl and not a.get("roles"):
        raise err("auth.allow", "auth", None, "allow", "only with roles = true")
    return dict(tbl)
