"""The figures of ``python -m host.replay plot`` (matplotlib, Agg): see :mod:`host.replay.plot`
for what each shows. One style throughout: a colour per robot, ground truth thick and
light, fused poses solid, odometry dashed, times in seconds after the log's first record.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from host.replay import logread, schema, series  # noqa: E402
from host.replay.foxglove import ROBOT_COLORS  # noqa: E402

STYLE = {"figure.dpi": 110, "axes.grid": True, "grid.alpha": 0.3, "font.size": 9,
         "axes.titlesize": 10, "legend.fontsize": 8, "axes.spines.top": False,
         "axes.spines.right": False}
TRUTH = dict(lw=3.0, alpha=0.35, ls="-")
FUSED = dict(lw=1.3, ls="-")
ODOM = dict(lw=1.0, ls="--")
CMD = dict(lw=1.0, ls=":", color="0.2")


def color(rid: int):
    return ROBOT_COLORS[rid % len(ROBOT_COLORS)]


def _save(fig, out: Path, name: str) -> Path:
    path = out / name
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _source_legend(ax, items):
    from matplotlib.lines import Line2D
    handles = [Line2D([], [], color="0.3", **style, label=label) for label, style in items]
    ax.legend(handles=handles, loc="best")


def trajectories(s: series.Series, out: Path):
    robots = sorted(set(s.robots("truth")) | set(s.robots("odometry")) | set(s.robots("fused")))
    if not robots:
        return None
    fig, ax = plt.subplots(figsize=(7, 6))
    items, own_frame = [], False
    for rid in robots:
        c, truth = color(rid), s.get("truth", rid)
        if truth is not None:
            ax.plot(truth["x_m"], truth["y_m"], color=c, **TRUTH)
            ax.plot(truth["x_m"][:1], truth["y_m"][:1], "o", color=c, ms=4)
        fused = s.get("fused", rid)
        if fused is not None:
            ax.plot(fused["x_m"], fused["y_m"], color=c, **FUSED)
        odo = s.get("odometry", rid)
        if odo is not None:
            x, y, _, placed = series.anchored_odometry(odo, truth)
            own_frame |= not placed
            ax.plot(x, y, color=c, **ODOM)
            ax.plot(x[-1:], y[-1:], "x", color=c, ms=5)
        ref = truth if truth is not None else (fused if fused is not None else None)
        if ref is not None:
            ax.annotate(f"R{rid}", (ref["x_m"][0], ref["y_m"][0]), fontsize=8, color=c,
                        xytext=(4, 4), textcoords="offset points")
    for label, style, kind in (("ground truth", TRUTH, "truth"), ("fused", FUSED, "fused"),
                               ("odometry" + (" (own frames)" if own_frame else ""), ODOM,
                                "odometry")):
        if s.robots(kind):
            items.append((label, style))
    _source_legend(ax, items)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("trajectories (o start, x end of odometry)")
    return _save(fig, out, "trajectories.png")


def _team_poses(s: series.Series):
    """(t, ids, X, Y, radii) on the ground truth's (else fused poses') time base."""
    kind = "truth" if s.robots("truth") else ("fused" if s.robots("fused") else None)
    if kind is None:
        return None
    ids = s.robots(kind)
    t = np.unique(np.concatenate([s.get(kind, r)["t"] for r in ids]))
    X = np.column_stack([series.interp_pose(s.get(kind, r), t)[0] for r in ids])
    Y = np.column_stack([series.interp_pose(s.get(kind, r), t)[1] for r in ids])
    rad = np.array([s.radius.get(r, 0.3) for r in ids])
    return kind, t, ids, X, Y, rad


def distances(s: series.Series, out: Path):
    tp = _team_poses(s)
    if tp is None or len(tp[2]) < 2:
        return None
    kind, t, ids, X, Y, rad = tp
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    gap = np.full(len(t), np.inf)
    for i in range(len(ids)):
        for j in range(i + 1, len(ids)):
            d = np.hypot(X[:, i] - X[:, j], Y[:, i] - Y[:, j])
            a1.plot(t, d, color="0.6", lw=0.6)
            gap = np.fmin(gap, d - rad[i] - rad[j])
    a1.set_ylabel("centre distance (m)")
    a1.set_title(f"inter-robot distances ({'ground truth' if kind == 'truth' else 'fused poses'})")
    a2.plot(t, gap, color="tab:red", lw=1.2)
    a2.axhline(0.0, color="k", lw=0.8)
    k = int(np.nanargmin(np.where(np.isfinite(gap), gap, np.nan))) if np.isfinite(gap).any() else 0
    a2.annotate(f"closest {gap[k]:.3f} m at {t[k]:.1f} s", (t[k], gap[k]), fontsize=8,
                xytext=(10, 10), textcoords="offset points")
    a2.set_ylabel("closest gap (m)")
    a2.set_xlabel("time (s)")
    return _save(fig, out, "distances.png")


def _grid(n, width=4.2, height=2.2, cols=2):
    rows = max(1, n)
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, height * rows), squeeze=False,
                             sharex=True)
    return fig, axes


def velocities(s: series.Series, out: Path):
    robots = [r for r in s.robots("odometry") if s.get("commands", r) is not None]
    if not robots:
        return None
    fig, axes = _grid(len(robots))
    for row, rid in enumerate(robots):
        odo, cmd = s.get("odometry", rid), s.get("commands", rid)
        grid, v, w = series.commanded_velocity(cmd, odo)
        for col, (meas, setp, unit) in enumerate(((odo["v_mps"], v, "v (m/s)"),
                                                  (odo["omega_radps"], w, "omega (rad/s)"))):
            ax = axes[row][col]
            ax.plot(odo["t"], meas, color=color(rid), lw=1.2, label="measured")
            ax.plot(grid, setp, **CMD, label="commanded")
            ax.set_ylabel(f"R{rid} {unit}")
        if row == 0:
            axes[0][0].legend(loc="best")
            axes[0][0].set_title("translational velocity")
            axes[0][1].set_title("rotational velocity")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    return _save(fig, out, "velocities.png")


def layer_depths(s: series.Series, out: Path):
    robots = s.robots("depth")
    if not robots:
        return None
    fig, ax = plt.subplots(figsize=(8, 4))
    for k, rid in enumerate(robots):
        d = s.get("depth", rid)
        off = 0.06 * (k - len(robots) / 2)
        ax.step(d["t"], d["depth"] + off, where="post", color=color(rid), label=f"R{rid}")
        held = d["released"] < 0.5
        if held.any():
            ax.fill_between(d["t"], d["depth"] + off - 0.03, d["depth"] + off + 0.03, where=held,
                            step="post", color=color(rid), alpha=0.25)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("layer depth (0 = outer layer)")
    ax.set_title("layer depths (shaded: held by collision avoidance II)")
    ax.legend(loc="best", ncol=min(5, len(robots)))
    return _save(fig, out, "layer_depths.png")


def localiser_errors(s: series.Series, out: Path):
    robots = [r for r in s.robots("truth")
              if s.get("fused", r) is not None or s.get("odometry", r) is not None]
    if not robots or not (set(robots) & set(s.robots("fused"))):
        return None
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for rid in robots:
        truth = s.get("truth", rid)
        for kind, style in (("fused", FUSED), ("odometry", ODOM)):
            src = s.get(kind, rid)
            if src is None:
                continue
            if kind == "odometry":
                x, y, th, placed = series.anchored_odometry(src, truth)
                if not placed:
                    continue
            else:
                x, y, th = src["x_m"], src["y_m"], src["theta_rad"]
            gx, gy, gth = series.interp_pose(truth, src["t"])
            a1.plot(src["t"], np.hypot(x - gx, y - gy), color=color(rid), **style,
                    label=f"R{rid} {kind}")
            dth = np.degrees(np.arctan2(np.sin(th - gth), np.cos(th - gth)))
            a2.plot(src["t"], dth, color=color(rid), **style)
    a1.legend(loc="best", ncol=3)
    a1.set_ylabel("position error (m)")
    a1.set_title("localiser errors against ground truth (solid fused, dashed odometry)")
    a2.set_ylabel("heading error (deg)")
    a2.set_xlabel("time (s)")
    return _save(fig, out, "localiser_errors.png")


def daq_progress(s: series.Series, out: Path):
    robots = s.robots("daq")
    if not robots:
        return None
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for rid in robots:
        d = s.get("daq", rid)
        c = color(rid)
        a1.step(d["t"], d["tiles_done"], where="post", color=c, label=f"R{rid} tiles done")
        total = d["tiles_total"][d["tiles_total"] > 0]
        if len(total):
            a1.axhline(total[-1], color=c, ls=":", lw=0.8)
        a2.step(d["t"], d["samples_recorded"], where="post", color=c, label=f"R{rid} recorded")
        a2.step(d["t"], d["samples_bad"], where="post", color=c, ls="--", label=f"R{rid} dropped")
    a1.set_ylabel("tiles (dotted: total)")
    a1.set_title("data acquisition progress")
    a1.legend(loc="best")
    a2.set_ylabel("samples")
    a2.set_xlabel("time (s)")
    a2.legend(loc="best")
    return _save(fig, out, "daq_progress.png")


def scan_path(s: series.Series, out: Path):
    if not s.samples:
        return None
    fig, ax = plt.subplots(figsize=(7, 6))
    for rid, ms in sorted(s.samples.items()):
        c = color(rid)
        x = np.array([m.x_m for m in ms])
        y = np.array([m.y_m for m in ms])
        h = np.array([m.heading_rad for m in ms])
        ax.plot(x, y, "-", color=c, lw=1.0, label=f"R{rid} path ({len(ms)} samples)")
        ax.quiver(x, y, np.cos(h), np.sin(h), color=c, angles="xy", scale=25, width=0.004)
        seen, rev = set(), []
        for k, m in enumerate(ms):
            key = (m.tile_row, m.tile_col)
            if key in seen and (k == 0 or (ms[k - 1].tile_row, ms[k - 1].tile_col) != key):
                rev.append(k)
            seen.add(key)
        if rev:
            ax.plot(x[rev], y[rev], "o", mfc="none", color=c, ms=9, label=f"R{rid} revisits")
        flagged = [k for k, m in enumerate(ms) if not _valid(m)]
        if flagged:
            ax.plot(x[flagged], y[flagged], "x", color="tab:red", ms=7,
                    label=f"R{rid} flagged samples")
        ax.plot(x[:1], y[:1], "s", color=c, ms=6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("scan path through the sampled tiles (square: first sample)")
    ax.legend(loc="best")
    return _save(fig, out, "scan_path.png")


def _valid(m) -> bool:
    from host.replay.scan import _all_valid
    return _all_valid(m)


def channel_fields(path, out: Path, regex: str, t0_us: int, start_us=None, end_us=None):
    """Every numeric scalar column of the channels ``regex`` finds, one figure each."""
    data: dict[str, dict] = {}
    for ev in logread.events(path, channel_regex=regex, start_us=start_us, end_us=end_us):
        if ev.msg is None:
            continue
        d = data.get(ev.channel)
        if d is None:
            cls = type(ev.msg)
            cols = [(i, c.name) for i, c in enumerate(schema.columns(cls))
                    if c.kind in ("int", "float", "bool") and c.name not in ("utime_us", "seq")]
            d = data[ev.channel] = {"flat": schema.flattener(cls), "cols": cols[:12], "t": [],
                                    "v": []}
        row = d["flat"](ev.msg)
        d["t"].append((ev.utime - t0_us) / 1e6)
        d["v"].append([float(row[i]) for i, _ in d["cols"]])
    files = []
    for ch, d in sorted(data.items()):
        if not d["cols"]:
            continue
        v = np.asarray(d["v"])
        n = len(d["cols"])
        fig, axes = plt.subplots(n, 1, figsize=(8, 1.6 * n + 0.6), sharex=True, squeeze=False)
        for k, (_, name) in enumerate(d["cols"]):
            axes[k][0].plot(d["t"], v[:, k], lw=1.0, color="tab:blue")
            axes[k][0].set_ylabel(name, fontsize=8)
        axes[0][0].set_title(ch)
        axes[-1][0].set_xlabel("time (s)")
        files.append(_save(fig, out, f"channel_{ch}.png"))
    return files


FIGURES = [trajectories, distances, velocities, layer_depths, localiser_errors, daq_progress,
           scan_path]


def make_plots(path, out, start_s=None, end_s=None, channel=None) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = logread.first_timestamp(path) or 0
    start_us = None if start_s is None else t0 + round(start_s * 1e6)
    end_us = None if end_s is None else t0 + round(end_s * 1e6)
    with plt.rc_context(STYLE):
        s = series.collect(path, start_us, end_us)
        written, skipped = [], []
        for fn in FIGURES:
            p = fn(s, out)
            (written if p else skipped).append(str(p) if p else fn.__name__)
        if channel:
            written += [str(p) for p in channel_fields(path, out, channel, t0, start_us, end_us)]
    return {"written": written, "skipped": skipped}
