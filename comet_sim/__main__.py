"""``python -m comet_sim``: the ``comet-sim`` command line."""
import sys

from comet_sim.cli import main

if __name__ == "__main__":
    sys.exit(main())
