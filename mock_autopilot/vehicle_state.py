"""The state of one mock vehicle (:class:`VehicleState`): configuration, kinematics, mode, gripper,
parameters, mission, faults, signing; sans-IO like the rest of the mock."""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from skymason.mock_autopilot.errors import ConfigError
from skymason.planner.separation import SeparationMonitor
from skymason.vehicles.geo import GeoOrigin, LocalNed, ned_to_global
from skymason.mock_autopilot.gripper import Gripper
from skymason.mock_autopilot.mission_protocol import MissionItem, MissionServer
from skymason.mock_autopilot.modes import FlightMode, mode_table
from skymason.mock_autopilot.params import ParamStore, ardupilot_params, px4_params
from skymason.mock_autopilot.physics import ON_GROUND_TOLERANCE_M, Kinematics
from skymason.mock_autopilot.site import Site
from skymason.vehicles.signing import MavlinkSigner, SignatureVerifier


from skymason.mock_autopilot.vehicle_config import GRIP_NEUTRAL_PWM, M, VehicleConfig

__all__ = ['VehicleState']


class VehicleState:
    """The state of one mock vehicle, and the queries on it; the behaviour lives in the mixins
    that :class:`~skymason.mock_autopilot.vehicle.MockVehicle` combines (telemetry, flight,
    mission execution, commands). Each mixin may call the others' methods declared below."""

    # set by the mixins' initialisers and parameter loading (see _apply_params, _init_messages)
    takeoff_alt_m: float
    acceptance_radius_m: float
    rtl_alt_m: float
    disarm_delay_s: float
    _descent_m_s: float  # WPNAV_SPEED_DN / MPC_Z_VEL_MAX_DN
    _land_speed_m_s: float  # ArduPilot LAND_SPEED (below LAND_ALT_LOW)
    _homemsg: Any  # HOME_POSITION as the telemetry room sends it (set by _init_messages)
    _builders: dict[int, Callable[[], None]]

    def __init__(self, config: VehicleConfig, site: Site | None = None, *, now_s: float = 0.0,
                 wall_clock: Callable[[], float] = time.time):
        self.config = c = config
        self.system_id = c.system_id
        self.site = site if site is not None else Site([], (0.0, 0.0, 0.0))
        self.px4 = c.autopilot == "px4"
        self.home = GeoOrigin(*c.home)
        self.spawn = LocalNed(float(c.spawn[0]), float(c.spawn[1]), min(float(c.spawn[2]), 0.0))
        self._mav = M.MAVLink(None, srcSystem=c.system_id, srcComponent=M.MAV_COMP_ID_AUTOPILOT1)
        self._rx = M.MAVLink(None, srcSystem=c.system_id, srcComponent=M.MAV_COMP_ID_AUTOPILOT1)
        self._rx.robust_parsing = True
        self.kin = Kinematics(*self.spawn, horizontal_speed_m_s=c.horizontal_speed_m_s,
                              climb_rate_m_s=c.climb_rate_m_s, descent_rate_m_s=c.descent_rate_m_s)
        self.kin.max_speed_m_s = self.max_speed_m_s = max(c.max_speed_m_s, c.horizontal_speed_m_s)
        self.kin.max_vertical_m_s = self.max_vertical_m_s = max(c.max_vertical_speed_m_s, c.climb_rate_m_s,
                                                                c.descent_rate_m_s)
        self.kin.max_range_m = c.max_range_m
        self.kin.max_height_m = c.max_altitude_m
        # MAVLink 2 signing (VehicleConfig.signing_key): sign everything sent, verify everything heard
        self._signer: MavlinkSigner | None = None
        self._verifier: SignatureVerifier | None = None
        if c.signing_key is not None:
            assert isinstance(c.signing_key, bytes)  # (VehicleConfig parses it into its 32 bytes)
            self._signer = MavlinkSigner(self._mav, c.signing_key, link_id=c.signing_link_id, wall_clock=wall_clock)
            self._verifier = SignatureVerifier(c.signing_key, wall_clock=wall_clock)
        self.refused: dict[str, int] = {"INJECT_FAILURE": 0, "PARAM_SET": 0}
        """Privileged requests refused for their source (unsigned / not from a configured link)."""
        self.errors: dict[str, int] = {"handler": 0, "encode": 0, "build": 0}
        """Malformed input or output survived: a handler that raised on a message's fields, a
        message that did not pack (then clamped to its field ranges), a telemetry builder that raised."""
        self.last_datagram_valid = 0  # MAVLink packets accepted from the last datagram (signature checked)
        self.last_datagram_signed = 0  # ... of which validly signed
        self._src_trusted = True  # the message being handled comes from an authorised source
        self._src_signed = False
        self._gripper_rng = random.Random(f"mock_autopilot:{c.seed}:{c.system_id}:gripper")
        self._loss_rng = random.Random(f"mock_autopilot:{c.seed}:{c.system_id}:link")
        self._loss = c.packet_loss_pct / 100.0
        self.gripper = Gripper(self.site, c.system_id, fail_prob=c.fail_prob, rng=self._gripper_rng, tolerances=c.gripper)
        self.gripper_pwm = GRIP_NEUTRAL_PWM  # the gripper servo's output (SERVO_OUTPUT_RAW): neutral at boot
        make = px4_params if self.px4 else ardupilot_params
        self.params = ParamStore(make(system_id=c.system_id, takeoff_alt_m=c.takeoff_alt_m,
                                      horizontal_speed_m_s=c.horizontal_speed_m_s, climb_rate_m_s=c.climb_rate_m_s,
                                      descent_rate_m_s=c.descent_rate_m_s, **({} if self.px4 else {"speedup": c.speedup})),
                                 bytewise=self.px4)
        self.modes = mode_table(c.autopilot)
        self.mode: FlightMode = self.modes.initial
        self.armed = False
        self.crashed = False
        self._link_off = False
        self._silent_until = -math.inf
        self._outages = sorted((float(s), float(s) + float(d)) for s, d in c.outages)
        self._crash_at = math.inf if c.crash_at_s is None else float(c.crash_at_s)
        self._t0 = now_s
        self._t = now_s
        self.airspace: SeparationMonitor | None = None  # the fleet's separation monitor, if it watches
        self._air_t: float | None = None  # when the airspace last heard of this vehicle in the air
        self._out: list[bytes] = []
        self._pending: str | None = None  # fault to apply after the current output is flushed
        self.mission = MissionServer(self._mav, timeout_s=c.protocol_timeout_wall_s * c.speedup)
        self.mission_current = 0
        self._gripper_commands = 0
        self._grip_report: tuple[float, str] | None = None  # ArduPilot: (sim time, "Gripper load grabbed"/"released")
        self.mission_state = M.MISSION_STATE_NO_MISSION
        self._item_phase: str | None = None
        self._item_hold_until = math.inf
        self._item_accept = 0.3
        self._rtl_phase: str | None = None
        self._taking_off = False
        self._disarm_at = math.inf
        self._setpoint: tuple[float, float, float, float | None] | None = None
        self._cmd_cache: dict[tuple[tuple[int, int], int], tuple[tuple[float, ...], int, float]] = {}
        self._cmd_cache_s = max(60.0, 10.0 * c.speedup)
        self._flight_time_s = 0.0
        self._apply_params()
        self._reported = (self.armed, self.mode.custom_mode, self.landed_state)
        self._site_cache: tuple[int, list[tuple[int, bytes]]] = (-1, [])
        self._init_commands()
        self._init_messages()
        self._init_streams(now_s)
        if not self.px4:  # ArduPilot: home is item 0 of the (empty) mission
            h = self._homemsg
            self.mission.upload_text = "Flight plan received"
            self.mission.home_item = MissionItem(0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                                                 h.latitude, h.longitude, h.altitude / 1000.0)
        # setpoints and manual control (issue 13)
        from skymason.mock_autopilot.physics import Motion  # (here to keep this block in one place)
        stream_floor_s = 0.5 * c.speedup  # 0.5 s wall: clients stream in wall time, whatever the speed-up
        self.setpoint_timeout_s = max(0.5 if self.px4 else 3.0, stream_floor_s)
        """Sim seconds a velocity-type setpoint is flown without a newer one (PX4 offboard loss
        0.5 s, ArduPilot ``GUID_TIMEOUT`` 3 s; at least 0.5 s wall), then the vehicle holds."""
        self.manual_timeout_s = max(0.5 if self.px4 else 3.0, stream_floor_s)
        """The same for MANUAL_CONTROL (PX4 ``COM_RC_LOSS_T`` 0.5 s, ArduPilot ``RC_OVERRIDE_TIME`` 3 s)."""
        self._control_until = math.inf  # sim time the current velocity-type command times out
        self._control_source = "setpoint"  # ... and what gave it: "setpoint" or "manual"
        self._sp_motion: tuple[float, Motion] | None = None  # (sim time, last velocity-type setpoint), for Offboard
        self._sp_integrate: tuple[str, float] | None = None  # (kind, sim time) of the last acceleration / rate setpoint
        self._refusal_t: dict[str, float] = {}  # sim time each refusal STATUSTEXT was last sent
        # geofence, rally points, injected failures (issue 13)
        from skymason.mock_autopilot.geofence import FenceMonitor, Zone  # (here to keep this block in one place)
        self.failures: dict[int, int] = {}
        """Injected failures now: FAILURE_UNIT -> FAILURE_TYPE (see safety.py)."""
        self._failure_since: dict[int, float] = {}  # sim time each failure was injected
        self._fence_monitor = FenceMonitor(backup=not self.px4)  # ArduCopter's backup fences
        self._fence_zones: tuple[Zone, ...] = ()  # the uploaded fence, local metres
        self._rally: tuple[tuple[float, float], ...] = ()  # the uploaded rally points (north, east)
        self._safety_lists = (0, 0)  # the fence and rally list versions parsed
        self._safety_cache: tuple[tuple[int, int, int], object] = ((-1, -1, -1), None)  # (versions, _SafetyConfig)
        self._fs_latched: set[str] = set()  # failsafe causes that acted and have not cleared
        self._frozen_ne: tuple[float, float] | None = None  # the horizontal estimate while it is invalid
        self._gps_rng = random.Random(f"mock_autopilot:{c.seed}:{c.system_id}:gps")
        self._rc_lost_at_arming = False
        self._battery_level_at_arming = 0
        self._battery_acted = 0  # the battery warning level last acted on
        self._battery_since: tuple[int, float] | None = None  # ArduPilot: (level, since) of a level below its threshold
        self._silent_since: float | None = None  # the data link has been silent since
        self._failsafe_mode: FlightMode | None = None  # the mode a failsafe switched to (held until a mode change)

    # ================================================================ public API ====
    @property
    def position(self) -> LocalNed:
        """Current local NED position of the gripper/vehicle, metres."""
        k = self.kin
        return LocalNed(k.north, k.east, k.down)

    @property
    def holding_brick(self) -> bool:
        return self.gripper.holding

    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE now."""
        k = self.kin
        target_above = k.td < -ON_GROUND_TOLERANCE_M
        if k.on_ground:
            return M.MAV_LANDED_STATE_TAKEOFF if (self.armed and target_above) else M.MAV_LANDED_STATE_ON_GROUND
        if self._taking_off:
            return M.MAV_LANDED_STATE_TAKEOFF
        if self.armed and not target_above and k.vd > 0:
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    def is_silent(self, now_s: float) -> bool:
        """True while the vehicle sends nothing and hears nothing (crash, outage, link failure)."""
        return self.crashed or self._link_off or now_s < self._silent_until

    def crash(self, now_s: float | None = None) -> None:
        """Crash now: fall to the ground, lose any brick, stay silent for good."""
        if self.crashed:
            return
        self.crashed = True
        self.armed = False
        self.kin.down = self.kin.td = 0.0
        self.kin.hold()
        self.gripper.lose_brick()

    def start_outage(self, now_s: float, duration_s: float) -> None:
        """Go silent (both directions) for ``duration_s`` sim seconds from ``now_s``; the vehicle keeps flying."""
        if duration_s <= 0:
            raise ConfigError(f"outage duration must be positive, got {duration_s!r}")
        self._silent_until = max(self._silent_until, now_s + duration_s)

    @property
    def signing(self) -> bool:
        """True if MAVLink 2 signing is on (``VehicleConfig.signing_key``)."""
        return self._verifier is not None

    @property
    def signing_stats(self) -> dict[str, int]:
        """Verdicts on the packets heard with signing on: ``ok``, and the rejected ``unsigned``,
        ``bad_signature``, ``replayed`` and ``stale`` (all 0 with signing off)."""
        if self._verifier is None:
            return {k: 0 for k in ("ok", "unsigned", "bad_signature", "replayed", "stale")}
        return dict(self._verifier.stats)

    def _time_boot_ms(self) -> int:
        return int((self._t - self._t0) * 1000.0) & 0xFFFFFFFF

    def _battery_pct(self) -> float:
        return max(0.0, 100.0 - 100.0 * self._flight_time_s / self.config.battery_endurance_s)

    def _global(self) -> tuple[int, int, int]:
        k = self.kin
        g = ned_to_global(self.home, (k.north, k.east, k.down))
        return round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), round(g.alt_m * 1000.0)

    if TYPE_CHECKING:  # provided by the mixins (see MockVehicle)
        def _apply_params(self) -> None: ...
        def _arm(self) -> int: ...
        def _build_autopilot_version(self) -> None: ...
        def _build_grasp(self, lie: bool=False) -> None: ...
        def _build_home(self) -> None: ...
        def _build_lying_grasp(self) -> None: ...
        def _build_mission_current(self) -> None: ...
        def _build_site_state(self) -> None: ...
        def _build_servo_output(self) -> None: ...
        def _change_speed(self, kind: float, speed: float) -> bool: ...
        def _disarm(self, *, auto: bool=False, force: bool=False) -> int: ...
        def _emit(self, msg: Any) -> None: ...
        def _gripper(self, action: float, now_s: float) -> int: ...
        def _init_commands(self) -> None: ...
        def _init_messages(self) -> None: ...
        def _init_streams(self, now_s: float) -> None: ...
        def _mission_logic(self, now_s: float) -> None: ...
        def _prearm_ok(self) -> bool: ...
        def _rtl_logic(self, now_s: float) -> bool: ...
        def _set_mode(self, mode: FlightMode) -> int: ...
        def _statustext(self, severity: int, text: str) -> None: ...
        def _touchdown_check(self, now_s: float) -> bool: ...
        def set_message_rate(self, msg_id: int, rate_hz: float | None) -> bool: ...
        # safety.py (geofence, rally points, injected failures; issue 13)
        def _safety_logic(self, now_s: float) -> None: ...
        def _rtl_point(self) -> tuple[float, float]: ...
        def _position_valid(self) -> bool: ...
        def _mode_refusal(self, mode: FlightMode) -> int | None: ...
        def _arm_refusal(self) -> int | None: ...
        def _on_armed(self) -> None: ...
        def _fence_refusal(self, n: float, e: float, d: float) -> int | None: ...
        def _gripper_enabled(self) -> bool: ...
        def _estimate_ned(self, noisy: bool = True) -> tuple[float, float, float]: ...
        def _gps_noise(self) -> tuple[float, float]: ...
        def _gps_fix(self) -> tuple[int, int, int, int, int, int]: ...
        def _reported_battery_pct(self) -> float: ...
        def _battery_charge_state(self) -> int: ...
        def _battery_capacity_mah(self) -> float: ...
        def _sensor_health(self, health: int) -> int: ...
        def _failsafe_active(self) -> bool: ...
        def _build_fence_status(self) -> None: ...
        def inject_failure(self, unit: int, ftype: int, now_s: float | None = None) -> int: ...
