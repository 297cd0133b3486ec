"""What both MAVLink adapters do alike at start-up: retry what a vehicle that is not ready
yet refuses, and tell when a take-off climb is done.

Autopilots refuse arming (and sometimes a mode or the take-off) while their pre-arm checks
fail: the estimator settles, home is not set, GPS has no fix yet. QGroundControl and MAVSDK
ask again until the vehicle is ready; so do the adapters, with :func:`retry_refused`. PX4
climbs to MIS_TAKEOFF_ALT when that is higher than asked, and a take-off may stop short of
the requested height on an autopilot with its own take-off height: :func:`wait_for_climb`
accepts both. Times are mission seconds of the vehicle's :class:`~skymason.vehicles.clock.Clock`,
heights metres above the site origin.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Iterable
from typing import TypeVar

from skymason.vehicles.base import VehicleError, VehicleLost
from skymason.vehicles.clock import Clock

__all__ = ["retry_refused", "wait_for_climb", "flavour_of", "BACKOFF_S", "BootClockWatch", "duplicate_id_message",
           "wrong_id_message"]

T = TypeVar("T")

BACKOFF_S = (0.5, 4.0)
"""First wait between attempts and its cap (the wait doubles), seconds."""


_MAV_AUTOPILOT_ARDUPILOTMEGA = 3
_MAV_AUTOPILOT_PX4 = 12


def flavour_of(autopilot: int) -> str:
    """``"px4"``, ``"ardupilot"`` or ``"generic"`` (anything else: no mode switches) from a
    HEARTBEAT's ``autopilot`` field (MAV_AUTOPILOT).

    >>> flavour_of(12), flavour_of(3), flavour_of(0)
    ('px4', 'ardupilot', 'generic')
    """
    if autopilot == _MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    if autopilot == _MAV_AUTOPILOT_PX4:
        return "px4"
    return "generic"


def duplicate_id_message(uav_id: int, where: str) -> str:
    """The one refusal for two vehicles answering as one system id (``where``: how it was told)."""
    return (f"two vehicles answer as system id {uav_id} ({where}); give each vehicle its own id "
            "(PX4 MAV_SYS_ID, ArduPilot SYSID_THISMAV)")


def wrong_id_message(uav_id: int, url: str, heard_ids: Iterable[int]) -> str | None:
    """The refusal for a link on which UAV ``uav_id`` (expected as that system id) is not
    heard but other vehicles are, ``heard_ids`` (e.g. :meth:`MavlinkLink.heard_ids`); ``None``
    if nothing else was heard (then it is plain silence). ArduPilot SITL instances all
    start as system id 1: with one URL per UAV, UAV 2 hears id 1.

    >>> wrong_id_message(2, "udpin:127.0.0.1:14541", [1])
    'URL udpin:127.0.0.1:14541 carries system id 1, not 2: give each vehicle its own id (ArduPilot SYSID_THISMAV, PX4 MAV_SYS_ID), or connect it as UAV 1'
    >>> wrong_id_message(2, "tcp:127.0.0.1:5760", [3, 1])
    'URL tcp:127.0.0.1:5760 carries system ids 1 and 3, not 2: give each vehicle its own id (ArduPilot SYSID_THISMAV, PX4 MAV_SYS_ID), or connect one of them as UAV 1 or 3'
    >>> wrong_id_message(1, "udpin:127.0.0.1:14540", []) is None
    True
    """
    ids = sorted(set(heard_ids) - {uav_id})
    if not ids:
        return None
    names = ", ".join(map(str, ids[:-1])) + f" and {ids[-1]}" if len(ids) > 1 else str(ids[0])
    which = f"connect it as UAV {ids[0]}" if len(ids) == 1 else \
        "connect one of them as UAV " + ", ".join(map(str, ids[:-1])) + f" or {ids[-1]}"
    return (f"URL {url} carries system id{'s' if len(ids) > 1 else ''} {names}, not {uav_id}: give each vehicle its "
            f"own id (ArduPilot SYSID_THISMAV, PX4 MAV_SYS_ID), or {which}")


async def retry_refused(clock: Clock, attempt: Callable[[], Awaitable[T]], *, deadline_s: float,
                        final: Callable[[VehicleError], bool] = lambda exc: False,
                        check_alive: Callable[[], None] = lambda: None) -> T:
    """Run ``attempt`` until it returns; a :class:`VehicleError` it raises (a refusal) is
    retried with back-off (0.5 s doubling to 4 s) until mission time ``deadline_s``, then
    raised. :class:`VehicleLost` and refusals for which ``final(exc)`` holds are raised at once.
    """
    wait, cap = BACKOFF_S
    while True:
        try:
            return await attempt()
        except VehicleLost:
            raise
        except VehicleError as exc:
            if final(exc) or clock.now() + wait > deadline_s:
                raise
        await clock.sleep(wait)
        check_alive()
        wait = min(cap, wait * 2)


async def wait_for_climb(clock: Clock, height_m: Callable[[], float | None], *, target_m: float, tolerance_m: float,
                         timeout_s: float, uav_id: int, check_alive: Callable[[], None] = lambda: None,
                         period_s: float = 0.5) -> float:
    """Wait until the vehicle is at ``target_m`` (less ``tolerance_m``) or above, or has held
    one height at least 1 m above where it started for 2 s (it took off to a height of its own:
    the first flight brings it to the flight altitude). Heights are above the site origin, so
    "where it started" is the first height read, not 0: a vehicle switched on on a platform
    1 m above the site origin, still on the ground while its motors spin up (ArduCopter
    waits before it climbs), has not taken off. Returns the height reached; VehicleError
    after ``timeout_s``.

    >>> import asyncio
    >>> heights = iter([1.08] * 8 + [1.5, 2.2, 2.9])
    >>> asyncio.run(wait_for_climb(Clock(1000.0), lambda: next(heights), target_m=3.0, tolerance_m=0.1,
    ...                            timeout_s=60.0, uav_id=1))
    2.9
    """
    end = clock.now() + timeout_s
    last: tuple[float, float] | None = None  # (height, since)
    start: float | None = None
    while True:
        h = height_m()
        now = clock.now()
        if h is not None:
            if start is None:
                start = h
            if h >= target_m - tolerance_m:
                return h
            if last is None or abs(h - last[0]) > 0.05:
                last = (h, now)
            elif h >= start + 1.0 and now - last[1] >= 2.0:
                return h
        if now >= end:
            at = "no position" if h is None else f"at {h:.1f} m"
            raise VehicleError(uav_id, f"timed out after {timeout_s:g} s waiting for the take-off ({at} of {target_m:g} m)")
        await clock.sleep(period_s)
        check_alive()


class BootClockWatch:
    """Tells two autopilots sending as one system id apart by their boot clocks.

    Every autopilot stamps its telemetry with ``time_boot_ms``, its own milliseconds since
    boot. One sender's stamps only grow (a reboot sets them back once); two senders, each
    with its own boot time, interleave and the stamps jump back and forth. :meth:`feed` each
    stamp of one message type (GLOBAL_POSITION_INT); :attr:`duplicate` turns true once the
    stamps went back by more than ``jump_ms`` ``count`` times within ``window_s`` mission
    seconds. This works where addresses cannot tell (MAVSDK does not expose them; a router
    or a radio puts every vehicle behind one address); two autopilots booted within
    ``jump_ms`` of each other are not told apart.

    >>> w = BootClockWatch()
    >>> for t, ms in enumerate([1000, 7000, 1100, 7100, 1200, 7200, 1300]):
    ...     w.feed(ms, t * 0.05)
    >>> w.duplicate
    True
    >>> w = BootClockWatch()
    >>> for t, ms in enumerate([1000, 1100, 1200, 50, 150, 250]):  # one reboot
    ...     w.feed(ms, t * 0.1)
    >>> w.duplicate
    False
    """

    def __init__(self, *, jump_ms: int = 200, count: int = 3, window_s: float = 10.0) -> None:
        self.jump_ms = jump_ms
        self.count = count
        self.window_s = window_s
        self.samples = 0
        self.duplicate = False
        self._last: int | None = None
        self._backs: list[float] = []

    def feed(self, time_boot_ms: int, now_s: float) -> None:
        self.samples += 1
        last, self._last = self._last, int(time_boot_ms)
        if last is None or self.duplicate or last - self._last <= self.jump_ms:
            return
        self._backs = [t for t in self._backs if now_s - t <= self.window_s] + [now_s]
        if len(self._backs) >= self.count:
            self.duplicate = True
