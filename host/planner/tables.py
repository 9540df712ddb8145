"""Tables 4.1-4.8 of the dissertation, regenerated and printed beside the
thesis's numbers: ``python -m host.planner.tables [--trials 12] [--steps 2000]
[--quick] [--json OUT.json] [--only 4.4,4.5]``.

Mapping of the thesis's "Control Law I / II" (Tables 4.1-4.3): Ch. 4.2.5 gives
"the number of critical connections for Control Law I" (k = 6) and
k_degree = k_cover = 1, R_c = 6 m, the parameters of Poduri's
constrained-coverage law, which (4.8) generalises; so Law I = (4.8) and
Law II = (4.7). UNCONFIRMED: the thesis does not state the mapping.
Tables 4.1-4.3 use the Ch. 4.2.5 parameters (k_x = k_y = 5, k_theta = 1,
7 m x 7 m start) without collision avoidance; the robot kind is not stated
there, nonholonomic robots (the chapter's subject) are used.
"""
from __future__ import annotations

import argparse
import json
import sys

from mrobot_common import cliargs

from . import cli_common, tables_energy
from .experiment import run_experiment
from .jsonsafe import clean
from .params import START_SIDE, preset

# --- the thesis's numbers ------------------------------------------------------
#: Tables 4.1-4.3 (Ch. 4.2.5): (law label, neighbourhood, order) ->
#: (number of maximum collisions, collisions disappear at step; None = "N/A")
THESIS_COLLISIONS = {
    # Table 4.1 (n = 1)
    ("I", "range", 1): (21, None), ("II", "range", 1): (18, None),
    ("I", "gabriel", 1): (4, 190), ("II", "gabriel", 1): (12, 171),
    # Table 4.2 (n = 2)
    ("I", "range", 2): (17, 834), ("II", "range", 2): (20, 569),
    ("I", "gabriel", 2): (2, 29), ("II", "gabriel", 2): (7, 242),
    # Table 4.3 (n = 3)
    ("I", "range", 3): (13, 895), ("II", "range", 3): (26, 887),
    ("I", "gabriel", 3): (9, None), ("II", "gabriel", 3): (4, 223),
}
LAW_OF_LABEL = {"I": "4.8", "II": "4.7"}

#: Tables 4.4-4.7: settling time (steps), (law, collision avoidance applied)
THESIS_SETTLING = {
    "4.4": {"robot": "holonomic", "avoidance": "slowdown",
            "rows": {("4.7", False): 171, ("4.7", True): 356, ("4.8", False): 148, ("4.8", True): 263}},
    "4.5": {"robot": "nonholonomic", "avoidance": "slowdown",
            "rows": {("4.7", False): 655, ("4.7", True): 672, ("4.8", False): 562, ("4.8", True): 685}},
    "4.6": {"robot": "holonomic", "avoidance": "layered",
            "rows": {("4.7", False): 171, ("4.7", True): 231, ("4.8", False): 148, ("4.8", True): 273}},
    "4.7": {"robot": "nonholonomic", "avoidance": "layered",
            "rows": {("4.7", False): 655, ("4.7", True): 668, ("4.8", False): 562, ("4.8", True): 172}},
}
#: Ch. 4.3.1/4.3.2: collisions without / with collision avoidance, per robot kind and law:
#: (text, most simultaneous collisions (lo, hi), collisions end within this many steps)
THESIS_COLLISION_CLAIMS = {
    ("holonomic", "4.7"): ("up to 4 collisions at some moments, within the first 300 steps",
                           (0, 4), 300),
    ("holonomic", "4.8"): ("1 to 2 collisions consistently across the trials, within the "
                           "first 200 steps", (1, 2), 200),
    ("nonholonomic", "4.7"): ("up to 8 collisions over time", (0, 8), None),
    ("nonholonomic", "4.8"): ("1 to 2 collisions over the whole deployment", (1, 2), None),
}
THESIS_AVOIDED = ("collisions completely avoided across the trials", (0, 0), None)

#: Table 4.8 (Ch. 4.4.3): average energy, law (4.7): slowing down only vs combined
THESIS_ENERGY = {"slowdown": 27.1668, "layered": 19.2033, "saving": 0.293,
                 "calibration": {"slowdown": (15.1323, 13.8466, 1.0929),
                                 "layered": (9.2785, 6.9163, 1.3415)}}


def _fmt(v, nd=0):
    if v is None:
        return "N/A"
    return f"{v:.{nd}f}"


