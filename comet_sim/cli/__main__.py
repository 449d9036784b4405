"""``python -m comet_sim.cli``: the same as ``comet-sim``."""
import sys

from comet_sim.cli import main

sys.exit(main())
