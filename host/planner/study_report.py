"""Tables and figures of a finished study (:mod:`host.planner.study`)."""
from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np

from .study_spec import task_key, tasks


def _stats(rows):
    mc = np.array([r["max_simultaneous_collisions"] for r in rows], dtype=float)
    ev = np.array([r["contact_events"] for r in rows], dtype=float)
    gap = np.array([r["closest_gap_m"] for r in rows if r["closest_gap_m"] is not None])
    st = [r["settling_step"] for r in rows]
    settled = [s for s in st if s is not None]
    el = np.array([r["E_l"] for r in rows], dtype=float)
    return {"trials": len(rows), "collision_free": int(np.sum(mc == 0)),
            "max_collisions_mean": float(mc.mean()), "max_collisions_max": float(mc.max()),
            "contact_events_mean": float(ev.mean()),
            "closest_gap_m": float(gap.min()) if len(gap) else None,
            "settling_mean": float(np.mean(settled)) if settled else None,
            "unsettled": len(st) - len(settled), "E_l_mean": float(el.mean()),
            "start_side_m_max": float(max(r["start_side_m"] for r in rows))}


def summarise(spec, results: dict) -> dict:
    """``results``: key -> trial result. Only this spec's trials are used."""
    by_cell: dict = {}
    for t in tasks(spec):
        r = results.get(task_key(t))
        if r is None:
            continue
        if t["part"] == "sweep":
            ck = ("sweep", tuple(t["cell"][k] for k in spec.axes))
        else:
            ck = ("area", t["set"], t["side_m"])
        by_cell.setdefault(ck, []).append(r)
    out = {"name": spec.name, "preset": spec.preset, "robots": spec.robots,
           "steps": spec.steps, "trials_per_cell": spec.trials, "seed": spec.seed,
           "model": spec.model, "start": spec.start, "params": spec.params,
           "sweep": None, "area": None}
    if spec.axes:
        cells = []
        for ck, rows in sorted((k, v) for k, v in by_cell.items() if k[0] == "sweep"):
            cells.append({"values": dict(zip(spec.axes, ck[1])), **_stats(rows)})
        out["sweep"] = {"side_m": spec.sweep_side, "axes": spec.axes, "cells": cells}
    if spec.area_sets:
        sets = []
        for si, s in enumerate(spec.area_sets):
            sides = []
            for side in spec.area_sides:
                rows = by_cell.get(("area", si, side), [])
                if rows:
                    sides.append({"side_m": side, **_stats(rows)})
            smallest = None
            for i, row in enumerate(sides):
                if all(r["collision_free"] == r["trials"] for r in sides[i:]):
                    smallest = row["side_m"]
                    break
            sets.append({"set": s, "sides": sides, "smallest_zero_collision_side_m": smallest})
        out["area"] = {"sides_m": spec.area_sides, "sets": sets}
    return out


def _f(v, nd=2):
    return "n/a" if v is None else f"{v:.{nd}f}"


def render(summary: dict) -> str:
    lines = [f"# Study {summary['name']}: {summary['robots']} robots ({summary['model']}), "
             f"{summary['steps']} steps, {summary['trials_per_cell']} trials per cell, "
             f"preset {summary['preset']}, start {summary['start']}, seed {summary['seed']}",
             "", f"fixed parameters: {json.dumps(summary['params'], sort_keys=True)}", ""]
    sw = summary["sweep"]
    if sw:
        axes = list(sw["axes"])
        lines.append(f"## Effect of {', '.join(axes)} at a {sw['side_m']:g} m start square")
        lines.append("")
        lines.append("| " + " | ".join(axes) + " | collision-free trials | max simultaneous "
                     "collisions mean (max) | contact events mean | closest gap m | settling "
                     "step mean (unsettled) | E_l mean |")
        lines.append("|" + "---|" * (len(axes) + 6))
        for c in sw["cells"]:
            vals = " | ".join(f"{c['values'][k]:g}" if isinstance(c["values"][k], (int, float))
                              else str(c["values"][k]) for k in axes)
            lines.append(f"| {vals} | {c['collision_free']}/{c['trials']} | "
                         f"{c['max_collisions_mean']:.1f} ({c['max_collisions_max']:.0f}) | "
                         f"{c['contact_events_mean']:.1f} | {_f(c['closest_gap_m'], 3)} | "
                         f"{_f(c['settling_mean'], 0)} ({c['unsettled']}) | "
                         f"{c['E_l_mean']:.2f} |")
        lines.append("")
    ar = summary["area"]
    if ar:
        lines.append("## Smallest start square with zero collisions")
        lines.append("")
        lines.append("| parameter set | " + " | ".join(f"{s:g} m" for s in ar["sides_m"])
                     + " | smallest zero-collision side |")
        lines.append("|---|" + "---|" * (len(ar["sides_m"]) + 1))
        for s in ar["sets"]:
            got = {r["side_m"]: r for r in s["sides"]}
            cells = []
            for side in ar["sides_m"]:
                r = got.get(side)
                cells.append("-" if r is None else
                             f"{r['collision_free']}/{r['trials']} free, max "
                             f"{r['max_collisions_max']:.0f}")
            name = ", ".join(f"{k} = {v}" for k, v in s["set"].items()) or "(fixed parameters)"
            best = s["smallest_zero_collision_side_m"]
            lines.append(f"| {name} | " + " | ".join(cells) + " | " +
                         (f"{best:g} m ({best * best:g} m^2)" if best is not None else
                          f"none up to {ar['sides_m'][-1]:g} m") + " |")
        lines.append("")
    return "\n".join(lines)


