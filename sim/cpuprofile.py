"""Run a module under cProfile on CPU time: ``python -m sim.cpuprofile OUT.prof -m MODULE ARGS``.

The profile's timer is the main thread's CPU time (``time.thread_time``), so a function
waiting in ``select`` costs what the wait costs the processor, not the wall time it
takes. Beside ``OUT.prof`` goes ``OUT.threads.json``: the CPU seconds of every thread of
the process as it exits (``/proc/self/task``), main thread first, so the share that the
profile cannot see (LCM's receive thread in C, the other threads) is known too.
``sim.rmmt.procs`` runs its children this way where ``$MROBOT_PROFILE_DIR`` is set.
"""
from __future__ import annotations

import cProfile
import json
import os
import runpy
import sys
import time


def thread_cpu() -> list[dict]:
    """CPU seconds (user + system) of every thread of this process, with its name."""
    tick, rows = os.sysconf("SC_CLK_TCK"), []
    for tid in sorted(os.listdir("/proc/self/task"), key=int):
        try:
            with open(f"/proc/self/task/{tid}/stat") as f:
                head, _, rest = f.read().rpartition(")")
            fields = rest.split()
        except OSError:
            continue
        rows.append({"tid": int(tid), "name": head.partition("(")[2],
                     "cpu_s": (int(fields[11]) + int(fields[12])) / tick})
    return rows


USAGE = "usage: python -m sim.cpuprofile OUT.prof -m MODULE [ARGS...]"


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] in (["-h"], ["--help"]):
        print(USAGE + "\n\n" + __doc__.strip())
        return 0
    if len(argv) < 3 or argv[1] != "-m":
        print(USAGE, file=sys.stderr)
        return 2
    out, module, rest = argv[0], argv[2], argv[3:]
    sys.argv = [module, *rest]
    prof = cProfile.Profile(time.thread_time)
    code = 0
    prof.enable()
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    finally:
        prof.disable()
        prof.dump_stats(out)
        with open(os.path.splitext(out)[0] + ".threads.json", "w") as f:
            json.dump(thread_cpu(), f)
    return code


if __name__ == "__main__":
    sys.exit(main())
