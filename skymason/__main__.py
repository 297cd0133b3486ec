"""``python -m skymason``: the command line (the same as the ``skymason`` script)."""

import sys

from skymason.mission.cli import main

sys.exit(main())
