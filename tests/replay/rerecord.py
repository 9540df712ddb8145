"""Re-record the process-replay data under tests/data/replay/.

    python tests/replay/rerecord.py [--inputs] [--references] [--only SPEC]   (make replay-refs)

``--inputs`` runs the project's demo on ``tests/data/replay/team.toml`` (three robots, the
planner, the localiser, a simulated camera) for ``--duration`` seconds inside the isolated
network and keeps its log as ``demo3.lcmlog``, and runs the RMMT scan of
``host/replay/rmmt_spec.py`` on the in-process rig (arcosd, the firmware simulator, the
acquisition daemon, the simulated box and board on simulated time) for
``rmmt_scan.lcmlog``; ``--references`` replays each spec of ``host/replay/specs.py`` on
its input log and writes ``<name>_ref.lcmlog``. Without either flag both are done;
``--only`` (repeatable) limits both to some specs. Re-record the references (only) when
a daemon's behaviour changes on purpose, and say why in the commit.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from host.replay import procreplay, rmmt_spec, specs  # noqa: E402


def record_inputs(duration: float) -> int:
    from mrobot_common import isolation as isolate
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "mrobot_launch.demo", "--team", str(specs.TEAM),
               "--duration", str(duration), "--out", tmp]
        argv, env, mode = isolate.isolated_command(cmd, require=True)
        print(f"recording ({mode}): {' '.join(cmd[1:])}", flush=True)
        rc = subprocess.run(argv, env=env, cwd=REPO).returncode
        if rc != 0:
            print(f"demo failed ({rc})", file=sys.stderr)
            return rc
        shutil.copyfile(Path(tmp) / "run.lcmlog", specs.INPUT_LOG)
    print(f"wrote {specs.INPUT_LOG} ({specs.INPUT_LOG.stat().st_size} bytes)")
    return 0


def record_rmmt_input() -> int:
    print("recording the RMMT scan on the in-process rig", flush=True)
    res = rmmt_spec.record_input()
    path = Path(res["log"])
    print(f"wrote {path} ({path.stat().st_size} bytes, {res['events']} messages, "
          f"{res['samples']} tile samples, {res['sim_s']:g} simulated s)")
    return 0


def record_references(names) -> int:
    for name in names:
        spec = specs.SPECS[name]()
        out = procreplay.run(spec, specs.input_log(spec))
        path = procreplay.write_log(specs.reference_log(name), out)
        print(f"wrote {path}: {len(out)} messages ({path.stat().st_size} bytes)")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python tests/replay/rerecord.py", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--inputs", action="store_true",
                    help="re-record the input logs (the demo; the RMMT scan on the rig)")
    ap.add_argument("--references", action="store_true", help="re-write the reference logs")
    ap.add_argument("--duration", type=float, default=12.0, help="demo seconds (default 12)")
    ap.add_argument("--only", action="append", choices=sorted(specs.SPECS), metavar="SPEC",
                    help=f"only this spec's input and reference ({', '.join(sorted(specs.SPECS))})")
    a = ap.parse_args(argv)
    names = a.only or list(specs.SPECS)
    both = not (a.inputs or a.references)
    if a.inputs or both:
        if any(n != "rmmt_daq" for n in names):
            rc = record_inputs(a.duration)
            if rc:
                return rc
        if "rmmt_daq" in names:
            record_rmmt_input()
    if a.references or both:
        return record_references(names)
    return 0


if __name__ == "__main__":
    sys.exit(main())
