"""Table 4.8 investigated: which release rule or parameter choice reproduces the
thesis's 29.3 % energy saving of layer-by-layer spreading out (Ch. 4.4.3)?

``python -m host.planner.tables --only 4.8 --energy-variants`` runs every variant
below for the slowing-down-only strategy and the combined strategy (law 4.7,
Ch. 4.3.1 parameters) on holonomic and nonholonomic robots and prints the saving
three ways: the thesis's (each strategy's total with its own calibrated w_a), with
one common w_a (the slowing-down calibration's), and of E_l and E_a separately.
"""
from __future__ import annotations

from .params import preset

A = preset("ch4.3.1").a

#: (label, overrides of both strategies, overrides of the combined strategy only, side)
VARIANTS = [
    ("default: braking guard, release at a/2, latched", {}, {}, None),
    ("thesis CA I alone (no guard), release at a/2", {"guard": False}, {}, None),
    ("no guard, release at a/4", {"guard": False}, {"release_distance_m": 0.25 * A}, None),
    ("no guard, release at 3a/4", {"guard": False}, {"release_distance_m": 0.75 * A}, None),
    ("no guard, release at a", {"guard": False}, {"release_distance_m": 1.0 * A}, None),
    ("no guard, release when the outer neighbours are released", {"guard": False},
     {"release_rule": "released"}, None),
    ("no guard, release at a/2, not latched", {"guard": False}, {"release_latch": False}, None),
    ("no guard, release at 3a/4, not latched", {"guard": False},
     {"release_distance_m": 0.75 * A, "release_latch": False}, None),
    ("no guard, release at 0.9a, not latched", {"guard": False},
     {"release_distance_m": 0.9 * A, "release_latch": False}, None),
    ("no guard, release at a, not latched", {"guard": False},
     {"release_distance_m": 1.0 * A, "release_latch": False}, None),
    ("guard, release at a, not latched", {},
     {"release_distance_m": 1.0 * A, "release_latch": False}, None),
    ("no guard, uniform weights 1/|N_i|", {"guard": False, "weights": "uniform"}, {}, None),
    ("no guard, 7 m start square", {"guard": False}, {}, 7.0),
]


def _saving(a, b):
    return None if not a else 1.0 - b / a


def energy_variants(r, robots=("holonomic", "nonholonomic")):
    rows = []
    for robot in robots:
        for label, both, comb, side in VARIANTS:
            s = r.run("ch4.3.1", side=side, law="4.7", avoidance="slowdown", robot=robot,
                      **both)
            c = r.run("ch4.3.1", side=side, law="4.7", avoidance="layered", robot=robot,
                      **both, **comb)
            es, ec = s["summary"], c["summary"]
            w = s["w_a"]
            row = {"robot": robot, "variant": label, "overrides": {**both, **comb},
                   "side_m": side,
                   "slowdown": {"energy": es["energy"]["mean"], "E_l": es["E_l"]["mean"],
                                "E_a": es["E_a"]["mean"], "w_a": s["w_a"],
                                "max_collisions": es["max_simultaneous_collisions"]["max"],
                                "final_distance_m": es["final_mean_distance_m"]["mean"],
                                "settling_mean": es["settling_step"].get("mean"),
                                "unsettled": es["settling_step"].get("missing", 0)},
                   "layered": {"energy": ec["energy"]["mean"], "E_l": ec["E_l"]["mean"],
                               "E_a": ec["E_a"]["mean"], "w_a": c["w_a"],
                               "max_collisions": ec["max_simultaneous_collisions"]["max"],
                               "final_distance_m": ec["final_mean_distance_m"]["mean"],
                               "settling_mean": ec["settling_step"].get("mean"),
                               "unsettled": ec["settling_step"].get("missing", 0),
                               "held_final": c["summary"].get("held_final", {}).get("mean")}}
            row["saving"] = _saving(row["slowdown"]["energy"], row["layered"]["energy"])
            row["saving_common_w_a"] = _saving(
                row["slowdown"]["E_l"] + w * row["slowdown"]["E_a"],
                row["layered"]["E_l"] + w * row["layered"]["E_a"])
            row["saving_E_l"] = _saving(row["slowdown"]["E_l"], row["layered"]["E_l"])
            row["saving_E_a"] = _saving(row["slowdown"]["E_a"], row["layered"]["E_a"])
            rows.append(row)
    return rows


def _pct(v):
    return "   n/a" if v is None else f"{v * 100:6.1f}"


def render_variants(rows) -> str:
    from .tables import THESIS_ENERGY
    cal = THESIS_ENERGY["calibration"]
    el = 1 - cal["layered"][0] / cal["slowdown"][0]
    ea = 1 - cal["layered"][1] / cal["slowdown"][1]
    lines = ["Table 4.8 variants: energy saving of the combined strategy over slowing down only "
             "(law 4.7), %",
             f"thesis: {THESIS_ENERGY['saving'] * 100:.1f} % (own w_a per strategy); its "
             f"calibration trials: E_l {el * 100:.1f} %, E_a {ea * 100:.1f} %",
             "final distance = mean inter-neighbour distance at the last step (a = 3 m); "
             "held = robots still held at the end (combined)",
             "robot         own w_a  common w_a   E_l    E_a  max coll. slow/comb  final dist. "
             "slow/comb  held  variant"]
    for w in rows:
        s, c = w["slowdown"], w["layered"]
        held = c.get("held_final")
        lines.append(f"{w['robot']:13s} {_pct(w['saving'])}   {_pct(w['saving_common_w_a'])}  "
                     f"{_pct(w['saving_E_l'])} {_pct(w['saving_E_a'])}   "
                     f"{s['max_collisions']:4.0f} / {c['max_collisions']:<4.0f}"
                     f"       {s['final_distance_m']:5.2f} / {c['final_distance_m']:<5.2f}"
                     f"     {'n/a' if held is None else f'{held:4.1f}'}  {w['variant']}")
    return "\n".join(lines)
