"""``python -m bench [--quick] [NAMES...]``: run every ``bench/bench_*.py``.

Each benchmark module has ``main(argv=None)``, prints its figures beside a named
baseline measured in the same run, and accepts ``--quick``.
"""
from __future__ import annotations

import argparse
import importlib
import os
import subprocess
import pkgutil
import sys
import time
import traceback

import bench
from mrobot_common import isolation as isolate


def discover() -> list[str]:
    return sorted(m.name for m in pkgutil.iter_modules(bench.__path__) if m.name.startswith("bench_"))


def build_parser():
    p = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0],
                                epilog="available: " + ", ".join(discover()) +
                                       ". exit codes: 0 all ran, 1 a benchmark failed, 2 usage")
    p.add_argument("names", nargs="*", help="benchmarks to run (default: all)")
    p.add_argument("--quick", action="store_true", help="short versions")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if os.environ.get(isolate.ENV_FLAG) not in ("netns", "ttl0"):
        # benchmarks start simulated robots: never on the robots' network (docs/safety.md)
        cmd = [sys.executable, "-m", "bench", *(sys.argv[1:] if argv is None else argv)]
        argv2, env, mode = isolate.isolated_command(cmd)
        return subprocess.run(argv2, env=env).returncode
    names = args.names or discover()
    unknown = [n for n in names if n not in discover()]
    if unknown:
        print(f"unknown benchmark(s): {', '.join(unknown)}", file=sys.stderr)
        return 2
    failed = []
    for name in names:
        print(f"\n=== {name} ===", flush=True)
        t0 = time.perf_counter()
        try:
            rc = importlib.import_module(f"bench.{name}").main(["--quick"] if args.quick else [])
        except Exception:
            traceback.print_exc()
            rc = 1
        print(f"=== {name}: {'ok' if not rc else 'FAILED'} in {time.perf_counter() - t0:.1f} s ===",
              flush=True)
        if rc:
            failed.append(name)
    if failed:
        print(f"\nfailed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
