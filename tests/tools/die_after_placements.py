"""`python tests/tools/die_after_placements.py ARGS...` = `skymason ARGS...`, but the process
dies at once, with no cleanup and no flush, at a chosen point: a mission killed mid-way, for
the journal tests.

- ``KILL_AFTER=N``: ``os._exit(137)`` (as SIGKILL) after the N-th ``place_ok`` event;
- ``KILL_ON=EVENT:N``: a real SIGKILL right after the N-th ``EVENT`` is emitted (journaled);
  ``KILL_ON=EVENT:N:before``: right before it is (e.g. ``place_ok:3:before``: the 3rd brick
  released on the vehicle, its placement never journaled);
- ``KILL_ON=release:N``: a real SIGKILL right after the N-th release of a brick onto the wall
  by a MAVLink vehicle (its DO_GRIPPER answered, the climb away not begun);
- ``KILL_SIGNAL=TERM`` (or ``INT``): send that signal instead of SIGKILL at the ``KILL_ON``
  point (a stop, not a death);
- ``KILL_ON=creating``: while ``--journal`` creates the journal (built, not yet in place);
  ``KILL_ON=created``: once it is in place, before the mission starts (vehicles setting up).
"""
import os
import signal
import sys


def _die() -> None:
    os.kill(os.getpid(), getattr(signal, "SIG" + os.environ.get("KILL_SIGNAL", "KILL")))


def _die_after_placements() -> None:
    from skymason.mission import events

    orig = events.EventLog.emit
    n = [0]
    kill_on = os.environ.get("KILL_ON")
    if kill_on in ("creating", "created"):
        from skymason.mission import journal

        if kill_on == "creating":
            build = journal._build

            def _build(*a, **kw):
                build(*a, **kw)
                _die()

            journal._build = _build
        else:
            create = journal.Journal.create.__func__

            def _create(cls, *a, **kw):
                create(cls, *a, **kw)
                _die()

            journal.Journal.create = classmethod(_create)
        return
    if kill_on:
        what, count, *when = kill_on.split(":")
        before = when == ["before"]
        if what == "release":
            from skymason.vehicles import mavlink_actions

            grasp = mavlink_actions.MavlinkActions._grasp

            async def _grasp(self, action):
                ok = await grasp(self, action)
                if action == mavlink_actions.GRIPPER_ACTION_RELEASE:
                    n[0] += 1
                    if n[0] == int(count):
                        _die()
                return ok

            mavlink_actions.MavlinkActions._grasp = _grasp
            return

        def emit_on(self, t, uav, event, brick=None, **kw):
            hit = False
            if event == what:
                n[0] += 1
                hit = n[0] == int(count)
            if hit and before:
                _die()
            orig(self, t, uav, event, brick, **kw)
            if hit:
                _die()

        events.EventLog.emit = emit_on
        return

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
