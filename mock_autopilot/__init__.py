"""mock_autopilot: a SITL-style multicopter emulator speaking real MAVLink 2 over UDP.

Layers (h11 style): :mod:`~skymason.mock_autopilot.vehicle` is a sans-IO state machine (bytes and sim
time in, bytes out); :mod:`~skymason.mock_autopilot.udp` drives it over asyncio UDP;
:mod:`~skymason.mock_autopilot.fleet` starts N of them; :mod:`~skymason.mock_autopilot.cli` is the command line.
It speaks what the client adapters speak through their own modules, :mod:`skymason.vehicles.geo`
(NED <-> WGS84) and :mod:`skymason.vehicles.site_protocol` (TUNNEL site state), re-exported here.
Its pytest fixtures (``mock_fleet``, ``mavlink_client``) are in
:mod:`skymason.mock_autopilot.pytest_plugin`: ``pytest_plugins = ["skymason.mock_autopilot.pytest_plugin"]``
in a ``conftest.py``. The public API is the names below (``__all__``). See
``mock_autopilot/README.md``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from skymason._lazy import lazy_exports

_EXPORTS = {
    "MockFleet": "mock_autopilot.fleet", "SpawnLayout": "mock_autopilot.fleet",
    "MockVehicle": "mock_autopilot.vehicle", "VehicleConfig": "mock_autopilot.vehicle",
    "Site": "mock_autopilot.site", "SiteSlot": "mock_autopilot.site", "site_from_structure": "mock_autopilot.site",
    "GeoOrigin": "vehicles.geo", "DEFAULT_HOME": "vehicles.geo", "ned_to_global": "vehicles.geo",
    "global_to_ned": "vehicles.geo", "GripperOutcome": "mock_autopilot.gripper",
    "GripperTolerances": "mock_autopilot.gripper",
    "SITE_STATE_PAYLOAD_TYPE": "vehicles.site_protocol", "SITE_REQUEST_PAYLOAD_TYPE": "vehicles.site_protocol",
    "encode_site_state": "vehicles.site_protocol", "decode_site_state": "vehicles.site_protocol",
    "SiteStateAssembler": "vehicles.site_protocol",
    "MockAutopilotError": "mock_autopilot.errors", "ConfigError": "mock_autopilot.errors",
    "FaultSpecError": "mock_autopilot.errors", "SiteError": "mock_autopilot.errors",
    "SiteProtocolError": "mock_autopilot.errors",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from skymason.mock_autopilot.errors import ConfigError as ConfigError, FaultSpecError as FaultSpecError
    from skymason.mock_autopilot.errors import MockAutopilotError as MockAutopilotError, SiteError as SiteError
    from skymason.mock_autopilot.errors import SiteProtocolError as SiteProtocolError
    from skymason.mock_autopilot.fleet import MockFleet as MockFleet, SpawnLayout as SpawnLayout
    from skymason.mock_autopilot.gripper import GripperOutcome as GripperOutcome
    from skymason.mock_autopilot.gripper import GripperTolerances as GripperTolerances
    from skymason.mock_autopilot.site import Site as Site, SiteSlot as SiteSlot
    from skymason.mock_autopilot.site import site_from_structure as site_from_structure
    from skymason.mock_autopilot.vehicle import MockVehicle as MockVehicle, VehicleConfig as VehicleConfig
    from skymason.vehicles.geo import DEFAULT_HOME as DEFAULT_HOME, GeoOrigin as GeoOrigin
    from skymason.vehicles.geo import global_to_ned as global_to_ned, ned_to_global as ned_to_global
    from skymason.vehicles.site_protocol import SITE_REQUEST_PAYLOAD_TYPE as SITE_REQUEST_PAYLOAD_TYPE
    from skymason.vehicles.site_protocol import SITE_STATE_PAYLOAD_TYPE as SITE_STATE_PAYLOAD_TYPE
    from skymason.vehicles.site_protocol import SiteStateAssembler as SiteStateAssembler
    from skymason.vehicles.site_protocol import decode_site_state as decode_site_state
    from skymason.vehicles.site_protocol import encode_site_state as encode_site_state
