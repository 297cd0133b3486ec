import sys

from skymason.mission.cli import main

sys.exit(main())
