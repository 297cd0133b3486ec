"""The mock autopilot ends, non-zero, when one of its vehicles dies (issue 20, item 6).

A vehicle dies when an exception escapes one of its callbacks (the timer chain that ticks it
would end there: it falls silent for good) or when its tick raises several times in a row
(one bad tick is counted and carried on from: tests/test_hostile_links.py). The fleet then
stops every vehicle and names the dead one; ``skymason mock-autopilot`` and ``python -m
skymason.mock_autopilot`` print one error line and exit 1. Faults are injected in-process
(monkeypatch), or by a ``python -c`` wrapper for the process's exit status. 127.0.0.1 only.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from skymason.mock_autopilot import cli
from skymason.mock_autopilot.fleet import DEAD_AFTER_TICK_ERRORS, MockFleet, VehicleDied
from skymason.mock_autopilot.testing import MavlinkClient
from skymason.mock_autopilot.udp import free_udp_ports
from skymason.mock_autopilot.vehicle import MockVehicle

ROOT = Path(__file__).resolve().parents[1]
SPEEDUP = 10.0


def _raise_for(system_id: int, after_s: float = 1.0):
    """A MockVehicle.tick that raises for ``system_id`` from sim second ``after_s`` on."""
    real = MockVehicle.tick

    def tick(self: MockVehicle, now_s: float):
        if self.system_id == system_id and now_s >= after_s:
            raise RuntimeError("injected fault\nin the tick")
        return real(self, now_s)

    return tick


@pytest.mark.asyncio
async def test_a_vehicle_whose_tick_keeps_raising_ends_the_fleet_and_stops_the_others(monkeypatch):
    monkeypatch.setattr(MockVehicle, "tick", _raise_for(2))
    async with MockFleet(3, speedup=SPEEDUP) as fleet:
        c = MavlinkClient()
        await c.listen("127.0.0.1", fleet.client_ports[0])
        try:
            died = await asyncio.wait_for(fleet.wait_failure(), 30.0)
            assert isinstance(died, VehicleDied) and fleet.failure is died
            assert (died.uav, died.system_id) == (2, 2) and isinstance(died.exception, RuntimeError)
            assert str(died) == ("UAV 2 (system id 2) died of RuntimeError: injected fault in the tick; "
                                 "the other vehicles were stopped")
            assert fleet.endpoints[1].tick_errors == DEAD_AFTER_TICK_ERRORS
            assert all(ep.transport is None for ep in fleet.endpoints)  # every vehicle stopped, not only UAV 2
            n = len(c.history)
            await asyncio.sleep(0.3)
            assert len(c.history) == n  # UAV 1 sends nothing any more
            assert fleet.summary()["vehicle_died"] == str(died)
        finally:
            c.close()


@pytest.mark.asyncio
async def test_an_exception_that_escapes_the_timer_is_a_death_too():
    """A tick that returns something that is not a datagram: ``sendto`` raises TypeError
    outside the tick's own guard, and the timer chain would end there, silently."""
    async with MockFleet(2, speedup=SPEEDUP) as fleet:
        await asyncio.sleep(0.1)
        fleet.vehicle(1).tick = lambda now_s: [42]  # type: ignore[method-assign]
        died = await asyncio.wait_for(fleet.wait_failure(), 30.0)
        assert (died.uav, type(died.exception)) == (1, TypeError)
        assert str(died).startswith("UAV 1 (system id 1) died of TypeError: ")
        assert "\n" not in str(died) and all(ep.transport is None for ep in fleet.endpoints)


@pytest.mark.asyncio
async def test_one_bad_tick_is_not_a_death():
    async with MockFleet(1, speedup=SPEEDUP) as fleet:
        v = fleet.vehicle(1)
        real, calls = v.tick, [0]

        def tick(now_s):
            calls[0] += 1
            if calls[0] % 2 == 0:  # every other tick: never twice in a row
                raise RuntimeError("a bug in some ticks")
            return real(now_s)

        v.tick = tick  # type: ignore[method-assign]
        await asyncio.sleep(0.5)
        assert fleet.endpoints[0].tick_errors >= DEAD_AFTER_TICK_ERRORS and fleet.failure is None
        assert fleet.endpoints[0].transport is not None


def _args(port: int, *extra: str) -> list[str]:
    return ["--vehicles", "3", "--structure", "none", "--speedup", str(SPEEDUP), "--bind-port-base", "0",
            "--gcs-port", "0", "--target-port", str(port), "--duration", "60", "--quiet", *extra]


def test_the_cli_exits_1_with_one_line_naming_the_vehicle(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(MockVehicle, "tick", _raise_for(3))
    port = free_udp_ports(1)[0]
    summary = tmp_path / "mock.json"
    t0 = time.monotonic()
    assert cli.main(_args(port, "--summary-json", str(summary)), prog="skymason mock-autopilot") == 1
    assert time.monotonic() - t0 < 50  # ended by the death, not by --duration 60
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("skymason:")]
    assert err == ["skymason: error: UAV 3 (system id 3) died of RuntimeError: injected fault in the tick; "
                   "the other vehicles were stopped"]
    assert json.loads(summary.read_text())["vehicle_died"].startswith("UAV 3 (system id 3) died")


def test_python_m_mock_autopilot_exits_non_zero_when_a_vehicle_dies():
    port = free_udp_ports(1)[0]
    code = (
        "import runpy, sys\n"
        "from skymason.mock_autopilot.vehicle import MockVehicle\n"
        "real = MockVehicle.tick\n"
        "def tick(self, now_s):\n"
        "    if self.system_id == 2 and now_s > 1.0:\n"
        "        raise ZeroDivisionError('boom')\n"
        "    return real(self, now_s)\n"
        "MockVehicle.tick = tick\n"
        f"sys.argv = ['mock-autopilot'] + {_args(port)!r}\n"
        "runpy.run_module('skymason.mock_autopilot', run_name='__main__')\n"
    )
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=100)
    assert p.returncode == 1, p.stderr
    last = p.stderr.strip().splitlines()[-1]
    assert last == "mock-autopilot: error: UAV 2 (system id 2) died of ZeroDivisionError: boom; the other vehicles were stopped"
