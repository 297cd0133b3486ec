"""pytest fixtures for tests that need mock vehicles.

Enable project-wide with ``pytest_plugins = ["skymason.mock_autopilot.pytest_plugin"]`` in the root
``conftest.py``, or import the fixtures into a test module
(``from mock_autopilot.pytest_plugin import mock_fleet, mavlink_client``).

``mock_fleet`` is a factory: ``fleet = await mock_fleet(3, speedup=20, fail_prob=0.25, seed=1)``
takes :class:`~skymason.mock_autopilot.fleet.MockFleet` arguments, starts the fleet on free loopback
ports and closes it at teardown. ``mavlink_client`` is a factory of listening
:class:`~skymason.mock_autopilot.testing.MavlinkClient` objects: ``client = await mavlink_client(port)``.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

import pytest_asyncio

from skymason.mock_autopilot.fleet import MockFleet
from skymason.mock_autopilot.testing import MavlinkClient

__all__ = ["mock_fleet", "mavlink_client"]


@pytest_asyncio.fixture
async def mock_fleet() -> AsyncIterator[Callable[..., Awaitable[MockFleet]]]:
    fleets: list[MockFleet] = []

    async def factory(n: int = 1, **kwargs: Any) -> MockFleet:
        fleet = MockFleet(n, **kwargs)
        await fleet.start()
        fleets.append(fleet)
        return fleet

    yield factory
    for f in fleets:
        f.close()


@pytest_asyncio.fixture
async def mavlink_client() -> AsyncIterator[Callable[..., Awaitable[MavlinkClient]]]:
    clients: list[MavlinkClient] = []

    async def factory(port: int, host: str = "127.0.0.1") -> MavlinkClient:
        c = MavlinkClient()
        await c.listen(host, port)
        clients.append(c)
        return c

    yield factory
    for c in clients:
        c.close()
