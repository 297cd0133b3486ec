"""The ArduPilot SITL tier, start-up: what real ArduCopter firmware shows before the work begins.

- Two instances answering as one system id (ArduPilot's default: every SITL instance is
  MAV_SYSID 1 unless told otherwise) are refused before anything is armed, on two URLs and on
  one shared URL; the firmware's own HEARTBEATs (on each instance's SERIAL2) show them disarmed.
- Take-off heights in ArduPilot's frame: NAV_TAKEOFF's altitude is metres above *home*
  (ArduCopter's GCS_Mavlink.cpp takes it ``ABOVE_HOME``); a vehicle switched on 1 m above the
  site origin (on a platform) must still climb to the profile's height above the *site
  origin*, 1 m less above its home, on both backends.

Skipped, with the reason, when no SITL binary is found.
"""

from __future__ import annotations

import asyncio
import time

import pytest

from skymason.mission.config import MissionConfig
from skymason.mission.mavlink_backend import MissionSetupError, fly
from skymason.mission.sitl import SitlFleet, free_udp_ports, sitl_unavailable
from skymason.vehicles.clock import Clock
from skymason.vehicles.flight_profile import FlightProfile
from skymason.vehicles.geo import DEFAULT_HOME, GeoOrigin, ned_to_global
from skymason.vehicles.mavlink import MavlinkVehicle
from skymason.vehicles.mavlink_link import MavlinkLink
from skymason.vehicles.mavsdk_vehicle import connect_mavsdk_fleet

from tests.sitl_support import FirmwareWatch

_WHY = sitl_unavailable()
pytestmark = [pytest.mark.sitl, pytest.mark.skipif(_WHY is not None, reason=f"ArduPilot SITL: {_WHY}")]

SPEEDUP = 5.0
ORIGIN = DEFAULT_HOME


def _home(north_m: float, east_m: float, up_m: float = 0.0) -> GeoOrigin:
    g = ned_to_global(ORIGIN, (north_m, east_m, -up_m))
    return GeoOrigin(g.lat_deg, g.lon_deg, g.alt_m)


@pytest.mark.asyncio
@pytest.mark.parametrize("shared", [False, True], ids=["two_urls", "one_url"])
async def test_two_instances_with_one_system_id_are_refused_before_arming(shared: bool) -> None:
    """Two SITL instances, both system id 1, flown as UAVs 1 and 2: the mission refuses to
    start, with the duplicate named, and neither firmware ever reports itself armed."""
    port = free_udp_ports(2)
    watch_ports = free_udp_ports(2)
    homes = [_home(0.0, -3.0), _home(0.0, 3.0)]
    async with SitlFleet(homes, speedup=SPEEDUP, sysids=[1, 1], mission_ports=[port[0], port[0] if shared else port[1]],
                         serial2=watch_ports) as fleet, FirmwareWatch(watch_ports, ORIGIN) as watch:
        # the watch addresses its requests by system id: both instances are 1 here
        for link in watch.links:
            link.uav = 1
        urls = [fleet.urls[0]] if shared else fleet.urls
        cfg = MissionConfig(uavs=2, structure="gen:segments=1,layers=1,length=1.2", fail_prob=0.0, deconflict=False)
        pattern = r"two vehicles answer as system id 1" if shared else r"carries system id 1, not 2"
        with pytest.raises(MissionSetupError, match=pattern):
            await asyncio.wait_for(fly(cfg, urls, speedup=SPEEDUP, origin=ORIGIN,  # (no 10 s wall floor on the wait)
                                       profile=FlightProfile(connect_timeout_s=15.0, wall_floor_s=0.3)), 60.0)
        await asyncio.sleep(1.0)
        for k in (1, 2):
            hbs = watch.link(k).heartbeats
            assert hbs, f"instance {k} sent no heartbeat on its own link"
            assert not any(h.armed for h in hbs), f"instance {k} was armed"


@pytest.mark.timeout(180)
@pytest.mark.asyncio
async def test_take_off_height_is_above_the_site_origin_in_ardupilots_frame_relative_to_home() -> None:
    """A vehicle switched on 1 m above the site origin: NAV_TAKEOFF's altitude is above home
    on ArduPilot, so the adapters ask for ``flight_alt_m - 1``: the firmware's own
    GLOBAL_POSITION_INT.relative_alt (above home) levels off at 2 m, and its altitude at the
    profile's 3 m above the site origin. pymavlink, then MAVSDK, on the same instance."""
    watch_port = free_udp_ports(1)
    profile = FlightProfile()
    async with SitlFleet([_home(0.0, 0.0, up_m=1.0)], speedup=SPEEDUP, serial2=watch_port) as fleet, \
            FirmwareWatch(watch_port, ORIGIN) as watch:
        clock = Clock(SPEEDUP)
        for backend in ("mavlink", "mavsdk"):
            since = time.monotonic()
            if backend == "mavlink":
                link = await MavlinkLink(fleet.urls[0], clock).open()
                v = MavlinkVehicle(link, 1, origin=ORIGIN, profile=profile)
                close = link.close
            else:
                (v,) = await connect_mavsdk_fleet(fleet.mavsdk_urls, clock, site_bricks=[], origin=ORIGIN,
                                                  profile=profile)
                close = v.close
            try:
                await asyncio.wait_for(v.start(), 100.0)
                await clock.sleep(3.0)  # settled at its take-off height
                rel = watch.link(1).positions[-1].relative_alt_m
                up = -watch.link(1).positions[-1].ned[2]
                peak = watch.max_relative_alt(1, since)
                assert abs(rel - (profile.flight_alt_m - 1.0)) < 0.35, f"{backend}: {rel:.2f} m above home"
                assert abs(up - profile.flight_alt_m) < 0.35, f"{backend}: {up:.2f} m above the site origin"
                assert peak < profile.flight_alt_m - 1.0 + 0.5, f"{backend}: climbed to {peak:.2f} m above home"
                await asyncio.wait_for(v.land_here(), 60.0)
            finally:
                await close()
            assert await watch.wait_landed_and_disarmed([1], 40.0) == [], f"{backend}: not landed and disarmed"
