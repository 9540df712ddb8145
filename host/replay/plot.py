"""``python -m host.replay plot LOG --out DIR [--start S --end S] [--channels REGEX]``:
PNG figures of a run, in one style (a colour per robot throughout; ground truth thick and
light, fused poses solid, odometry dashed; times in seconds after the log's first record).

Drawn when the log has the data for them:

- ``trajectories.png``: per robot, ground truth, fused pose and odometry (placed in the
  world by the ground truth at its first state);
- ``distances.png``: every pair's centre distance, and the closest gap (distance minus
  both radii) over time;
- ``velocities.png``: commanded (set-points implied by the motion commands) against
  measured translational and rotational velocity, per robot;
- ``layer_depths.png``: layer depth per robot over time, held intervals shaded;
- ``localiser_errors.png``: position and heading error of the fused pose and of odometry
  against ground truth;
- ``daq_progress.png`` and ``scan_path.png``: thermal-scanner runs (``daq_status_t``,
  ``tile_sample_t``): tiles done, samples recorded and dropped; the path through the
  sampled tiles with headings, revisits and flagged samples;
- ``--channels REGEX``: ``channel_<NAME>.png``, every numeric field of each matching
  channel over time (any registry type; up to 12 fields).
"""
from __future__ import annotations

import argparse

from host.replay import export
from host.replay.errors import LogError


def register(sub):
    p = sub.add_parser("plot", help="PNG figures: trajectories, distances, velocities, depths, "
                                    "localiser errors, DAQ progress, scan path",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog="exit codes: 0 ok, 1 log unreadable, nothing to plot, or output "
                              "not writable, 2 usage error")
    p.add_argument("log", help="LCM log file")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    export.add_window_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from host.replay import figures          # matplotlib only when drawing
    start, end = export.time_window(args)
    res = figures.make_plots(args.log, args.out, start, end, args.channels)
    for f in res["written"]:
        print(f"wrote {f}")
    if res["skipped"]:
        print("not drawn (no data in the log): " + ", ".join(res["skipped"]))
    if not res["written"]:
        raise LogError(f"{args.log}: nothing to plot (no poses, commands, depths or scan data)")
    return 0
