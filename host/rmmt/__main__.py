"""``python -m host.rmmt plan|maps|report|scan``: see :mod:`host.rmmt.cli`."""
import sys

from host.rmmt.cli import main

if __name__ == "__main__":
    sys.exit(main())
