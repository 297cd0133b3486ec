"""The site process watching real ArduCopter firmware (ArduPilot SITL, ``mission/sitl.py``):
its gripper servo (``gripper.parm``: SERVO8_FUNCTION 28) on SERIAL1's SERVO_OUTPUT_RAW, read
as AP_Gripper drives it, decides a grab at the stock and a placement, on the ground.

Skipped, with the reason, when no SITL binary is found.
"""

from __future__ import annotations

import asyncio

import pytest
from pymavlink.dialects.v20 import common as M

from skymason.mission.sitl import SitlFleet, free_udp_ports, sitl_unavailable
from skymason.vehicles.clock import Clock
from skymason.vehicles.geo import DEFAULT_HOME
from skymason.vehicles.mavlink_link import MavlinkLink
from skymason.vehicles.site_link import SiteLink
from skymason.worksite.model import WorkSite
from skymason.worksite.process import SiteProcess
from skymason.worksite.site import Site, SiteSlot

_WHY = sitl_unavailable()
pytestmark = [pytest.mark.sitl, pytest.mark.skipif(_WHY is not None, reason=f"ArduPilot SITL: {_WHY}")]

SPEEDUP = 5.0
HOST = "127.0.0.1"


@pytest.mark.timeout(120)
@pytest.mark.asyncio
async def test_the_site_reads_ardupilots_gripper_servo():
    watch, listen = free_udp_ports(2)
    clock = Clock(SPEEDUP)
    # the stock and a slot where the vehicle stands: SITL's vehicle origin is 0.1 m above its home
    work = WorkSite(Site([SiteSlot(1, 0.0, 0.0, 0.0)], stock=(0.0, 0.0, 0.0)), fail_prob=0.0)
    async with SitlFleet([DEFAULT_HOME], speedup=SPEEDUP, serial1=[watch]) as fleet:
        async with SiteProcess(work, DEFAULT_HOME, [f"udpin:{HOST}:{watch}"], f"udpout:{HOST}:{listen}",
                               clock=clock) as site, \
                SiteLink(f"udpin:{HOST}:{listen}", clock, site_bricks=[1]) as sl, \
                MavlinkLink(fleet.urls[0], clock) as link:
            assert await link.wait_for(1, lambda s: s.heartbeat is not None, 60 * SPEEDUP)
            sensor = sl.grasp_sensor(1)
            first = await sensor.wait(150 * SPEEDUP)  # (once SITL has a position: its GPS fix)
            assert first is not None and first[:2] == (False, False), "GRIP_NEUTRAL at boot: open, nothing held"
            for action, held in ((1, True), (0, False)):
                mark = sensor.mark()
                ack = await link.command(1, M.MAV_CMD_DO_GRIPPER, (1, action), timeout_s=2 * SPEEDUP)
                assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED  # ArduPilot: the servo moved
                got = await sensor.wait(10 * SPEEDUP, after=mark, closed=action == 1)
                assert got is not None and got[0] is held
            assert await asyncio.wait_for(sl.site_source(1).observe(), 30) == frozenset({1})
    assert [e.result.outcome.name for e in site.events] == ["GRABBED", "PLACED"]
