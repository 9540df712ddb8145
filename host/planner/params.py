"""Parameters of the deployment controller and robot models (dissertation Ch. 4).

Every default below is the thesis's value, with the section it comes from.
:func:`preset` returns the parameter sets of the three experiment families:

- ``"ch4.2.5"``: Tables 4.1-4.3 (control laws I/II x neighbourhood x order, no
  collision avoidance), Ch. 4.2.5: damping k_x = k_y = 5, k_theta = 1, 7 m x 7 m start.
- ``"ch4.3.1"``: Tables 4.4-4.8 (collision avoidance I and II), Ch. 4.3.1:
  c = c_a = c_r = 2, k = k_r = k_a = 1, k_c = 1.2, k_theta = 2, w_ij = 1, chi = 1,
  k_x = k_y = 0.8 for (4.7) and 1.2 for (4.8), 3.5 m x 3.5 m start, a = 3 m,
  alert distance 0.9 m.
- ``"ch4.3.3"``: the real experiment (10 robots, a = 1.3 m, safety 0.9 m,
  k_x = k_y = 1, 3 m x 3 m start).
"""
from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field, fields, replace

DEG = math.pi / 180.0

LAWS = ("4.7", "4.8")
NEIGHBOURHOODS = ("gabriel", "range")
AVOIDANCE = ("none", "slowdown", "layered")
ROBOT_KINDS = ("holonomic", "nonholonomic")
WEIGHTS = ("uniform", "unit")
RELEASE_RULES = ("distance", "released")


@dataclass(frozen=True)
class RobotModel:
    """Rigid disc robot: footprint radius, mass and yaw inertia."""
    name: str
    radius_m: float
    mass_kg: float
    inertia_kgm2: float


def _disc_inertia(m: float, r: float) -> float:
    return 0.5 * m * r * r


#: Pioneer 3-DX: r = 0.3 m, 12 kg incl. the onboard PC (Ch. 4.3.1, 4.3.3).
P3DX = RobotModel("p3dx", 0.3, 12.0, _disc_inertia(12.0, 0.3))
#: AmigoBot: r = 0.1 m, 3 kg (Ch. 4.3.3).
AMIGO = RobotModel("amigo", 0.1, 3.0, _disc_inertia(3.0, 0.1))
#: PatrolBot (not in Ch. 4; manufacturer footprint ~0.26 m radius, ~46 kg). UNCONFIRMED.
PATROLBOT = RobotModel("patrolbot", 0.26, 46.0, _disc_inertia(46.0, 0.26))

MODELS = {m.name: m for m in (P3DX, AMIGO, PATROLBOT)}
MODEL_ALIASES = {"pioneer": "p3dx", "p3-dx": "p3dx", "pioneer3dx": "p3dx",
                 "amigobot": "amigo", "patrol": "patrolbot"}


def model(name: str) -> RobotModel:
    key = name.strip().lower()
    key = MODEL_ALIASES.get(key, key)
    if key not in MODELS:
        raise ValueError(f"unknown robot model {name!r}; known: {', '.join(MODELS)}")
    return MODELS[key]


@dataclass(frozen=True)
class Params:
    # which controller
    law: str = "4.7"                  # "4.7" (power law) or "4.8" (inverse power, Poduri-type)
    neighbourhood: str = "gabriel"    # "gabriel" (one-hop Gabriel graph within range) or "range"
    order: float = 2.0                # c = c_a = c_r (Ch. 4.3.1: 2)
    avoidance: str = "none"           # "none", "slowdown" (CA I), "layered" (CA II = layers + slowdown)
    robot: str = "holonomic"          # "holonomic" or "nonholonomic" (constraint 4.3)
    weights: str = "unit"             # w_ij = 1 ("unit", Ch. 4.3.1) or 1/|N_i| ("uniform", sum 1)

    # geometry of the task
    desired_distance_m: float = 3.0   # a_ij (Ch. 4.3.1)
    prohibitive_distance_m: float | None = None  # b_ij; None = 2 a_ij (Ch. 4.2.1)
    comm_range_m: float | None = None # neighbourhood range R_c; None = 2 a_ij (= 6 m, Ch. 4.2.5)

    # control law coefficients (Ch. 4.3.1)
    k: float = 1.0                    # k_i of (4.7)
    k_r: float = 1.0                  # k_ri of (4.8)
    k_a: float = 1.0                  # k_ai of (4.8)
    critical_neighbours: int = 6      # Poduri's K for (4.8) (Ch. 4.2.5: k = 6); 0 = all
    chi: float = 1.0                  # torque coefficient chi_i
    pair_force_max_n: float = 10.0    # clamp of one pair's force (singularities of 4.8 at d->0, d->b)

    # Rayleigh damping (4.4); None = the thesis value for the law (0.8 for 4.7, 1.2 for 4.8)
    k_x: float | None = None
    k_theta: float = 2.0

    # collision avoidance (Ch. 4.3, 4.4)
    alert_distance_m: float = 0.9     # alerting centre distance
    k_c: float = 1.2                  # resistive coefficient of (4.19)
    max_sector_rad: float = 1.2 * math.pi  # border test sector (Ch. 4.4)
    release_distance_m: float | None = None  # layer release gap; None = 0.5 a_ij
    release_rule: str = "distance"    # "distance": outer neighbours >= release distance away;
                                      # "released": outer neighbours released (one layer a step)
    release_latch: bool = True        # a released robot stays released
    guard: bool = True                # braking contact guard (docs/planner.md); False = thesis only
    guard_margin_m: float = 0.05      # gap the guard keeps in reserve

    # limits (Ch. 4.2.5, 4.3.1)
    a_max: float = 0.2                # m/s^2
    alpha_max: float = 5.0 * DEG      # rad/s^2
    v_max: float = 0.4                # m/s
    omega_max: float = 5.0 * DEG      # rad/s

    dt: float = 0.2                   # s

    def __post_init__(self):
        check(self)

    @property
    def a(self) -> float:
        return self.desired_distance_m

    @property
    def b(self) -> float:
        return 2.0 * self.a if self.prohibitive_distance_m is None else self.prohibitive_distance_m

    @property
    def comm_range(self) -> float:
        return 2.0 * self.a if self.comm_range_m is None else self.comm_range_m

    @property
    def damping(self) -> float:
        if self.k_x is not None:
            return self.k_x
        return 0.8 if self.law == "4.7" else 1.2

    @property
    def release_distance(self) -> float:
        return 0.5 * self.a if self.release_distance_m is None else self.release_distance_m

    def with_(self, **kw) -> "Params":
        return replace(self, **kw)

    def as_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d.update(b=self.b, comm_range=self.comm_range, damping=self.damping,
                 release_distance=self.release_distance)
        return d


