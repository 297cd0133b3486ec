"""``python -m skymason.worksite ARGS`` is ``skymason site ARGS``."""

from __future__ import annotations

import sys

from skymason.mission.cli import main

if __name__ == "__main__":
    sys.exit(main(["site", *sys.argv[1:]]))
