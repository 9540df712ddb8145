"""``python -m sim.isolate [--require] [--check] -- CMD...``: run a command inside a private
network namespace (loopback only), the harness of ``make test``, ``make demo`` and
``make bench``. The gate itself lives in :mod:`mrobot_common.isolation`, where the
launcher, the demo and ``host.replay play`` use it without importing ``sim``."""
import sys

from mrobot_common.isolation import main

if __name__ == "__main__":
    sys.exit(main())
