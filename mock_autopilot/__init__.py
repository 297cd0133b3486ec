"""mock_autopilot: a SITL-style multicopter emulator speaking real MAVLink 2 over UDP.

Layers (h11 style): :mod:`~mock_autopilot.vehicle` is a sans-IO state machine (bytes and sim
time in, bytes out); :mod:`~mock_autopilot.udp` drives it over asyncio UDP;
:mod:`~mock_autopilot.fleet` starts N of them; :mod:`~mock_autopilot.cli` is the command line.
It speaks what the client adapters speak through their own modules, :mod:`vehicles.geo`
(NED <-> WGS84) and :mod:`vehicles.site_protocol` (TUNNEL site state), re-exported here.
See ``mock_autopilot/README.md``.
"""

from mock_autopilot.errors import ConfigError, FaultSpecError, MockAutopilotError, SiteError, SiteProtocolError
from mock_autopilot.fleet import MockFleet, SpawnLayout
from vehicles.geo import DEFAULT_HOME, GeoOrigin, global_to_ned, ned_to_global
from mock_autopilot.gripper import GripperOutcome, GripperTolerances
from mock_autopilot.site import Site, SiteSlot, site_from_structure
from vehicles.site_protocol import (
    SITE_REQUEST_PAYLOAD_TYPE,
    SITE_STATE_PAYLOAD_TYPE,
    SiteStateAssembler,
    decode_site_state,
    encode_site_state,
)
from mock_autopilot.vehicle import MockVehicle, VehicleConfig

__all__ = [
    "MockFleet", "SpawnLayout", "MockVehicle", "VehicleConfig", "Site", "SiteSlot", "site_from_structure",
    "GeoOrigin", "DEFAULT_HOME", "ned_to_global", "global_to_ned", "GripperOutcome", "GripperTolerances",
    "SITE_STATE_PAYLOAD_TYPE", "SITE_REQUEST_PAYLOAD_TYPE", "encode_site_state", "decode_site_state", "SiteStateAssembler",
    "MockAutopilotError", "ConfigError", "FaultSpecError", "SiteError", "SiteProtocolError",
]
