"""``python -m skymason.mock_autopilot``: see :mod:`skymason.mock_autopilot.cli`."""

import sys

from skymason.mock_autopilot.cli import main

sys.exit(main())