def write(spec, results, out: Path, figures: bool = True) -> dict:
    res = results if isinstance(results, dict) else {task_key(r["task"]): r for r in results}
    summary = summarise(spec, res)
    out = Path(out)
    _atomic(out / "summary.json", json.dumps(summary, indent=1, sort_keys=True))
    _atomic(out / "table.md", render(summary) + "\n")
    rows = [res[task_key(t)] for t in tasks(spec) if task_key(t) in res]
    tmp = out / ".trials.csv.tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        cols = ["part", "set", "side_m", "trial", "params", "start_side_m",
                "max_simultaneous_collisions", "contact_events", "closest_gap_m",
                "collisions_disappear_step", "settling_step", "E_l", "E_a"]
        w.writerow(cols)
        for r in rows:
            t = r["task"]
            w.writerow([t["part"], t.get("set", ""), t["side_m"], t["trial"],
                        json.dumps(t["params"], sort_keys=True), r["start_side_m"],
                        r["max_simultaneous_collisions"], r["contact_events"],
                        r["closest_gap_m"], r["collisions_disappear_step"],
                        r["settling_step"], r["E_l"], r["E_a"]])
    os.replace(tmp, out / "trials.csv")
    if figures:
        plot(summary, out)
    return summary


def _atomic(path: Path, text: str):
    tmp = path.with_name("." + path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def plot(summary: dict, out: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    made = []
    sw = summary["sweep"]
    if sw:
        axes = list(sw["axes"])
        for metric, label, fname in (("max_collisions_mean", "mean of max simultaneous "
                                      "collisions", "sweep_collisions.png"),
                                     ("settling_mean", "mean settling step", "sweep_settling.png")):
            fig, ax = plt.subplots(figsize=(6, 4.5))
            if len(axes) == 2:
                xs, ys = sw["axes"][axes[0]], sw["axes"][axes[1]]
                Z = np.full((len(ys), len(xs)), np.nan)
                for c in sw["cells"]:
                    v = c[metric]
                    Z[ys.index(c["values"][axes[1]]), xs.index(c["values"][axes[0]])] = \
                        np.nan if v is None else v
                im = ax.imshow(Z, origin="lower", aspect="auto", cmap="viridis")
                ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
                ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
                ax.set_xlabel(axes[0])
                ax.set_ylabel(axes[1])
                for (yi, xi), v in np.ndenumerate(Z):
                    if np.isfinite(v):
                        ax.text(xi, yi, f"{v:.1f}" if v < 100 else f"{v:.0f}", ha="center",
                                va="center", color="w", fontsize=8)
                fig.colorbar(im, ax=ax, label=label)
            else:
                first = axes[0]
                groups: dict = {}
                for c in sw["cells"]:
                    rest = tuple((k, c["values"][k]) for k in axes[1:])
                    groups.setdefault(rest, []).append((c["values"][first], c[metric]))
                for rest, pts in groups.items():
                    pts = sorted(pts)
                    ax.plot([p[0] for p in pts], [np.nan if p[1] is None else p[1] for p in pts],
                            "o-", label=", ".join(f"{k}={v:g}" for k, v in rest) or None)
                ax.set_xlabel(first)
                ax.set_ylabel(label)
                if len(groups) > 1:
                    ax.legend(fontsize=7)
            ax.set_title(f"{summary['name']}: {label}\n{summary['robots']} robots, "
                         f"{sw['side_m']:g} m start square", fontsize=9)
            fig.tight_layout()
            fig.savefig(out / fname, dpi=110)
            plt.close(fig)
            made.append(fname)
    ar = summary["area"]
    if ar:
        fig, ax = plt.subplots(figsize=(6, 4.5))
        for s in ar["sets"]:
            xs = [r["side_m"] for r in s["sides"]]
            ys = [r["collision_free"] / r["trials"] for r in s["sides"]]
            ax.plot(xs, ys, "o-", label=", ".join(f"{k}={v}" for k, v in s["set"].items())
                    or "fixed parameters")
        ax.set_xlabel("start square side (m)")
        ax.set_ylabel("fraction of collision-free trials")
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(f"{summary['name']}: collision-free trials against the start area",
                     fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / "area.png", dpi=110)
        plt.close(fig)
        made.append("area.png")
    return made