class Runner:
    def __init__(self, trials, steps, robots, seed, jobs, progress, plots=None):
        self.trials, self.steps, self.robots = trials, steps, robots
        self.seed, self.jobs, self.progress = seed, jobs, progress
        self.plots = plots
        self.cache = {}

    def run(self, family, start="random", side=None, **kw):
        side = START_SIDE[family] if side is None else side
        key = (family, start, side, tuple(sorted(kw.items())))
        if key not in self.cache:
            p = preset(family, **kw)
            rep, arrays, m = run_experiment(p, self.trials, self.robots, self.steps, self.seed,
                                            side=side, start=start, jobs=self.jobs,
                                            progress=False, label=str(kw))
            if self.plots:
                self._plot(family, start, p, arrays, m)
            if self.progress:
                print(f"done {family} side {side:g} m {kw} in {rep['wall_time_s']:.1f} s",
                      file=sys.stderr, flush=True)
            self.cache[key] = rep
        return self.cache[key]


    def _plot(self, family, start, p, arrays, m):
        import os

        import numpy as np

        from . import plots
        os.makedirs(self.plots, exist_ok=True)
        tag = (f"{family}_{start}_law{p.law}_{p.neighbourhood}_c{p.order:g}_{p.avoidance}_"
               f"{p.robot}")
        x, y, th, _, depth, _ = arrays[0]
        plots.final_configuration(os.path.join(self.plots, f"{tag}_final.png"), x[-1], y[-1],
                                  m.radius_m, depth=depth if p.avoidance == "layered" else None,
                                  title=tag)
        plots.average_distance(os.path.join(self.plots, f"{tag}_avgdist.png"),
                               np.stack([arrays[t][3] for t in sorted(arrays)]), p.dt, p.a,
                               title=tag)


def table_collisions(r: Runner, order: int, robot="nonholonomic"):
    rows = []
    for label in ("I", "II"):
        for nb in ("range", "gabriel"):
            rep = r.run("ch4.2.5", law=LAW_OF_LABEL[label], neighbourhood=nb, order=float(order),
                        avoidance="none", robot=robot)
            s = rep["summary"]
            tmax, tdis = THESIS_COLLISIONS[(label, nb, order)]
            dis = [t["collisions_disappear_step"] for t in rep["per_trial"]]
            rows.append({"law": label, "equation": LAW_OF_LABEL[label], "neighbourhood": nb,
                         "order": order, "thesis_max": tmax, "thesis_disappear": tdis,
                         "max": s["max_simultaneous_collisions"]["max"],
                         "mean_max": s["max_simultaneous_collisions"]["mean"],
                         "disappear_mean": sum(dis) / len(dis),
                         "disappear_max": max(dis), "steps": r.steps})
    return rows


def _collision_figures(rep):
    per = [t["max_simultaneous_collisions"] for t in rep["per_trial"]]
    ends = [t["collisions_disappear_step"] for t in rep["per_trial"]]
    return {"max": max(per), "min": min(per), "mean": sum(per) / len(per),
            "trials_with": sum(1 for v in per if v > 0), "last_step_max": max(ends),
            "closest_gap_m": rep["summary"]["closest_gap_m"]["min"]}


#: the four start areas of Ch. 4.2.2 (squares, m)
START_AREAS = (5.0, 6.0, 7.0, 8.0)


def start_areas(r: Runner, order=2, robot="nonholonomic", sides=START_AREAS):
    """Collisions of Tables 4.1-4.3's configurations (Ch. 4.2.5 parameters, no avoidance)
    in each of the four start squares of Ch. 4.2.2 (the thesis reports only 7 m)."""
    rows = []
    for label in ("I", "II"):
        for nb in ("range", "gabriel"):
            for side in sides:
                rep = r.run("ch4.2.5", side=side, law=LAW_OF_LABEL[label], neighbourhood=nb,
                            order=float(order), avoidance="none", robot=robot)
                c = _collision_figures(rep)
                rows.append({"law": label, "equation": LAW_OF_LABEL[label], "neighbourhood": nb,
                             "order": order, "side_m": side,
                             "start_side_m_max": max(t["start_side_m"] for t in rep["per_trial"]),
                             "max": c["max"], "mean": c["mean"], "trials_with": c["trials_with"],
                             "disappear_max": c["last_step_max"],
                             "settling_mean": rep["summary"]["settling_step"].get("mean"),
                             "thesis_max_7m": THESIS_COLLISIONS[(label, nb, order)][0]
                             if side == 7.0 and order in (1, 2, 3) else None})
    return rows


