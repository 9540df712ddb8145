"""The systemd units (deploy/systemd): every daemon runs as the dedicated user mrobot (in
dialout for the serial ports), can never gain privileges, sees a read-only system except
the directories it writes (datasets, logs, keys, calibration), and those are where the
stack writes them. The unit files are parsed as systemd reads them (repeated keys add up,
an empty assignment resets); ``systemd-analyze security --offline`` rates the unit."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "systemd"
UNITS = sorted(DEPLOY.glob("*.service"))
RESETTABLE = {"Environment", "ReadWritePaths", "SupplementaryGroups", "DeviceAllow",
              "StateDirectory", "LogsDirectory", "ConfigurationDirectory",
              "RestrictAddressFamilies", "CapabilityBoundingSet", "AmbientCapabilities"}


def parse_unit(path: Path) -> dict[str, dict[str, list[str]]]:
    """section -> key -> values, in order; list-valued keys accumulate, '' resets them."""
    out: dict[str, dict[str, list[str]]] = {}
    sec = None
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("["):
            sec = out.setdefault(line.strip("[]"), {})
            continue
        key, _, value = line.partition("=")
        key, value = key.strip(), value.strip()
        vals = sec.setdefault(key, [])
        if key in RESETTABLE:
            if not value:
                vals.clear()
                vals.append("")
            else:
                vals[:] = [v for v in vals if v] + value.split()
        else:
            vals[:] = [value]
    return out


def one(unit, key):
    v = unit["Service"].get(key)
    assert v, f"{key}= missing"
    return v[-1]


def env(unit) -> dict[str, str]:
    return dict(e.split("=", 1) for e in unit["Service"].get("Environment", []) if e)


def rw_paths(unit) -> list[str]:
    s = unit["Service"]
    paths = [p.lstrip("-") for p in s.get("ReadWritePaths", []) if p]
    paths += ["/var/lib/" + d for d in s.get("StateDirectory", []) if d]
    paths += ["/var/log/" + d for d in s.get("LogsDirectory", []) if d]
    return paths


def writable(unit, path: str) -> bool:
    return any(path == p or path.startswith(p.rstrip("/") + "/") for p in rw_paths(unit))


def test_there_is_a_unit_and_the_user_is_provisioned():
    assert UNITS, "no unit files in deploy/systemd"
    sysusers = (DEPLOY / "mrobot.sysusers.conf").read_text().split("\n")
    rows = [r.split() for r in sysusers if r.strip() and not r.startswith("#")]
    assert ["u", "mrobot"] == rows[0][:2]
    assert ["m", "mrobot", "dialout"] in rows
    tmpfiles = (DEPLOY / "mrobot.tmpfiles.conf").read_text()
    assert "d /etc/mrobot/keys 0700 mrobot mrobot" in tmpfiles


@pytest.mark.parametrize("path", UNITS, ids=lambda p: p.name)
def test_the_unit_runs_as_a_dedicated_user_without_privileges(path):
    u = parse_unit(path)
    assert one(u, "User") == "mrobot" and one(u, "Group") == "mrobot"
    assert "dialout" in u["Service"]["SupplementaryGroups"]
    assert one(u, "NoNewPrivileges") == "yes"
    assert one(u, "ProtectSystem") == "strict"
    assert one(u, "ProtectHome") in ("yes", "read-only", "tmpfs")
    assert u["Service"]["CapabilityBoundingSet"] == [""], "capabilities must be dropped"
    assert u["Service"]["AmbientCapabilities"] == [""]
    assert one(u, "UMask") == "0077"
    assert one(u, "DevicePolicy") == "closed"
    assert any(d.startswith("char-ttyS") for d in u["Service"]["DeviceAllow"])


@pytest.mark.parametrize("path", UNITS, ids=lambda p: p.name)
def test_what_the_stack_writes_is_writable_and_nothing_else(path):
    u = parse_unit(path)
    e = env(u)
    # keys (key roll-over, replay state), calibration, datasets, logs, native kernels
    for where in (str(Path(e["MROBOT_KEY_FILE"]).parent), e["MROBOT_CALIB_DIR"],
                  e["MROBOT_NATIVE_DIR"], "/var/lib/mrobot/datasets", "/var/log/mrobot"):
        assert writable(u, where), f"{where} is not writable under ProtectSystem=strict"
    for where in ("/opt/mrobot", "/etc/mrobot/team.toml", "/usr", "/etc"):
        assert not writable(u, where), f"{where} must stay read only"
    assert e["HOME"] == one(u, "WorkingDirectory") == "/var/lib/mrobot"
    assert one(u, "ExecStart").startswith("/opt/mrobot/.venv/bin/python -m mrobot_launch ")


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze not installed")
@pytest.mark.parametrize("path", UNITS, ids=lambda p: p.name)
def test_systemd_rates_the_unit_ok(path, tmp_path):
    """Exposure at most 4.0 of 10 (the unit running everything as root rated 9.6, UNSAFE)."""
    r = subprocess.run(["systemd-analyze", "security", "--offline=yes", "--threshold=40",
                        "--no-pager", str(path)], capture_output=True, text=True, timeout=60,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-600:] + r.stderr[-600:]
