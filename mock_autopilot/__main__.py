"""``python -m mock_autopilot``: see :mod:`mock_autopilot.cli`."""

import sys

from mock_autopilot.cli import main

sys.exit(main())
