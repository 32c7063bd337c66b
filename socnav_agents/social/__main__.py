"""``python -m socnav_agents.social``: see :mod:`socnav_agents.social.cli`."""

import sys

from socnav_agents.social.cli import main

sys.exit(main())
