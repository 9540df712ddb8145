"""Simulator configuration: CLI values plus an optional world TOML file.

World file (all sections optional; lengths in metres, angles in degrees)::

    [world]
    walls = [[-5, -5, 5, -5], [5, -5, 5, 5]]      # segments x1, y1, x2, y2

    [defaults]                 # applies to every robot unless overridden
    model = "p3dx-sh"
    startup_delay_s = 0.5      # or [0.48, 2.1]: drawn per motor enable (default: the
                               # model's 0.5 s; 0 with MobileSim emulation, as MobileSim)
    byte_loss = 0.0

    [[robot]]                  # robot 0, 1, ... in order
    model = "amigo"
    name = "amigo1"
    serial = "AMG-0042"        # CONFIGpac serial (default "SIM" with MobileSim emulation)
    mobilesim = true           # MobileSim commands/packets: simulated laser, SIMSTAT, reset
    start = [1.0, 0.0, 90.0]
    radius_m = 0.1
    wheel_imbalance = 0.004    # D_left / D_right - 1 (true, hidden from the firmware)
    tick_scale_error = -0.01   # true ticks per mm / nominal - 1
    track_error = 0.01         # true track / nominal - 1
    motor_tau_s = 0.08
    slip_noise = 0.0
    corrupt = 0.01             # fault knobs, see faults.py
    latency_s = 0.02
    drop_at_s = 30
    restore_after_s = 5
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mrobot_common.daemon import ConfigError
from mrobot_common import tomlfile
from sim.arcos.faults import FAULT_KEYS
from sim.arcos.models import RobotSpec, get_model

ROBOT_KEYS = {"model", "name", "serial", "mobilesim", "start", "radius_m", "wheel_imbalance", "tick_scale_error",
              "track_error", "motor_tau_s", "slip_noise", "startup_delay_s", *FAULT_KEYS}
TRUTH_KEYS = ("wheel_imbalance", "tick_scale_error", "track_error")
# standard deviations of the seeded true errors when not given explicitly
TRUTH_SIGMA = {"wheel_imbalance": 0.003, "tick_scale_error": 0.01, "track_error": 0.01}


@dataclass
class SimConfig:
    robots: list = field(default_factory=list)      # RobotSpec per robot
    walls: list = field(default_factory=list)
    tcp_base: int | None = 8101                      # None: no TCP; 0: free ports
    tcp_host: str = "127.0.0.1"
    pty: bool = True
    pty_dir: str | None = None
    sip_cycle_s: float = 0.1
    watchdog_s: float = 2.0
    watchdog_resume: bool = False                    # AROS-style resume after the watchdog
    physics_hz: float = 100.0
    gt_hz: float = 10.0
    seed: int = 0
    lcm_url: str | None = None
    cart: tuple | None = None                        # (offset_m, radius_m) towed by every robot
    cart_obstacles: list = field(default_factory=list)   # boxes [x0, y0, x1, y1] carts meet


def parse_delay(v, where="startup_delay_s") -> tuple:
    """``0.5``, ``"0.48-2.1"`` or ``[0.48, 2.1]`` -> (lo, hi) seconds."""
    try:
        if isinstance(v, str):
            parts = [float(p) for p in v.replace(",", "-").split("-") if p.strip()]
        elif isinstance(v, (list, tuple)):
            parts = [float(p) for p in v]
        else:
            parts = [float(v)]
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: expected seconds or a range 'lo-hi', got {v!r}") from None
    if len(parts) == 1:
        parts = parts * 2
    if len(parts) != 2 or not all(math.isfinite(v) for v in parts) or parts[0] < 0 \
            or parts[1] < parts[0] or parts[1] > 60:
        raise ConfigError(f"{where}: expected finite seconds 0 <= lo <= hi <= 60, got {v!r}")
    return (parts[0], parts[1])


def parse_starts(text: str) -> list:
    """``"x,y,th_deg;x,y,th_deg"`` -> [(x, y, th), ...]."""
    out = []
    for k, item in enumerate(s for s in text.split(";") if s.strip()):
        try:
            vals = [float(p) for p in item.split(",")]
        except ValueError:
            raise ConfigError(f"--start entry {k}: {item!r} is not 'x,y,th_deg'") from None
        if len(vals) == 2:
            vals.append(0.0)
        if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
            raise ConfigError(f"--start entry {k}: {item!r} is not 'x,y,th_deg'")
        out.append(tuple(vals))
    return out


STR_KEYS = {"model", "name", "serial"}
BOOL_KEYS = {"mobilesim"}
NUMBER_KEYS = ROBOT_KEYS - STR_KEYS - BOOL_KEYS - {"start", "startup_delay_s"}


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _where(path, text, section, index, key):
    line = tomlfile.key_line(text, section, key, index)
    table = f"{section}[{index}]" if section == "robot" else section
    return f"{path}:{line}:{table}.{key}" if line else f"{path}: {table}.{key}"


def _check_table(path, text, section, index, table):
    bad = set(table) - ROBOT_KEYS
    if bad:
        raise ConfigError(f"{path}: {section}{f'[{index}]' if section == 'robot' else ''}: "
                          f"unknown key(s) {sorted(bad)} (known: {sorted(ROBOT_KEYS)})")
    for key, v in table.items():
        ok = (isinstance(v, str) if key in STR_KEYS else
              isinstance(v, bool) if key in BOOL_KEYS else
              _number(v) if key in NUMBER_KEYS else
              isinstance(v, list) and len(v) in (2, 3) and all(_number(c) for c in v)
              if key == "start" else
              _number(v) or (isinstance(v, list) and len(v) == 2 and all(_number(c) for c in v)))
        if not ok:
            want = ("a string" if key in STR_KEYS else "true or false" if key in BOOL_KEYS
                    else "[x, y, th_deg]" if key == "start"
                    else "seconds or [lo, hi]" if key == "startup_delay_s" else "a finite number")
            raise ConfigError(f"{_where(path, text, section, index, key)}: expected {want}, "
                              f"got {v!r}")
    if "model" in table:
        try:
            get_model(table["model"])
        except KeyError as e:
            raise ConfigError(f"{_where(path, text, section, index, 'model')}: "
                              f"{e.args[0]}") from None


def load_world(path: str) -> dict:
    text, data = tomlfile.load(path, ConfigError, "world file")
    unknown = set(data) - {"world", "defaults", "robot"}
    if unknown:
        raise ConfigError(f"world file {path}: unknown section(s) {sorted(unknown)}")
    if not isinstance(data.get("robot", []), list):
        raise ConfigError(f"{path}: robot must be a list of [[robot]] tables")
    walls = data.get("world", {}).get("walls", [])
    if not isinstance(walls, list):
        walls = [walls]
    for k, w in enumerate(walls):
        if not isinstance(w, list) or len(w) != 4 or not all(_number(c) for c in w):
            raise ConfigError(f"{_where(path, text, 'world', 0, 'walls')}: walls[{k}] must be "
                              f"[x1, y1, x2, y2] in metres, got {w!r}")
    _check_table(path, text, "defaults", 0, data.get("defaults", {}))
    for k, r in enumerate(data.get("robot", [])):
        _check_table(path, text, "robot", k, r)
    return data


def build_config(n_robots=None, models=None, world=None, starts=None, seed=0,
                 defaults=None, truth_errors=True, **kw) -> SimConfig:
    """Assemble a :class:`SimConfig`.

    Precedence per robot value (highest first): the CLI per-robot lists
    (``models``, ``starts``), the world ``[[robot]]`` entry, CLI ``defaults``
    (global fault knobs, start-up delay), world ``[defaults]``, the model.
    """
    world = world or {}
    entries = list(world.get("robot", []))
    wdefaults = dict(world.get("defaults", {}))
    n = n_robots if n_robots is not None else (len(entries) or 1)
    if n < 1:
        raise ConfigError(f"--robots must be >= 1, got {n}")
    models = list(models or [])
    starts = list(starts or [])
    rng = np.random.default_rng(seed)
    specs = []
    for i in range(n):
        e = dict(wdefaults)
        e.update({k: v for k, v in (defaults or {}).items() if v is not None})
        e.update(entries[i] if i < len(entries) else {})
        if i < len(models):
            if models[i]:
                e["model"] = models[i]
        elif models:
            e["model"] = models[-1]
        if i < len(starts):
            e["start"] = starts[i]
        where = f"robot {i}"
        try:
            model = get_model(e.get("model", "p3dx-sh"))
        except KeyError as err:
            raise ConfigError(f"{where}: {err.args[0]}") from None
        draws = {k: float(rng.normal(0.0, TRUTH_SIGMA[k])) for k in TRUTH_KEYS}
        try:
            # default: side by side along y, all facing +x, so each can drive forward
            start = tuple(float(v) for v in e.get("start", (0.0, 1.0 * i, 0.0)))
            if len(start) == 2:
                start = start + (0.0,)
            if len(start) != 3:
                raise ValueError
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: start must be [x, y, th_deg]") from None
        faults = {k: e[k] for k in FAULT_KEYS if e.get(k) is not None}
        mobilesim = bool(e.get("mobilesim", True))
        try:
            spec = RobotSpec(
                model=model, name=str(e.get("name", f"robot{i}")),
                serial=None if e.get("serial") is None else str(e["serial"]),
                mobilesim=mobilesim, start=start,
                radius_m=None if e.get("radius_m") is None else float(e["radius_m"]),
                startup_delay_s=None if e.get("startup_delay_s") is None else
                parse_delay(e["startup_delay_s"], f"{where}: startup_delay_s"),
                motor_tau_s=float(e.get("motor_tau_s", 0.08)),
                slip_noise=float(e.get("slip_noise", 0.0)),
                faults=faults,
                **{k: float(e[k]) if k in e else (draws[k] if truth_errors else 0.0)
                   for k in TRUTH_KEYS})
        except (TypeError, ValueError) as err:
            raise ConfigError(f"{where}: {err}") from None
        if spec.radius <= 0:
            raise ConfigError(f"{where}: radius_m must be > 0")
        if spec.motor_tau_s < 0 or spec.slip_noise < 0:
            raise ConfigError(f"{where}: motor_tau_s and slip_noise must be >= 0")
        specs.append(spec)
    walls = [list(map(float, w)) for w in world.get("world", {}).get("walls", [])]
    return SimConfig(robots=specs, walls=walls, seed=seed, **kw)


__all__ = ["SimConfig", "build_config", "load_world", "parse_starts", "parse_delay"]
