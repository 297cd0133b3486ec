"""`python tests/tools/die_after_placements.py ARGS...` = `skymason ARGS...`, but the process
dies at once (os._exit(137), like SIGKILL: no cleanup, no flush) after the $KILL_AFTER-th
place_ok event: a mission killed mid-way, for the journal tests."""
import os
import sys


def _die_after_placements() -> None:
    from skymason.mission import events

    orig = events.EventLog.emit
    n = [0]

    def emit(self, t, uav, event, brick=None, **kw):
        orig(self, t, uav, event, brick, **kw)
        if event == "place_ok":
            n[0] += 1
            if n[0] == int(os.environ.get("KILL_AFTER", "8")):
                os._exit(137)

    events.EventLog.emit = emit


if __name__ == "__main__":
    _die_after_placements()
    from skymason.mission.cli import main

    sys.exit(main(sys.argv[1:]))