def _number(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def check(p: Params) -> None:
    """Raise ValueError naming the field of an invalid parameter."""
    def bad(name, why):
        raise ValueError(f"parameter {name}: {why} (got {getattr(p, name)!r})")
    if p.law not in LAWS:
        bad("law", f"one of {LAWS}")
    if p.neighbourhood not in NEIGHBOURHOODS:
        bad("neighbourhood", f"one of {NEIGHBOURHOODS}")
    if p.avoidance not in AVOIDANCE:
        bad("avoidance", f"one of {AVOIDANCE}")
    if p.robot not in ROBOT_KINDS:
        bad("robot", f"one of {ROBOT_KINDS}")
    if p.weights not in WEIGHTS:
        bad("weights", f"one of {WEIGHTS}")
    if p.release_rule not in RELEASE_RULES:
        bad("release_rule", f"one of {RELEASE_RULES}")
    for name in ("order", "desired_distance_m", "dt", "a_max", "alpha_max", "v_max",
                 "omega_max", "pair_force_max_n"):
        v = getattr(p, name)
        if not (_number(v) and math.isfinite(v) and v > 0):
            bad(name, "must be a positive finite number")
    for name in ("k", "k_r", "k_a", "chi", "k_theta", "k_c", "alert_distance_m"):
        v = getattr(p, name)
        if not (_number(v) and math.isfinite(v) and v >= 0):
            bad(name, "must be a non-negative finite number")
    if p.k_x is not None and not (_number(p.k_x) and math.isfinite(p.k_x) and p.k_x >= 0):
        bad("k_x", "must be a non-negative finite number")
    # optional distances: None means the default, anything else must be a real distance
    for name in ("prohibitive_distance_m", "comm_range_m", "release_distance_m"):
        v = getattr(p, name)
        if v is not None and not (_number(v) and math.isfinite(v) and v > 0):
            bad(name, "must be a positive finite number (or unset for the default)")
    if not (_number(p.guard_margin_m) and math.isfinite(p.guard_margin_m)
            and p.guard_margin_m >= 0):
        bad("guard_margin_m", "must be a non-negative finite number")
    if not (_number(p.max_sector_rad) and 0 < p.max_sector_rad < 2 * math.pi):
        bad("max_sector_rad", "must be in (0, 2 pi)")
    if isinstance(p.critical_neighbours, bool) or \
            not isinstance(p.critical_neighbours, numbers.Integral) or p.critical_neighbours < 0:
        bad("critical_neighbours", "must be >= 0")
    if p.b <= p.a:
        bad("prohibitive_distance_m", "b must exceed the desired distance")


def preset(name: str, **overrides) -> Params:
    """Parameter set of a thesis experiment family, with overrides."""
    if name == "ch4.3.1":
        base = Params()
    elif name == "ch4.2.5":
        base = Params(k_x=5.0, k_theta=1.0)
    elif name == "ch4.3.3":
        base = Params(robot="nonholonomic", desired_distance_m=1.3, alert_distance_m=0.9,
                      k_x=1.0, k_theta=2.0, avoidance="slowdown")
    else:
        raise ValueError(f"unknown preset {name!r}; known: ch4.2.5, ch4.3.1, ch4.3.3")
    return replace(base, **overrides) if overrides else base


@dataclass(frozen=True)
class StartArea:
    """Initial placement square (Ch. 4.2.2): side and robot count."""
    side_m: float = 3.5               # Ch. 4.3.1
    robots: int = 50
    models: tuple = field(default=(P3DX,))


#: initial square side per family (Ch. 4.2.5: 7 m; Ch. 4.3.1: 3.5 m; Ch. 4.3.3: 3 m)
START_SIDE = {"ch4.2.5": 7.0, "ch4.3.1": 3.5, "ch4.3.3": 3.0}
