import sys

from sim.rmmt.cli import main

sys.exit(main())
