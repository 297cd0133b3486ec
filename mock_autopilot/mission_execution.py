"""The mock vehicle's mission execution (:class:`MissionMixin`): flying the uploaded mission item
by item (waypoints, take-off, land, RTL, speed and gripper items), MISSION_CURRENT/ITEM_REACHED.

Modes through a mission, as the autopilots report them: PX4 flies take-off, waypoints and a
NAV_LAND item in Mission mode (AUTO.MISSION, also while landing); a NAV_RETURN_TO_LAUNCH item
ends the mission (reached, MISSION_STATE_COMPLETE) and switches to Return (AUTO.RTL), which
lands at home or the closest rally point (the navigator hands the RTL item to the RTL mode).
ArduCopter flies every item in AUTO, the RTL item included (ModeAuto's RTL sub-mode)."""

from __future__ import annotations

import math

from skymason.vehicles.geo import global_to_ned
from skymason.mock_autopilot.mission_protocol import GLOBAL_FRAMES, LOCAL_FRAMES, RELATIVE_ALT_FRAMES, MissionItem
from skymason.mock_autopilot.modes import Behavior
from skymason.mock_autopilot.physics import ON_GROUND_TOLERANCE_M

from skymason.mock_autopilot.vehicle_config import M
from skymason.mock_autopilot.vehicle_state import VehicleState

__all__ = ['MissionMixin']


class MissionMixin(VehicleState):
    """Mission items executed in AUTO/MISSION mode."""

    # ----------------------------------------------------------------- mission ------
    def _mission_changed(self) -> None:
        self.mission.changed = False
        self.mission_current = 0
        self._item_phase = None
        self._item_hold_until = math.inf
        self.mission_state = M.MISSION_STATE_NOT_STARTED if self.mission.items else M.MISSION_STATE_NO_MISSION
        if self.mode.behavior is Behavior.MISSION:
            if self.mission.items:
                self.mission_state = M.MISSION_STATE_ACTIVE
            else:
                self._set_mode(self.modes.hold)
        self._build_mission_current()

    def _item_target(self, item: MissionItem) -> tuple[float, float, float]:
        """Local NED target of ``item``; missing coordinates keep the current ones."""
        k = self.kin
        n, e, d = k.north, k.east, k.down
        if item.frame in LOCAL_FRAMES:
            if item.has_position():
                n, e = item.x / 1e4, item.y / 1e4
            if math.isfinite(item.z):
                d = item.z
            return n, e, d
        if item.has_position():
            n, e, _ = global_to_ned(self.home, item.x / 1e7, item.y / 1e7, self.home.alt_m)
        if math.isfinite(item.z):
            if item.frame in GLOBAL_FRAMES:
                d = self.home.alt_m - item.z
            elif item.frame in RELATIVE_ALT_FRAMES:
                d = -item.z
        return n, e, d

    def _mission_reached(self, seq: int) -> None:
        self._emit(self._mav.mission_item_reached_encode(seq))

    def _mission_logic(self, now_s: float) -> None:
        items = self.mission.items
        if self.mission_state != M.MISSION_STATE_ACTIVE:
            return
        k = self.kin
        for _ in range(len(items) + 2):
            cur = self.mission_current
            if cur >= len(items):
                self.mission_state = M.MISSION_STATE_COMPLETE
                self.mission_current = max(0, len(items) - 1)
                self._item_phase = None
                self._build_mission_current()
                self._statustext(M.MAV_SEVERITY_INFO, "Mission finished")
                return
            item = items[cur]
            if not self.px4 and cur == 0:  # ArduPilot: item 0 is home
                self._advance_item()
                continue
            cmd = item.command
            if self._item_phase is None:
                if not self.armed:
                    return
                if cmd == M.MAV_CMD_NAV_TAKEOFF:
                    _, _, d = self._item_target(item)
                    if not (math.isfinite(item.z) and d < -ON_GROUND_TOLERANCE_M):
                        d = -self.takeoff_alt_m
                    k.set_target(k.north, k.east, min(d, k.down))
                    self._taking_off = True
                    self._item_accept = 0.05
                    self._item_phase = "fly"
                elif cmd in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LOITER_UNLIM):
                    n, e, d = self._item_target(item)
                    k.set_target(n, e, d, math.radians(item.param4) if cmd == M.MAV_CMD_NAV_WAYPOINT and math.isfinite(item.param4) else None)
                    acc = item.param2 if cmd == M.MAV_CMD_NAV_WAYPOINT else 0.0
                    self._item_accept = acc if (math.isfinite(acc) and acc > 0) else self.acceptance_radius_m
                    self._item_phase = "fly"
                elif cmd == M.MAV_CMD_NAV_LAND:
                    n, e, _ = self._item_target(item) if item.has_position() else (k.north, k.east, 0.0)
                    k.set_target(n, e, k.down)
                    self._item_accept = 0.01
                    self._item_phase = "transit"
                elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH and self.px4:
                    # PX4: the RTL item hands over to Return mode; the mission is done
                    self._mission_reached(cur)
                    self.mission_state = M.MISSION_STATE_COMPLETE
                    self._item_phase = None
                    self._build_mission_current()
                    self._set_mode(self.modes.rtl)
                    return
                elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                    self._rtl_phase = None
                    self._item_phase = "rtl"
                    self._rtl_logic(now_s)
                else:
                    self._do_item(item, now_s)
                    self._mission_reached(cur)
                    self._advance_item()
                    continue
                self._build_mission_current()
            # progress of a started navigation item
            phase = self._item_phase
            done = False
            if phase == "fly" and k.distance_to_target() <= self._item_accept + 1e-9:
                if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
                    return
                hold = item.param1 if cmd in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME) else 0.0
                if hold and math.isfinite(hold) and hold > 0:
                    self._item_phase = "hold"
                    self._item_hold_until = now_s + hold
                else:
                    done = True
            elif phase == "hold" and now_s >= self._item_hold_until - 1e-9:
                done = True
            elif phase == "transit" and k.at_target(0.01):
                self._item_phase = "descend"
                k.set_target(k.north, k.east, 0.0)
            elif phase == "descend":
                done = self._touchdown_check(now_s)
            elif phase == "rtl":
                done = self._rtl_logic(now_s)
            if not done:
                return
            self._taking_off = False
            self._item_hold_until = math.inf
            self._mission_reached(cur)
            self._advance_item()

    def _advance_item(self) -> None:
        self.mission_current += 1
        self._item_phase = None
        self._rtl_phase = None
        self._build_mission_current()

    def _do_item(self, item: MissionItem, now_s: float) -> None:
        if item.command == M.MAV_CMD_DO_GRIPPER:
            if self._gripper_enabled():
                self._gripper(item.param2, now_s)
            else:
                self._statustext(M.MAV_SEVERITY_WARNING, "Mission gripper item skipped: gripper disabled")
        elif item.command == M.MAV_CMD_DO_CHANGE_SPEED:
            self._change_speed(item.param1, item.param2)
