"""``python -m socnav_agents.benchmark``: the same as ``socnav-bench``."""

import sys

from socnav_agents.benchmark.cli import main

if __name__ == "__main__":
    sys.exit(main())
