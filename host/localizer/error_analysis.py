"""Reproduction of the dissertation's error analysis (Sec. 3.2, Tables 3.6-3.17,
Figs. 3.6-3.7) from projected landmarks with pixel noise, or from pixels supplied by a
*pixels provider* (e.g. landmarks detected in rendered images).

Set-up (Sec. 3.2.2-3.2.3): one camera pose per distance (2, 2.5, 3, 3.5, 4 m), the board
of Fig. 3.2, and 12 landmark groups per circle.  Using group (g, g+4, g+8) instead of
(1, 5, 9) is equivalent to rotating the board by 30 deg (g - 1); the thesis reports every
group in its own rotated frame, so Tables 3.1-3.5 list 12 rotated copies of one pose.
Here the physical pose is row "1,5,9" of each table in the board frame; group g's
estimate is rotated into the group's frame before it is compared (E = estimate - truth).
With 4 landmarks the group is (g, g+3, g+6, g+9) (Tables 3.12-3.16 repeat every 3 rows,
i.e. a 90-degree pattern; the thesis keeps the 3-landmark row labels, so do we).

Camera roll is not given by the thesis; the camera x axis is taken horizontal (normal to
the board normal Z), which puts the board upright in the 640x480 image.
E_theta is the angle between the estimated and true optical axes (degrees).
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from mrobot_common import cliargs

from . import thesis_data as T
from .board import THESIS_BOARD, Board, group_frame_rotation
from .intrinsics import THESIS_INTRINSICS, Intrinsics
from .refine import cramer_rao, project_world
from .solver import solve_batch

__all__ = ["Case", "look_rotation", "true_pose", "projected_pixels", "run_analysis",
           "AnalysisResult", "format_tables", "plot_std", "register"]

N_GROUPS = 12
CIRCLES = (1, 2, 3)


def look_rotation(axis, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """World->camera rotation with optical axis ``axis`` and camera x normal to ``up``."""
    z = np.asarray(axis, dtype=float)
    z = z / np.linalg.norm(z)
    x = np.cross(np.asarray(up, dtype=float), z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


def true_pose(distance_m: float, row: int = 0):
    """(R world->camera, C mm) of Table 3.1-3.5 row ``row`` (0 = "1,5,9")."""
    _, pos, axis = T.POSES[float(distance_m)][row]
    return look_rotation(axis), np.array(pos, dtype=float)


@dataclass
class Case:
    """One image / landmark set of the analysis, passed to a pixels provider."""
    distance_m: float
    circle: int
    group: int                  # first landmark index g (1..12)
    n_landmarks: int            # 3 or 4
    ids: list                   # landmark ids (board.py numbering), in solver order
    world: np.ndarray           # [k, 3] board frame, mm
    R: np.ndarray               # true world->camera rotation (board frame)
    C: np.ndarray               # true optical centre (board frame), mm
    intrinsics: Intrinsics
    trials: int
    sigma_px: float
    rng: np.random.Generator


PixelsProvider = Callable[[Case], Optional[np.ndarray]]


def projected_pixels(case: Case) -> np.ndarray:
    """Default provider: exact projection plus N(0, sigma_px^2) noise, [trials, k, 2]."""
    px = project_world(case.intrinsics, case.world, case.R, case.C)
    noise = case.rng.normal(scale=case.sigma_px, size=(case.trials,) + px.shape)
    return px[None] + noise


@dataclass
class AnalysisResult:
    sigma_px: float
    trials: int
    # errors[(n, d, circle)] -> [12, trials, 4] (E_x, E_y, E_z mm, E_theta deg), NaN if failed
    errors: dict = field(default_factory=dict)
    # crb[(n, d, circle)] -> [4] predicted std of (E_x, E_y, E_z, E_theta) RMS over groups
    crb: dict = field(default_factory=dict)
    failures: dict = field(default_factory=dict)
    wrong_root: dict = field(default_factory=dict)

    def std(self, n, d, circle) -> np.ndarray:
        e = self.errors[(n, d, circle)].reshape(-1, 4)
        e = e[np.isfinite(e).all(axis=1)]
        if len(e) < 2:
            return np.full(4, np.nan)
        # E_theta is an unsigned angle: its RMS is what the CRB predicts.
        return np.r_[np.std(e[:, :3], axis=0, ddof=1), np.sqrt(np.mean(e[:, 3] ** 2))]

    def first_trial_table(self, n, d) -> np.ndarray:
        """[12 groups, 12 columns] in the layout of Tables 3.6-3.10 / 3.12-3.16."""
        return np.concatenate([self.errors[(n, d, c)][:, 0, :] for c in CIRCLES], axis=1)

    def distances(self, n) -> list:
        """The distances analysed with n landmarks (all of T.DISTANCES by default)."""
        return [d for d in T.DISTANCES if (n, d, 1) in self.errors]

    def std_table(self, n) -> np.ndarray:
        return np.array([np.concatenate([self.std(n, d, c) for c in CIRCLES])
                         for d in self.distances(n)])

    def crb_table(self, n) -> np.ndarray:
        return np.array([np.concatenate([self.crb[(n, d, c)] for c in CIRCLES])
                         for d in self.distances(n)])

    def implied_sigma(self, n) -> np.ndarray:
        """Pixel sigma at which our std would equal the thesis's, per distance x circle
        (from the E_x, E_y, E_z columns; errors scale linearly with sigma)."""
        dists = self.distances(n)
        ours = self.std_table(n).reshape(len(dists), 3, 4)[..., :3]
        th = np.array([T.STD_3[d] if n == 3 else T.STD_4[d]
                       for d in dists]).reshape(len(dists), 3, 4)[..., :3]
        return self.sigma_px * np.sqrt(np.mean(th ** 2, axis=-1) / np.mean(ours ** 2, axis=-1))

    def to_json(self) -> dict:
        out = {"sigma_px": self.sigma_px, "trials": self.trials, "std": {}, "crb": {},
               "implied_sigma_px": {}, "failures": {}, "wrong_root": {}}
        for n in (3, 4):
            if not self.distances(n):
                continue
            out["std"][str(n)] = self.std_table(n).tolist()
            out["crb"][str(n)] = self.crb_table(n).tolist()
            out["implied_sigma_px"][str(n)] = self.implied_sigma(n).tolist()
        for key, v in self.failures.items():
            out["failures"]["%d/%.1f/%d" % key] = int(v)
        for key, v in self.wrong_root.items():
            out["wrong_root"]["%d/%.1f/%d" % key] = int(v)
        return out


def _axis_angle_deg(a, b):
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


def run_analysis(sigma_px: float = 0.5, trials: int = 100, seed: int = 1,
                 provider: Optional[PixelsProvider] = None, intr: Intrinsics = THESIS_INTRINSICS,
                 board: Board = THESIS_BOARD, n_landmarks=(3, 4), distances=T.DISTANCES,
                 prior_sigma_mm: float = 150.0, prior_sigma_deg: float = 5.0) -> AnalysisResult:
    """Run the Sec. 3.2 analysis.  ``provider(case)`` returns pixels [k, 2] or [T, k, 2]
    (NaN or None = not detected); default: projection plus Gaussian noise.

    With 3 landmarks the root is chosen with the true pose as prior (the thesis's Newton
    iteration is started near the answer, which plays the same role).
    """
    provider = provider or projected_pixels
    rng = np.random.default_rng(seed)
    res = AnalysisResult(sigma_px=sigma_px, trials=trials)
    for n in n_landmarks:
        for d in distances:
            R, C = true_pose(d)
            for circle in CIRCLES:
                W_all, P_all, G_all, frames = [], [], [], []
                errs = np.full((N_GROUPS, trials, 4), np.nan)
                crb_vars = []
                for g in range(1, N_GROUPS + 1):
                    ids = board.group(circle, g, n)
                    world = board.world(ids)
                    case = Case(d, circle, g, n, ids, world, R, C, intr, trials, sigma_px, rng)
                    px = provider(case)
                    Rg = group_frame_rotation(g, board.n_per_circle)
                    cov, _, _ = cramer_rao(intr, world, R, C, sigma_px)
                    cg = Rg @ cov[:3, :3] @ Rg.T
                    # axis-angle variance: axis = R^T e3; d axis = -[axis]x w ...
                    ax = R[2]
                    P = np.eye(3) - np.outer(ax, ax)
                    var_theta = np.trace(P @ cov[3:, 3:] @ P.T)
                    crb_vars.append(np.r_[np.diag(cg), np.degrees(np.sqrt(var_theta)) ** 2])
                    if px is None:
                        continue
                    px = np.asarray(px, dtype=float)
                    if px.ndim == 2:
                        px = px[None]
                    W_all.append(np.broadcast_to(world, px.shape[:2] + (3,)))
                    P_all.append(px)
                    G_all.append(np.full(len(px), g))
                    frames.append(np.arange(len(px)))
                crb = np.sqrt(np.mean(crb_vars, axis=0))
                res.crb[(n, d, circle)] = crb
                if not P_all:
                    res.errors[(n, d, circle)] = errs
                    res.failures[(n, d, circle)] = N_GROUPS * trials
                    continue
                W = np.concatenate(W_all)
                Px = np.concatenate(P_all)
                G = np.concatenate(G_all)
                F = np.concatenate(frames)
                prior = {"position": np.tile(C, (len(Px), 1)),
                         "rotation": np.tile(R, (len(Px), 1, 1)),
                         "sigma_mm": prior_sigma_mm, "sigma_deg": prior_sigma_deg}
                sol = solve_batch(intr, W, Px, priors=prior, sigma_px=sigma_px)
                for i in range(len(Px)):
                    g, t = G[i], F[i]
                    if t >= trials or not sol.ok[i]:
                        continue
                    Rg = group_frame_rotation(g, board.n_per_circle)
                    e = Rg @ (sol.position[i] - C)
                    errs[g - 1, t, :3] = e
                    errs[g - 1, t, 3] = _axis_angle_deg(sol.axis[i], R[2])
                res.errors[(n, d, circle)] = errs
                res.failures[(n, d, circle)] = int(np.sum(~sol.ok))
                perr = np.linalg.norm(sol.position - C, axis=-1)
                res.wrong_root[(n, d, circle)] = int(np.sum(sol.ok & (perr > 0.1 * 1000 * d)))
    return res


# ------------------------------------------------------------------ formatting
def _row(vals, fmt="{:>9.3f}"):
    return " ".join(fmt.format(v) if np.isfinite(v) else f"{'-':>9}" for v in vals)


def format_tables(res: AnalysisResult) -> str:
    out = []
    hdr = " ".join(f"{c:>9}" for _ in CIRCLES for c in ("E_x", "E_y", "E_z", "E_th"))
    circ = " ".join(f"{'circle ' + str(c):^39}" for c in CIRCLES)
    for n, first, std_no, th_rows, th_std in ((3, 6, 11, T.ERRORS_3, T.STD_3),
                                              (4, 12, 17, T.ERRORS_4, T.STD_4)):
        dists = res.distances(n)
        if not dists:
            continue
        for d in dists:
            j = T.DISTANCES.index(d)
            out.append(f"Table 3.{first + j}: {d:g} meters away, {n} landmarks "
                       f"(sim: first noisy trial, sigma {res.sigma_px:g} px; thesis: as printed)")
            out.append(f"{'':16}{circ}")
            out.append(f"{'group':16}{hdr}")
            tab = res.first_trial_table(n, d)
            for g in range(N_GROUPS):
                lab = th_rows[d][g][0]
                out.append(f"{lab:<9}{'sim':<7}{_row(tab[g])}")
                out.append(f"{'':<9}{'thesis':<7}{_row(th_rows[d][g][1])}")
            out.append("")
        std = res.std_table(n)
        crb = res.crb_table(n)
        out.append(f"Table 3.{std_no}: standard deviations, {n} landmarks "
                   f"(sim: {res.trials} trials x 12 groups, sigma {res.sigma_px:g} px, E_th as RMS; "
                   "CRB: Cramer-Rao prediction; thesis: Table 3.%d)" % std_no)
        out.append(f"{'':16}{circ}")
        out.append(f"{'distance':16}{hdr}")
        for i, d in enumerate(dists):
            out.append(f"{d:<9g}{'sim':<7}{_row(std[i])}")
            out.append(f"{'':<9}{'CRB':<7}{_row(crb[i])}")
            out.append(f"{'':<9}{'thesis':<7}{_row(th_std[d])}")
        imp = res.implied_sigma(n)
        out.append("pixel sigma implied by the thesis's position std (rows: distance, "
                   "cols: circle): " + "; ".join(
                       f"{d:g} m: " + ", ".join(f"{v:.2f}" for v in imp[i])
                       for i, d in enumerate(dists)))
        fails = sum(v for (nn, _, _), v in res.failures.items() if nn == n)
        wrong = sum(v for (nn, _, _), v in res.wrong_root.items() if nn == n)
        out.append(f"failed solves: {fails}; wrong roots (error > 10% of range): {wrong}")
        out.append("")
    return "\n".join(out)


def plot_std(res: AnalysisResult, n: int, path) -> None:
    """Standard deviations vs distance per circle, like Fig. 3.6 (n=3) / Fig. 3.7 (n=4)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dists = res.distances(n)
    std = res.std_table(n).reshape(len(dists), 3, 4)
    th = np.array([(T.STD_3 if n == 3 else T.STD_4)[d] for d in dists]).reshape(len(dists), 3, 4)
    dist = np.array(dists)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    names = ("E_x", "E_y", "E_z")
    colors = ("tab:blue", "tab:orange", "tab:green")
    for c, ax in enumerate(axes):
        for j in range(3):
            ax.plot(dist, std[:, c, j], "-o", color=colors[j], label=f"{names[j]} sim")
            ax.plot(dist, th[:, c, j], "--s", color=colors[j], alpha=0.6, label=f"{names[j]} thesis")
        ax.set_xlabel("distance (m)")
        ax.set_ylabel("std (mm)")
        ax2 = ax.twinx()
        ax2.plot(dist, std[:, c, 3], "-o", color="tab:red", label="E_theta sim")
        ax2.plot(dist, th[:, c, 3], "--s", color="tab:red", alpha=0.6, label="E_theta thesis")
        ax2.set_ylabel("std (deg)")
        ax.set_title(f"({'abc'[c]}) landmarks on circle {c + 1}")
        if c == 0:
            h1, l1 = ax.get_legend_handles_labels()
            h2, l2 = ax2.get_legend_handles_labels()
            ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left")
    fig.suptitle(f"Standard deviations, {n} landmarks (sim sigma {res.sigma_px:g} px "
                 f"vs thesis Fig. {'3.6' if n == 3 else '3.7'})")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