def render_areas(rows) -> str:
    lines = ["Start areas of Ch. 4.2.2: collisions without avoidance (Ch. 4.2.5 parameters; "
             "the thesis reports 7 m only)",
             "law eq   neighbourhood  side m  max (mean)  trials with  last collision step  "
             "thesis max (7 m)"]
    for w in rows:
        lines.append(f"{w['law']:3s} {w['equation']:4s} {w['neighbourhood']:13s}  {w['side_m']:5.1f}"
                     f"  {w['max']:3.0f} ({w['mean']:4.1f})  {w['trials_with']:11d}  "
                     f"{w['disappear_max']:19d}  {_fmt(w['thesis_max_7m']):>8s}")
    return "\n".join(lines)


def table_settling(r: Runner, name: str, no_guard: bool = False):
    """Settling steps of Table 4.4-4.7 with the braking guard and, with ``no_guard``,
    with the thesis's collision avoidance I alone; collisions beside the thesis's claims."""
    spec = THESIS_SETTLING[name]
    rows = []
    for (law, applied), thesis in spec["rows"].items():
        av = spec["avoidance"] if applied else "none"
        rep = r.run("ch4.3.1", law=law, avoidance=av, robot=spec["robot"])
        s = rep["summary"]
        claim = THESIS_AVOIDED if applied else THESIS_COLLISION_CLAIMS[(spec["robot"], law)]
        row = {"law": law, "avoidance": av, "robot": spec["robot"], "thesis": thesis,
               "settling_mean": s["settling_step"].get("mean"),
               "unsettled": s["settling_step"].get("missing", 0),
               "max_collisions": s["max_simultaneous_collisions"]["max"],
               "closest_gap_m": s["closest_gap_m"]["min"],
               "collisions": _collision_figures(rep),
               "thesis_claim": claim[0], "thesis_claim_range": claim[1],
               "thesis_claim_within_steps": claim[2]}
        if no_guard:
            if applied:
                ng = r.run("ch4.3.1", law=law, avoidance=av, robot=spec["robot"], guard=False)
                row["no_guard"] = {"settling_mean": ng["summary"]["settling_step"].get("mean"),
                                   "unsettled": ng["summary"]["settling_step"].get("missing", 0),
                                   "collisions": _collision_figures(ng)}
            else:                        # the guard acts only with collision avoidance
                row["no_guard"] = {"settling_mean": row["settling_mean"],
                                   "unsettled": row["unsettled"],
                                   "collisions": row["collisions"]}
        rows.append(row)
    return rows


def table_energy(r: Runner, robot: str):
    out = {"robot": robot}
    for av in ("slowdown", "layered"):
        rep = r.run("ch4.3.1", law="4.7", avoidance=av, robot=robot)
        s = rep["summary"]
        out[av] = {"energy": s["energy"]["mean"], "E_l": s["E_l"]["mean"], "E_a": s["E_a"]["mean"],
                   "w_a": rep["w_a"], "calibration": rep["w_a_calibration"],
                   "max_collisions": s["max_simultaneous_collisions"]["max"]}
    out["saving"] = 1.0 - out["layered"]["energy"] / out["slowdown"]["energy"]
    # the same comparison with one common weight (that of the slowdown calibration)
    w = out["slowdown"]["w_a"]
    e_s = out["slowdown"]["E_l"] + w * out["slowdown"]["E_a"]
    e_l = out["layered"]["E_l"] + w * out["layered"]["E_a"]
    out["saving_common_w_a"] = 1.0 - e_l / e_s
    out["thesis"] = THESIS_ENERGY
    return out


def collision_sweep(r: Runner, orders=(1.0, 2.0, 3.0), starts=("random", "hex"),
                    robots=("holonomic", "nonholonomic")):
    """Every configuration with collision avoidance: law x neighbourhood x order x
    avoidance x robot kind x start (random placement and densest hexagonal)."""
    rows = []
    for start in starts:
        for robot in robots:
            for av in ("slowdown", "layered"):
                for law in ("4.7", "4.8"):
                    for nb in ("gabriel", "range"):
                        for c in orders:
                            rep = r.run("ch4.3.1", start=start, law=law, neighbourhood=nb,
                                        order=c, avoidance=av, robot=robot)
                            s = rep["summary"]
                            rows.append({"start": start, "robot": robot, "avoidance": av,
                                         "law": law, "neighbourhood": nb, "order": c,
                                         "max_collisions": s["max_simultaneous_collisions"]["max"],
                                         "contact_events": s["contact_events"]["max"],
                                         "closest_gap_m": s["closest_gap_m"]["min"],
                                         "settling_mean": s["settling_step"].get("mean"),
                                         "unsettled": s["settling_step"].get("missing", 0),
                                         "start_side_m": rep["per_trial"][0]["start_side_m"]})
    return rows


