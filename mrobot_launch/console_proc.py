"""The console beside a demo: the ``[[process]]`` that runs it in a team, and the URL it
prints at start passed on to the person who started the demo (with the token, if the
console prints one), with a word on where it can be opened from."""
from __future__ import annotations

import os
import threading
import time
from pathlib import Path

from mrobot_common.portforward import ENV_FORWARD


def reach_note(port: int) -> str:
    """Where the console's URL opens: this machine's browser, or only inside the namespace."""
    inside = os.environ.get("MROBOT_ISOLATION") == "netns"
    if inside and os.environ.get(ENV_FORWARD) != str(port):
        return (f"the console listens inside the isolated network only; to open it from this "
                f"machine run the demo through `python -m sim.forward {port} -- ...` "
                f"(as `make` does)")
    return "open it in a browser on this machine"


def console_process(team, team_path: Path, key_file: str | None, port: int,
                    extra: list[str] = ()) -> str:
    """A ``[[process]]`` table (TOML) that runs the console on ``team_path``."""
    args = ["{python}", "-m", "host.console", "--team", str(team_path), "--port", str(port)]
    a = team.auth
    if getattr(a, "roles", False):               # per-role keys: the launcher fills {key_dir}
        args += ["--key-file", "{key_dir}/console@base.key"]
    elif key_file:
        args += ["--key-file", key_file]
    elif a.insecure:
        args += ["--insecure"]
    args += list(extra)
    cmd = ", ".join(f'"{x}"' for x in args)
    return f'\n[[process]]\nname = "console"\ncmd = [{cmd}]\n'


def key_file_for(team, log_dir: Path, ephemeral_name: str) -> str | None:
    """The key the launcher gives the base station's signers for this team."""
    if team.auth.ephemeral:
        return str(log_dir / ephemeral_name)
    return team.auth.key_file_for(None)


def follow_urls(read_line, prefix: str, port: int, timeout_s: float = 60.0) -> threading.Thread:
    """Print every ``http://`` line the console writes, after a note on where to open it
    (``read_line()`` returns a line, "" when there is nothing yet, None at the end)."""
    def run():
        end = time.monotonic() + timeout_s
        seen = None                               # when the last URL line came
        while time.monotonic() < end:
            line = read_line()
            if line is None:
                break
            if not line:
                if seen is not None and time.monotonic() - seen > 1.0:
                    break                         # its lines come together
                time.sleep(0.2)
                continue
            if "http://" in line:
                if seen is None:
                    print(f"{prefix}: console ({reach_note(port)}):", flush=True)
                    end = float("inf")            # a pipe blocks until the console exits
                seen = time.monotonic()
                print(f"{prefix}:   {line.strip().removeprefix('host.console: ')}", flush=True)
        if seen is None:
            print(f"{prefix}: console: no URL printed within {timeout_s:g} s", flush=True)
    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def file_lines(path: Path):
    """``read_line`` for a file another process is writing (it may not exist yet)."""
    state = {"f": None}

    def read_line():
        if state["f"] is None:
            try:
                state["f"] = open(path, "r", errors="replace")
            except FileNotFoundError:
                return ""
        return state["f"].readline()
    return read_line