# ------------------------------------------------------------------------ CLI
def run(args) -> int:
    trials = 10 if args.quick else args.trials
    if args.sigma_px <= 0 or trials < 2:
        print("error: --sigma-px must be > 0 and --trials >= 2", file=sys.stderr)
        return 2
    res = run_analysis(sigma_px=args.sigma_px, trials=trials, seed=args.seed)
    text = format_tables(res)
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "tables.txt").write_text(text + "\n")
        (out / "summary.json").write_text(json.dumps(res.to_json(), indent=1) + "\n")
        plot_std(res, 3, out / "fig_3_6_std_3_landmarks.png")
        plot_std(res, 4, out / "fig_3_7_std_4_landmarks.png")
        print(f"wrote {out}/tables.txt, summary.json, fig_3_6_std_3_landmarks.png, "
              "fig_3_7_std_4_landmarks.png", file=sys.stderr)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "tables", help="reproduce the Ch. 3.2 error analysis (Tables 3.6-3.17, Figs 3.6-3.7)",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n  python -m host.localizer tables --sigma-px 0.5 --out out/ch3\n"
               "  python -m host.localizer tables --quick\n\n"
               "exit codes: 0 success, 2 usage error")
    p.add_argument("--sigma-px", type=cliargs.positive_float, default=0.5,
                   help="pixel noise std (> 0, default 0.5)")
    p.add_argument("--trials", type=cliargs.int_range(2, 100000), default=100,
                   help="noisy trials per landmark group (2..100000, default 100)")
    p.add_argument("--seed", type=cliargs.nonneg_int, default=1)
    p.add_argument("--quick", action="store_true", help="10 trials")
    p.add_argument("--out", metavar="DIR", help="write tables.txt, summary.json and the PNG plots")
    p.set_defaults(func=run)