def render_sweep(rows) -> str:
    lines = ["Collision sweep (every configuration with avoidance; max over trials)",
             "start  robot         avoidance law neighbourhood c  max-coll events closest-gap settling"]
    for w in rows:
        lines.append(f"{w['start']:6s} {w['robot']:13s} {w['avoidance']:9s} {w['law']:3s} "
                     f"{w['neighbourhood']:13s} {w['order']:<2g} {w['max_collisions']:8.0f} "
                     f"{w['contact_events']:6.0f} {w['closest_gap_m']:11.3f} "
                     f"{_fmt(w['settling_mean']):>8s}")
    total = sum(w["max_collisions"] for w in rows)
    lines.append(f"configurations: {len(rows)}, with any collision: "
                 f"{sum(1 for w in rows if w['max_collisions'] > 0)} (sum of maxima {total:.0f})")
    return "\n".join(lines)


def _coll(c):
    return (f"{c['max']:.0f} (per trial {c['min']:.0f}-{c['max']:.0f}, {c['trials_with']} "
            f"trials, last at step {c['last_step_max']})" if c["max"] else "0")


def render_settling(key, rows) -> list[str]:
    spec = THESIS_SETTLING[key]
    ng = "no_guard" in rows[0]
    lines = [f"Table {key}: settling time (steps), {spec['robot']}, avoidance {spec['avoidance']}"
             + ("; 'CA I alone' = the thesis's slowing down without the braking guard"
                if ng else "")]
    lines.append("law  avoidance  thesis  measured" + ("  CA I alone" if ng else "")
                 + "  (unsettled trials, closest gap m)")
    for row in rows:
        line = (f"{row['law']:4s} {row['avoidance']:9s}  {row['thesis']:6d}  "
                f"{_fmt(row['settling_mean']):>8s}")
        if ng:
            line += f"  {_fmt(row['no_guard']['settling_mean']):>10s}"
        line += f"  ({row['unsettled']}, {row['closest_gap_m']:.3f})"
        lines.append(line)
    lines.append("collisions (most simultaneous pairs; thesis | measured"
                 + (" | CA I alone)" if ng else ")"))
    for row in rows:
        line = (f"{row['law']:4s} {row['avoidance']:9s}  thesis: {row['thesis_claim']} | "
                f"measured: {_coll(row['collisions'])}")
        if ng:
            line += f" | CA I alone: {_coll(row['no_guard']['collisions'])}"
        lines.append(line)
    lines.append("")
    return lines


def render(res: dict) -> str:
    lines = []
    for n in (1, 2, 3):
        key = f"4.{n}"
        if key not in res:
            continue
        lines.append(f"Table {key}: collisions, order n = {n} (no avoidance; thesis | measured)")
        lines.append("law eq   neighbourhood  max collisions (thesis|max|mean)  disappear step (thesis|mean|max)")
        for row in res[key]:
            lines.append(f"{row['law']:3s} {row['equation']:4s} {row['neighbourhood']:13s}  "
                         f"{_fmt(row['thesis_max']):>6s} | {row['max']:4.0f} | {row['mean_max']:5.1f}"
                         f"                {_fmt(row['thesis_disappear']):>5s} | "
                         f"{row['disappear_mean']:6.0f} | {row['disappear_max']:4.0f}")
        lines.append("")
    for key in ("4.4", "4.5", "4.6", "4.7"):
        if key not in res:
            continue
        lines += render_settling(key, res[key])
    for key in ("4.8-holonomic", "4.8-nonholonomic"):
        if key not in res:
            continue
        e = res[key]
        lines.append(f"Table 4.8: energy, law (4.7), {e['robot']} (thesis | measured)")
        lines.append(f"slowing down only       {THESIS_ENERGY['slowdown']:8.4f} | {e['slowdown']['energy']:8.4f}"
                     f"  (w_a {e['slowdown']['w_a']:.4f})")
        lines.append(f"combined (layer+slow)   {THESIS_ENERGY['layered']:8.4f} | {e['layered']['energy']:8.4f}"
                     f"  (w_a {e['layered']['w_a']:.4f})")
        lines.append(f"saving                  {THESIS_ENERGY['saving'] * 100:7.1f}% | {e['saving'] * 100:7.1f}%"
                     f"  (with one common w_a: {e['saving_common_w_a'] * 100:.1f}%)")
        lines.append("")
    return "\n".join(lines)


