"""The server side of the MAVLink mission protocol, sans-IO.

Handles upload (MISSION_COUNT -> MISSION_REQUEST_INT ... MISSION_ITEM_INT -> MISSION_ACK),
download (MISSION_REQUEST_LIST -> MISSION_COUNT, MISSION_REQUEST_INT/MISSION_REQUEST ->
MISSION_ITEM_INT/MISSION_ITEM, final MISSION_ACK) and MISSION_CLEAR_ALL, for the mission, fence
and rally lists. A fence or rally upload is checked when complete
(:func:`~skymason.mock_autopilot.geofence.validate_fence_items`): one the vehicle could not
enforce is answered with the MISSION_ACK error that says why (MAV_MISSION_UNSUPPORTED for a
command that is not a fence/rally command, MAV_MISSION_UNSUPPORTED_FRAME for a local frame,
MAV_MISSION_INVALID_PARAM1 for a bad vertex count or radius) and a STATUSTEXT, and the stored
list is kept. ``versions`` counts the changes of each list. Legacy float MISSION_ITEM
uploads are accepted too. Messages go in decoded (pymavlink objects) and come out as message
objects built with the vehicle's :class:`pymavlink` ``MAVLink`` encoder; no I/O, no clock:
``now_s`` is the vehicle's sim time, and the item re-request timeout is given in sim seconds.

Mission items are kept as received (``MISSION_ITEM_INT`` units: ``x``/``y`` are degrees * 1e7
for global frames, metres * 1e4 for local frames; ``z`` metres).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from skymason.mock_autopilot.geofence import validate_fence_items, validate_rally_items

__all__ = ["MissionItem", "MissionServer", "GLOBAL_FRAMES", "RELATIVE_ALT_FRAMES", "LOCAL_FRAMES"]

GLOBAL_FRAMES = frozenset({mavlink2.MAV_FRAME_GLOBAL, mavlink2.MAV_FRAME_GLOBAL_INT})
"""Frames whose altitude is AMSL."""
RELATIVE_ALT_FRAMES = frozenset({
    mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink2.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
})
"""Frames whose altitude is above home (terrain frames are treated alike: the ground is flat)."""
LOCAL_FRAMES = frozenset({mavlink2.MAV_FRAME_LOCAL_NED})
_FLOAT_XY_FRAMES = GLOBAL_FRAMES | RELATIVE_ALT_FRAMES
MAX_ITEMS = 2000
"""Most items a mission (fence, rally) list may hold: a larger MISSION_COUNT is answered NO_SPACE."""


@dataclass(slots=True)
class MissionItem:
    """One stored mission item in MISSION_ITEM_INT form."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0

    @classmethod
    def from_message(cls, msg: Any) -> MissionItem:
        """From a decoded MISSION_ITEM_INT or (legacy, float) MISSION_ITEM."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            if msg.frame in _FLOAT_XY_FRAMES:
                x, y = round(x * 1e7), round(y * 1e7)
            else:
                x, y = round(x * 1e4), round(y * 1e4)
        return cls(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2,
                   msg.param3, msg.param4, int(x), int(y), float(msg.z), getattr(msg, "mission_type", 0) or 0)

    def has_position(self) -> bool:
        """True if x/y give a position (not both zero/NaN-like)."""
        return self.frame in (_FLOAT_XY_FRAMES | LOCAL_FRAMES) and not (self.x == 0 and self.y == 0)


@dataclass(slots=True)
class _Upload:
    peer: tuple[int, int]
    mission_type: int
    count: int
    items: list[MissionItem] = field(default_factory=list)
    deadline: float = math.inf
    retries: int = 0


class MissionServer:
    """Mission storage and transfer state of one vehicle.

    ``mav`` is the vehicle's pymavlink ``MAVLink`` object, used only to build messages.
    ``timeout_s`` is how long (sim seconds) to wait for an item before re-requesting it,
    ``max_retries`` how many re-requests before the upload is abandoned.
    After a call, ``changed`` is ``True`` if the stored *mission* (type 0) was replaced or cleared.
    """

    def __init__(self, mav: Any, *, timeout_s: float, max_retries: int = 5):
        self.mav = mav
        self.timeout_s = timeout_s
        self.max_retries = max_retries
        self.lists: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        self.versions: dict[int, int] = {0: 0, 1: 0, 2: 0}
        """How many times each list (mission, fence, rally) was replaced or cleared."""
        self._upload: _Upload | None = None
        self.changed = False
        self.upload_text: str | None = None
        """ArduPilot: the STATUSTEXT after a mission upload ("Flight plan received")."""
        self.home_item: MissionItem | None = None
        """ArduPilot: home, which a download of the empty mission lists as item 0 (ArduCopter's
        AP_Mission keeps home at index 0 of its storage) until the mission is cleared or replaced."""

    def _listed(self, mtype: int) -> list[MissionItem]:
        """What a download of list ``mtype`` sends."""
        items = self.lists.get(mtype, [])
        if mtype == 0 and not items and self.home_item is not None:
            return [self.home_item]
        return items

    @property
    def items(self) -> list[MissionItem]:
        """The stored mission (type MAV_MISSION_TYPE_MISSION)."""
        return self.lists[0]

    def deadline(self) -> float:
        """Sim time at which :meth:`poll` has something to do (``inf`` if never)."""
        return self._upload.deadline if self._upload else math.inf

    def upload_in_progress(self) -> bool:
        return self._upload is not None

    # -- input ----------------------------------------------------------------------------
    def handle(self, msg: Any, src: tuple[int, int], now_s: float) -> list[Any]:
        """Process one mission message from ``src`` = (system, component); returns messages to send."""
        t = msg.get_type()
        mtype = getattr(msg, "mission_type", 0) or 0
        mav = self.mav
        if t == "MISSION_COUNT":
            if mtype not in self.lists:
                return [mav.mission_ack_encode(src[0], src[1], mavlink2.MAV_MISSION_UNSUPPORTED, mtype)]
            if msg.count > MAX_ITEMS:
                return [mav.mission_ack_encode(src[0], src[1], mavlink2.MAV_MISSION_NO_SPACE, mtype)]
            if msg.count == 0:
                self._store(mtype, [])
                self._upload = None
                return [mav.mission_ack_encode(src[0], src[1], mavlink2.MAV_MISSION_ACCEPTED, mtype), *self._received(mtype)]
            self._upload = _Upload(src, mtype, msg.count, deadline=now_s + self.timeout_s)
            return [mav.mission_request_int_encode(src[0], src[1], 0, mtype)]
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            up = self._upload
            if up is None or up.mission_type != mtype:
                return [mav.mission_ack_encode(src[0], src[1], mavlink2.MAV_MISSION_DENIED, mtype)] if up is None and msg.seq > 0 else []
            expected = len(up.items)
            if msg.seq == expected:
                up.items.append(MissionItem.from_message(msg))
                up.retries = 0
                up.deadline = now_s + self.timeout_s
                if len(up.items) == up.count:
                    for i, item in enumerate(up.items):
                        item.seq = i
                    self._upload = None
                    check = {mavlink2.MAV_MISSION_TYPE_FENCE: validate_fence_items,
                             mavlink2.MAV_MISSION_TYPE_RALLY: validate_rally_items}.get(mtype)
                    error = check(up.items) if check is not None else None
                    if error is not None:  # a list the vehicle could not enforce: refused, the old one kept
                        return [mav.statustext_encode(mavlink2.MAV_SEVERITY_WARNING, str(error)[:50].encode()),
                                mav.mission_ack_encode(src[0], src[1], error.result, mtype)]
                    self._store(mtype, up.items)
                    return [mav.mission_ack_encode(src[0], src[1], mavlink2.MAV_MISSION_ACCEPTED, mtype), *self._received(mtype)]
            return [mav.mission_request_int_encode(src[0], src[1], len(up.items), mtype)]
        if t == "MISSION_REQUEST_LIST":
            return [mav.mission_count_encode(src[0], src[1], len(self._listed(mtype)), mtype)]
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            items = self._listed(mtype)
            if not 0 <= msg.seq < len(items):
                return [mav.mission_ack_encode(src[0], src[1], mavlink2.MAV_MISSION_INVALID_SEQUENCE, mtype)]
            it = items[msg.seq]
            if t == "MISSION_REQUEST_INT":
                return [mav.mission_item_int_encode(src[0], src[1], it.seq, it.frame, it.command, it.current, it.autocontinue,
                                                    it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mtype)]
            scale = 1e-7 if it.frame in _FLOAT_XY_FRAMES else 1e-4
            return [mav.mission_item_encode(src[0], src[1], it.seq, it.frame, it.command, it.current, it.autocontinue,
                                            it.param1, it.param2, it.param3, it.param4, it.x * scale, it.y * scale, it.z, mtype)]
        if t == "MISSION_CLEAR_ALL":
            types = list(self.lists) if mtype == mavlink2.MAV_MISSION_TYPE_ALL else [mtype]
            if not all(k in self.lists for k in types):
                return [mav.mission_ack_encode(src[0], src[1], mavlink2.MAV_MISSION_UNSUPPORTED, mtype)]
            for k in types:
                self._store(k, [])
            self._upload = None
            return [mav.mission_ack_encode(src[0], src[1], mavlink2.MAV_MISSION_ACCEPTED, mtype)]
        if t in ("MISSION_WRITE_PARTIAL_LIST", "MISSION_REQUEST_PARTIAL_LIST"):  # partial transfers: not supported
            return [mav.mission_ack_encode(src[0], src[1], mavlink2.MAV_MISSION_UNSUPPORTED, mtype)]
        return []  # MISSION_ACK closing a download: nothing to do

    def poll(self, now_s: float) -> list[Any]:
        """Re-request the awaited item after a timeout; abandon the upload after ``max_retries``."""
        up = self._upload
        if up is None or now_s < up.deadline:
            return []
        if up.retries >= self.max_retries:
            self._upload = None
            return [self.mav.mission_ack_encode(up.peer[0], up.peer[1], mavlink2.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)]
        up.retries += 1
        up.deadline = now_s + self.timeout_s
        return [self.mav.mission_request_int_encode(up.peer[0], up.peer[1], len(up.items), up.mission_type)]

    def _received(self, mtype: int) -> list[Any]:
        """The STATUSTEXT that follows an accepted mission upload (ArduPilot's), if any."""
        if mtype != 0 or self.upload_text is None:
            return []
        return [self.mav.statustext_encode(mavlink2.MAV_SEVERITY_INFO, self.upload_text.encode())]

    def _store(self, mtype: int, items: list[MissionItem]) -> None:
        self.lists[mtype] = items
        self.versions[mtype] += 1
        if mtype == 0:
            self.changed = True
            self.home_item = None  # (cleared or replaced: an uploaded ArduPilot mission has its own item 0)
