"""An asyncio event loop on virtual time.

:class:`VirtualTimeLoop` is a normal :class:`asyncio.SelectorEventLoop` whose clock only
moves when every task is waiting: then it jumps straight to the next timer (like trio's
``MockClock(autojump_threshold=0)`` and the ``looptime`` package). Mission code is unchanged:
it sleeps through :class:`skymason.vehicles.clock.Clock`, which reads the loop's time. Time is kept as
integer nanoseconds, so long runs do not drift.

If every task waits and no timer is set (nothing can ever happen again), the loop raises
:class:`VirtualDeadlock` instead of hanging.
"""

from __future__ import annotations

import asyncio
import math
import selectors
from collections.abc import Coroutine
from typing import Any, TypeVar

from skymason.planner.errors import SkymasonError

__all__ = ["VirtualTimeLoop", "VirtualDeadlock", "run_virtual"]

T = TypeVar("T")


class VirtualDeadlock(SkymasonError, RuntimeError):
    """Every task is waiting and no timer is set: the simulation cannot progress."""


class _VirtualSelector(selectors.BaseSelector):
    """Polls real file descriptors without blocking and advances virtual time instead."""

    def __init__(self, deadlock_real_s: float) -> None:
        self._real = selectors.DefaultSelector()
        self._loop: VirtualTimeLoop | None = None
        self._deadlock_real_s = deadlock_real_s

    def register(self, fileobj, events, data=None):  # type: ignore[no-untyped-def]
        return self._real.register(fileobj, events, data)

    def unregister(self, fileobj):  # type: ignore[no-untyped-def]
        return self._real.unregister(fileobj)

    def modify(self, fileobj, events, data=None):  # type: ignore[no-untyped-def]
        return self._real.modify(fileobj, events, data)

    def get_key(self, fileobj):  # type: ignore[no-untyped-def]
        return self._real.get_key(fileobj)

    def get_map(self):  # type: ignore[no-untyped-def]
        return self._real.get_map()

    def close(self) -> None:
        self._real.close()

    def select(self, timeout: float | None = None):  # type: ignore[no-untyped-def]
        events = self._real.select(0)
        if events or timeout == 0:
            return events
        if timeout is None:
            # Nothing scheduled: only real I/O (e.g. a thread waking the loop) can help.
            events = self._real.select(self._deadlock_real_s)
            if not events:
                raise VirtualDeadlock("every task is waiting and no timer is set")
            return events
        assert self._loop is not None
        self._loop._advance(timeout)
        return events


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    """An event loop whose ``time()`` is virtual and jumps to the next timer when idle."""

    def __init__(self, *, deadlock_real_s: float = 1.0) -> None:
        sel = _VirtualSelector(deadlock_real_s)
        super().__init__(sel)
        sel._loop = self
        self._now_ns = 0
        self._clock_resolution = 1e-9

    def time(self) -> float:
        return self._now_ns / 1e9

    @property
    def _clock_resolution(self) -> float:
        """asyncio runs the timers due before ``time() + _clock_resolution``: at least one
        float step of ``time()``, or past 2**24 s (194 days of mission time) ``time() + 1 ns``
        is ``time()`` and the loop spins on a due timer without ever running it (the same
        value as 1 ns before that)."""
        return max(self._resolution_s, math.ulp(self._now_ns / 1e9))

    @_clock_resolution.setter
    def _clock_resolution(self, value: float) -> None:
        self._resolution_s = value

    def _advance(self, seconds: float) -> None:
        self._now_ns += max(1, math.ceil(seconds * 1e9))


def run_virtual(coro: Coroutine[Any, Any, T], loop: VirtualTimeLoop | None = None) -> T:
    """Run ``coro`` to completion on a virtual-time loop (a new one unless ``loop`` is given).

    >>> async def nap():
    ...     await asyncio.sleep(3600)
    ...     return asyncio.get_running_loop().time()
    >>> run_virtual(nap())
    3600.0
    """
    own = loop is None
    lp = loop or VirtualTimeLoop()
    try:
        return lp.run_until_complete(coro)
    finally:
        if own:
            lp.close()
