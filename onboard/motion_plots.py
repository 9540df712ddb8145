"""Figures of the motion tests, like thesis Figs. 2.3-2.10 (matplotlib, Agg backend).

| test | files |
|---|---|
| linear | ``fig2_3_linear.png`` (velocity; acceleration by differences and Eq. 2.1), ``fig2_4_linear_accumulated.png`` |
| rotational | ``fig2_5_rotational.png``, ``fig2_6_rotational_accumulated.png`` |
| mixed | ``fig2_7_mixed_linear.png``, ``fig2_8_mixed_angular.png``, ``fig2_9_mixed_trajectory.png`` |
| delay | ``fig2_10_delay.png`` |
"""
from __future__ import annotations

import os

import numpy as np

UNITS = {"v": ("velocity [mm/s]", "acceleration [mm/s$^2$]", "v_mmps", "v_cmd_mmps", "a_mmps2",
               "a_accum_mmps2", "a_cmd_mmps2"),
         "w": ("rotational velocity [deg/s]", "angular acceleration [deg/s$^2$]", "w_degps",
               "w_cmd_degps", "alpha_degps2", "alpha_accum_degps2", "alpha_cmd_degps2")}


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _col(rows, key):
    return np.array([r.get(key, np.nan) if r.get(key, "") != "" else np.nan for r in rows], float)


def _style(ax, xlabel, ylabel, title=None):
    """Axis labels, a light grid and the legend (call after everything is plotted)."""
    if xlabel:
        ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)


def _save(plt, fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _program_rows(rows):
    n = max(int(r["stage"]) for r in rows)
    return [r for r in rows if int(r["stage"]) < n] or rows


def velocity_figure(path, rows, axis, title):
    plt = _plt()
    ylab_v, ylab_a, kv, kc, ka, kacc, kac = UNITS[axis]
    t = _col(rows, "t_s")
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    ax1.plot(t, _col(rows, kc), "k--", lw=1.2, label="setting (commanded)")
    ax1.plot(t, _col(rows, kv), "b-", lw=1.0, label="real (SIP)")
    _style(ax1, None, ylab_v, title)
    ax2.plot(t, _col(rows, ka), color="0.6", lw=0.7, label="real, by differences")
    ax2.plot(t, _col(rows, kacc), "r-", lw=1.2, label="accumulated average (Eq. 2.1)")
    ax2.plot(t, _col(rows, kac), "k--", lw=1.2, label="setting")
    _style(ax2, "time [s]", ylab_a)
    return _save(plt, fig, path)


def accumulated_figure(path, rows, axis, title):
    plt = _plt()
    _, ylab_a, _, _, _, kacc, kac = UNITS[axis]
    rows = _program_rows(rows)
    t, acc, cmd = _col(rows, "t_s"), _col(rows, kacc), _col(rows, kac)
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(t, cmd, "k--", lw=1.2, label="setting")
    ax.plot(t, acc, "r-", lw=1.2, label="accumulated average (Eq. 2.1)")
    lim = 2.0 * max(1.0, float(np.nanmax(np.abs(cmd))) if np.isfinite(cmd).any() else 1.0)
    ax.set_ylim(-lim, lim)
    _style(ax, "time [s]", ylab_a, title)
    return _save(plt, fig, path)


def trajectory_figure(path, rows, title):
    plt = _plt()
    rows = _program_rows(rows)
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(_col(rows, "odo_x_mm"), _col(rows, "odo_y_mm"), "b-", lw=1.5,
            label="odometry (encoders)")
    ax.plot(_col(rows, "eq22_x_mm"), _col(rows, "eq22_y_mm"), "r--", lw=1.2,
            label="integrated from the real velocity (Eq. 2.2)")
    ax.plot(_col(rows, "ideal_x_mm"), _col(rows, "ideal_y_mm"), "k:", lw=1.2,
            label="integrated from the commanded velocity")
    tx = _col(rows, "true_x_mm")
    if np.isfinite(tx).any():
        ax.plot(tx, _col(rows, "true_y_mm"), "g-", lw=0.8, alpha=0.7, label="ground truth (simulator)")
    ax.set_aspect("equal", adjustable="datalim")
    _style(ax, "x [mm]", "y [mm]", title)
    return _save(plt, fig, path)


def delay_figure(path, rows, summary):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4.5))
    styles = {("without", "warm"): ("0.6", "warm motors (step reversed)"),
              ("with", "warm"): ("0.75", None),
              ("without", "fresh"): ("tab:red", "fresh enable, no standing command"),
              ("with", "fresh"): ("tab:blue", "fresh enable, standing command")}
    lat = summary["latency_s"]
    for (trial, kind), (color, label) in styles.items():
        sel = [r for r in rows if r["trial"] == trial and r["step"] == kind]
        if not sel:
            continue
        sign = -1.0 if kind == "warm" else 1.0
        ax.plot(_col(sel, "t_s"), sign * _col(sel, "v_mmps"), "--" if trial == "with" else "-",
                color=color, lw=2.0 if kind == "fresh" else 1.2, label=label)
        x = lat.get(f"{trial}_{kind}")
        if x is not None and kind == "fresh":
            ax.axvline(x, color=color, ls=":", lw=1)
    ax.axhline(summary["level_mmps"], color="k", ls="--", lw=0.8, label="10 % of the step")
    d0 = summary["startup_delay_without_standing_command_s"]
    d1 = summary["startup_delay_with_standing_command_s"]
    fmt = lambda x: "n/a" if x is None else f"{x:.2f} s"  # noqa: E731
    ax.set_xlim(left=-0.1)
    _style(ax, "time since the step command [s]", "velocity [mm/s]",
           f"Start-up response delay: {fmt(d0)} without, {fmt(d1)} with the standing command")
    return _save(plt, fig, path)


def figures(out_dir, name, rows, summary) -> list[str]:
    p = lambda f: os.path.join(out_dir, f)  # noqa: E731
    if name == "linear":
        return [velocity_figure(p("fig2_3_linear.png"), rows, "v", "Linear test: real vs setting"),
                accumulated_figure(p("fig2_4_linear_accumulated.png"), rows, "v",
                                   "Linear test: setting vs accumulated average acceleration")]
    if name == "rotational":
        return [velocity_figure(p("fig2_5_rotational.png"), rows, "w",
                                "Rotational test: real vs setting"),
                accumulated_figure(p("fig2_6_rotational_accumulated.png"), rows, "w",
                                   "Rotational test: setting vs accumulated average acceleration")]
    if name == "mixed":
        return [velocity_figure(p("fig2_7_mixed_linear.png"), rows, "v",
                                "Mixed test: linear velocity and acceleration"),
                velocity_figure(p("fig2_8_mixed_angular.png"), rows, "w",
                                "Mixed test: angular velocity and acceleration"),
                trajectory_figure(p("fig2_9_mixed_trajectory.png"), rows,
                                  "Mixed test: trajectory comparison")]
    if name == "delay":
        return [delay_figure(p("fig2_10_delay.png"), rows, summary)]
    raise ValueError(f"no figures for {name!r}")