TABLES = ("4.1", "4.2", "4.3", "4.4", "4.5", "4.6", "4.7", "4.8")


def build_parser():
    ap = argparse.ArgumentParser(prog="python -m host.planner.tables",
                                 description="Regenerate Tables 4.1-4.8 beside the thesis.",
                                 epilog="exit codes: 0 done, 1 cannot write --json, "
                                        "2 usage error")
    ap.add_argument("--trials", type=cliargs.int_range(1, 10000), default=12)
    ap.add_argument("--steps", type=cliargs.int_range(1, 10**6), default=2000)
    ap.add_argument("--robots", type=cliargs.int_range(1, 10000), default=50)
    ap.add_argument("--seed", type=cli_common.seed, default=1)
    ap.add_argument("--jobs", type=cli_common.jobs, default=None,
                    help="worker processes (default: all cores)")
    ap.add_argument("--quick", action="store_true", help="3 trials (overrides --trials)")
    ap.add_argument("--only", default=",".join(TABLES),
                    help="comma-separated table numbers (default: all)")
    ap.add_argument("--no-guard", action="store_true",
                    help="Tables 4.4-4.7: also run the thesis's collision avoidance I alone "
                         "(without the braking guard) beside the guarded version")
    ap.add_argument("--energy-variants", action="store_true",
                    help="Table 4.8: every release rule / parameter variant of the "
                         "investigation (see tables_energy.py)")
    ap.add_argument("--areas", action="store_true",
                    help="collisions in the four start squares of Ch. 4.2.2 (5, 6, 7, 8 m)")
    ap.add_argument("--sweep", action="store_true",
                    help="also run the collision sweep over every configuration with avoidance")
    ap.add_argument("--sweep-only", action="store_true", help="only the collision sweep")
    ap.add_argument("--sweep-robots", default="holonomic,nonholonomic",
                    help="robot kinds of the sweep (comma-separated)")
    ap.add_argument("--collisions-robot", choices=["holonomic", "nonholonomic"],
                    default="nonholonomic", help="robot kind of Tables 4.1-4.3 (not stated)")
    ap.add_argument("--plots", metavar="DIR", help="figures of every configuration run")
    ap.add_argument("--json", metavar="OUT.json")
    ap.add_argument("--quiet", action="store_true")
    return ap


def main(argv=None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    trials = 3 if a.quick else a.trials
    want = [] if a.sweep_only else [t.strip() for t in a.only.split(",") if t.strip()]
    bad = [t for t in want if t not in TABLES]
    if bad:
        ap.error(f"--only: unknown table(s) {', '.join(map(repr, bad))} "
                 f"(known: {', '.join(TABLES)})")
    if not want and not (a.sweep or a.sweep_only or a.areas):
        ap.error("--only: no table given")
    sweep_robots = [k.strip() for k in a.sweep_robots.split(",") if k.strip()]
    if not sweep_robots or any(k not in ("holonomic", "nonholonomic") for k in sweep_robots):
        ap.error(f"--sweep-robots {a.sweep_robots!r}: a comma-separated list of holonomic, "
                 f"nonholonomic")
    cli_common.check_outputs(ap, files=[("--json", a.json)], dirs=[("--plots", a.plots)])
    r = Runner(trials, a.steps, a.robots, a.seed, a.jobs, not a.quiet, a.plots)
    res = {"trials": trials, "steps": a.steps, "robots": a.robots, "seed": a.seed}
    for t in want:
        if t in ("4.1", "4.2", "4.3"):
            res[t] = table_collisions(r, int(t[-1]), a.collisions_robot)
        elif t in THESIS_SETTLING:
            res[t] = table_settling(r, t, no_guard=a.no_guard)
        else:
            for robot in ("holonomic", "nonholonomic"):
                res[f"4.8-{robot}"] = table_energy(r, robot)
            if a.energy_variants:
                res["4.8-variants"] = tables_energy.energy_variants(r)
    if a.areas:
        res["areas"] = start_areas(r, robot=a.collisions_robot)
    if a.sweep or a.sweep_only:
        res["sweep"] = collision_sweep(r, robots=tuple(sweep_robots))
    print(render(res))
    if "4.8-variants" in res:
        print(tables_energy.render_variants(res["4.8-variants"]))
        print()
    if "areas" in res:
        print(render_areas(res["areas"]))
        print()
    if "sweep" in res:
        print(render_sweep(res["sweep"]))
    if a.json:
        try:
            with open(a.json, "w") as f:
                json.dump(clean(res), f, indent=1, allow_nan=False)
        except OSError as e:
            print(f"error: --json {a.json}: {e}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
