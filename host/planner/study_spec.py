"""Study specification (TOML) of the Ch. 6 parameter study and its trials.

    [study]
    name = "damping-kc"
    preset = "ch4.3.1"        # thesis parameter family (ch4.2.5, ch4.3.1, ch4.3.3)
    robots = 50
    steps = 2000
    trials = 12               # trials per cell (trial t uses numpy seed (seed, t))
    seed = 1
    model = "p3dx"
    start = "random"          # random (Ch. 4.2.2 rejection sampling) or hex (densest)

    [params]                  # Params fields fixed for every cell
    law = "4.7"
    avoidance = "slowdown"
    robot = "nonholonomic"
    guard = false             # the thesis's CA I alone

    [sweep]                   # part 1: effect of parameters at a fixed start area
    side_m = 5.0
    k_x = [0.4, 0.8, 1.6]     # every other key is an axis: a list of values of a Params field
    k_c = [0.0, 1.2, 4.8]

    [area]                    # part 2: smallest start area with zero collisions
    sides_m = [5.0, 6.0, 7.0, 8.0]
    sets = [{k_x = 0.8, k_c = 1.2}, {k_x = 1.6, k_c = 4.8}]

Either part may be left out. Every error names the file, the line and the field
(:class:`SpecError`, exit 2 in the CLI).
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
import numbers
from dataclasses import dataclass, field, fields
from pathlib import Path

from mrobot_common import tomlfile

from .params import MODELS, Params, START_SIDE, model, preset

#: bump when a trial's result would change for the same inputs
RESULT_VERSION = 1
PARAM_FIELDS = {f.name: f for f in fields(Params)}
STARTS = ("random", "hex")
MAX_TRIALS = 1_000_000


class SpecError(ValueError):
    pass


@dataclass
class Spec:
    path: str
    name: str
    preset: str
    robots: int
    steps: int
    trials: int
    seed: int
    model: str
    start: str
    params: dict
    sweep_side: float | None = None
    axes: dict = field(default_factory=dict)          # name -> list of values
    area_sides: list = field(default_factory=list)
    area_sets: list = field(default_factory=list)     # list of dicts


def _num(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v)


def load(path: str | Path) -> Spec:
    path = Path(path)
    text, raw = tomlfile.load(path, SpecError, "study spec")

    def err(table, key, msg):
        line = tomlfile.key_line(text, table, key) or tomlfile.key_line(text, table)
        pos = f"{path}:{line}" if line else str(path)
        return SpecError(f"{pos}: {table}{'.' + key if key else ''}: {msg}")

    for k, v in raw.items():
        if k not in SECTIONS:
            raise err(k, None, "unknown section (expected study, params, sweep, area)")
        if not isinstance(v, dict):
            raise err(k, None, "must be a table")
    spec = _study(raw.get("study", {}), path, err)
    _base_params(raw.get("params", {}), spec, err)
    sw, ar = raw.get("sweep"), raw.get("area")
    if sw is not None:
        _sweep(sw, spec, err)
    if ar is not None:
        _area(ar, spec, err)
    if sw is None and ar is None:
        raise err("study", None, "the spec needs a [sweep] or an [area] section")
    n = len(tasks(spec))
    if n > MAX_TRIALS:
        raise err("study", "trials", f"{n} trials in all (limit {MAX_TRIALS})")
    return spec


SECTIONS = ("study", "params", "sweep", "area")
STUDY_FIELDS = ("name", "preset", "robots", "steps", "trials", "seed", "model", "start")


def _study(st: dict, path: Path, err) -> Spec:
    """[study]: the spec without its parameters and parts."""
    for k in st:
        if k not in STUDY_FIELDS:
            raise err("study", k, "unknown field")

    def integer(key, default, lo, hi):
        v = st.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise err("study", key, f"must be an integer {lo}..{hi}, got {v!r}")
        return v

    name = st.get("name", path.stem)
    if not isinstance(name, str) or not name.strip():
        raise err("study", "name", "must be a non-empty string")
    fam = st.get("preset", "ch4.3.1")
    if fam not in START_SIDE:
        raise err("study", "preset", f"one of {', '.join(START_SIDE)}, got {fam!r}")
    mname = st.get("model", "p3dx")
    try:
        mname = model(mname).name if isinstance(mname, str) else None
    except ValueError:
        mname = None
    if mname is None:
        raise err("study", "model", f"one of {', '.join(MODELS)}, got {st.get('model')!r}")
    start = st.get("start", "random")
    if start not in STARTS:
        raise err("study", "start", f"one of {', '.join(STARTS)}, got {start!r}")
    return Spec(str(path), name, fam, integer("robots", 50, 2, 5000),
                integer("steps", 2000, 1, 100_000), integer("trials", 12, 1, 10_000),
                integer("seed", 1, 0, 2**63 - 1), mname, start, {})


def _base_params(base: dict, spec: Spec, err) -> None:
    """[params]: Params fields fixed for every cell, each and together valid."""
    for k, v in base.items():
        _check_field(err, "params", k, v)
        _check_params(err, spec, "params", k, {k: v})
    spec.params = dict(base)
    _check_params(err, spec, "params", None, {})


def _sweep(sw: dict, spec: Spec, err) -> None:
    """[sweep]: the fixed start side and the parameter axes."""
    side = sw.get("side_m")
    if not _num(side) or side <= 0:
        raise err("sweep", "side_m", f"must be a positive number (m), got {side!r}")
    spec.sweep_side = float(side)
    for k, vals in sw.items():
        if k == "side_m":
            continue
        if not isinstance(vals, list) or not vals:
            raise err("sweep", k, "must be a non-empty list of values")
        for i, v in enumerate(vals):
            _check_field(err, "sweep", k, v, f"[{i}]")
            _check_params(err, spec, "sweep", k, {k: v}, f"[{i}]")
        if len(set(map(repr, vals))) != len(vals):
            raise err("sweep", k, "repeated value")
        spec.axes[k] = list(vals)
    if not spec.axes:
        raise err("sweep", None, "needs at least one parameter axis besides side_m")


def _area(ar: dict, spec: Spec, err) -> None:
    """[area]: the start sides to try and the parameter sets."""
    for k in ar:
        if k not in ("sides_m", "sets"):
            raise err("area", k, "unknown field (expected sides_m, sets)")
    sides = ar.get("sides_m", [5.0, 6.0, 7.0, 8.0])
    if not isinstance(sides, list) or not sides or \
            not all(_num(s) and s > 0 for s in sides):
        raise err("area", "sides_m", "must be a non-empty list of positive numbers (m)")
    spec.area_sides = sorted(float(s) for s in sides)
    sets = ar.get("sets", [{}])
    if not isinstance(sets, list) or not sets or not all(isinstance(s, dict) for s in sets):
        raise err("area", "sets", "must be a list of tables of Params fields")
    for i, s in enumerate(sets):
        for k, v in s.items():
            _check_field(err, "area", "sets", v, f"[{i}].{k}", name=k)
        _check_params(err, spec, "area", "sets", s, f"[{i}]")
    spec.area_sets = [dict(s) for s in sets]


def _check_field(err, table, key, value, suffix="", name=None):
    name = name or key
    f = PARAM_FIELDS.get(name)
    if f is None:
        raise err(table, key, f"{suffix and suffix + ': '}unknown parameter {name!r} "
                              f"(a field of host.planner.params.Params)")
    if isinstance(value, (list, dict)):
        raise err(table, key, f"{suffix}: must be a single value")


def _check_params(err, spec, table, key, over, suffix=""):
    try:
        preset(spec.preset, **{**spec.params, **over})
    except (ValueError, TypeError) as e:
        raise err(table, key, f"{suffix + ': ' if suffix else ''}{e}") from None


def _side(spec, side):
    return START_SIDE[spec.preset] if side is None else side


def tasks(spec: Spec) -> list[dict]:
    """Every trial of the study: part, cell (parameter overrides), side, trial index."""
    out = []
    if spec.axes:
        names = list(spec.axes)
        for combo in itertools.product(*(spec.axes[k] for k in names)):
            cell = dict(zip(names, combo))
            for t in range(spec.trials):
                out.append(_task(spec, "sweep", cell, spec.sweep_side, t))
    for si, s in enumerate(spec.area_sets):
        for side in spec.area_sides:
            for t in range(spec.trials):
                task = _task(spec, "area", s, side, t)
                task["set"] = si
                out.append(task)
    return out


def _task(spec, part, cell, side, t):
    return {"part": part, "cell": dict(cell), "params": {**spec.params, **cell},
            "preset": spec.preset, "side_m": float(side), "trial": t, "seed": spec.seed,
            "robots": spec.robots, "steps": spec.steps, "model": spec.model,
            "start": spec.start}


def task_key(task: dict) -> str:
    """Content address of a trial: the same inputs give the same key in any study."""
    ident = {k: task[k] for k in ("params", "preset", "side_m", "trial", "seed", "robots",
                                  "steps", "model", "start")}
    ident["version"] = RESULT_VERSION
    blob = json.dumps(ident, sort_keys=True, separators=(",", ":")).encode()
    return hashlib.sha256(blob).hexdigest()[:20]
