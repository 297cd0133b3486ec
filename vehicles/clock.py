"""The mission clock: one notion of time for the whole mission.

Mission code and vehicle adapters never call ``time.time()`` or ``asyncio.sleep`` directly:
they ask a :class:`Clock`. A clock reads the running asyncio loop's time, scaled by
``speedup``:

- on a :class:`skymason.mission.virtual_time.VirtualTimeLoop` the loop's time jumps to the next timer
  whenever every task is waiting, so a 300 s mission runs in milliseconds;
- on an ordinary loop with ``speedup=1`` it is the wall clock (field use);
- on an ordinary loop with ``speedup=K`` it runs K times faster than the wall clock, to match
  a mock autopilot (or SITL) run with the same speed factor. Every timeout taken through the
  clock is scaled the same way.

All durations are mission seconds.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable

__all__ = ["Clock"]


class Clock:
    """Mission time in seconds since the clock was started, on the running loop.

    >>> async def demo():
    ...     clock = Clock()
    ...     await clock.sleep(0)
    ...     return clock.now() >= 0
    >>> asyncio.run(demo())
    True
    """

    def __init__(self, speedup: float = 1.0) -> None:
        if speedup <= 0:
            raise ValueError("speedup must be positive")
        self.speedup = float(speedup)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._t0 = 0.0

    def _bind(self) -> asyncio.AbstractEventLoop:
        loop = asyncio.get_running_loop()
        if self._loop is not loop:
            self._loop = loop
            self._t0 = loop.time()
        return loop

    def start(self, at_s: float = 0.0) -> None:
        """Make the mission time now ``at_s`` seconds (0: a new mission; a resumed one goes
        on from where it stopped). Call from inside the running loop."""
        self._loop = asyncio.get_running_loop()
        self._t0 = self._loop.time() - at_s / self.speedup

    def now(self) -> float:
        """Mission seconds since :meth:`start` (or since first use)."""
        loop = self._loop
        if loop is None:
            loop = self._bind()
        return (loop.time() - self._t0) * self.speedup

    async def sleep(self, seconds: float) -> None:
        """Sleep ``seconds`` mission seconds."""
        await asyncio.sleep(seconds / self.speedup if seconds > 0 else 0)

    async def sleep_until(self, t: float) -> None:
        """Sleep until mission time ``t`` (seconds); returns at once if already past."""
        await self.sleep(t - self.now())

    def call_at(self, t: float, callback: Callable[..., object], *args: object) -> asyncio.TimerHandle:
        """Schedule ``callback(*args)`` at mission time ``t`` seconds."""
        loop = self._bind()
        return loop.call_at(self._t0 + t / self.speedup, callback, *args)

    def to_loop_seconds(self, seconds: float) -> float:
        """Convert a mission duration to loop (wall or virtual) seconds."""
        return seconds / self.speedup

    @contextlib.asynccontextmanager
    async def fail_after(self, seconds: float) -> AsyncIterator[None]:
        """Raise :class:`TimeoutError` if the block runs longer than ``seconds`` mission seconds."""
        self._bind()
        async with asyncio.timeout(seconds / self.speedup):
            yield
