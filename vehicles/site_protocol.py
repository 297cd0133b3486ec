"""The site-state protocol: the construction state carried in standard MAVLink TUNNEL messages.

Sans-IO encoder/decoder shared by the mock (which broadcasts) and the client adapters (which
decode). It lives with the adapters, the product; the mock, a test harness, imports it. Nothing here imports pymavlink: payloads are plain ``bytes``.

TUNNEL (#385) carries ``payload_type`` (u16), ``payload_length`` (u8) and up to 128 payload bytes.
Two private payload types (>= 32768, the range MAVLink leaves to private use) are defined:

``SITE_STATE_PAYLOAD_TYPE`` = 32801, vehicle -> anyone (``target_system`` = 0)
    Little-endian header ``u16 slot_count, u16 first_slot_index`` followed by a bitmap of up to
    :data:`SLOTS_PER_CHUNK` (992) slots: bit ``j % 8`` (LSB first) of byte ``j // 8`` is slot
    ``first_slot_index + j``, 1 = a brick is in that slot. A site with more than 992 slots
    is sent as several chunks (first index 0, 992, 1984, ...). ``payload_length`` is
    ``4 + ceil(bits_in_chunk / 8)``. An empty site sends one chunk with a 4-byte header only.
    Sent by every vehicle at 2 Hz (sim time, wall-capped), right after it places a brick, and
    on request.

``SITE_REQUEST_PAYLOAD_TYPE`` = 32800, client -> vehicle (``target_system`` = its id)
    Empty payload (``payload_length`` 0). The vehicle answers with all state chunks at once.

A site process (:mod:`skymason.worksite.process`, ``skymason site``) serves this protocol from
its own system id, :data:`SITE_SYSTEM_ID` (251), and a grasp sensor per UAV:

``NAMED_VALUE_INT`` named ``GRASP<k>`` (``GRASP1`` ... ``GRASP250``), site -> anyone
    UAV ``k``'s gripper as the site saw it: ``value`` bit 0 = a brick is held, bit 1 = the
    gripper is closed (its servo at the grab PWM). Sent right after the site saw the gripper
    move (and decided what it did), and periodically (every half second or so) for every UAV
    whose gripper the site has seen. :func:`encode_site_grasp` / :func:`decode_site_grasp`.

Slot index ``i`` is the ``i``-th slot given to the mock's :class:`~skymason.mock_autopilot.site.Site`; for a
site built with :func:`~skymason.mock_autopilot.site.site_from_structure` that is ``structure.bricks[i]``.
Decoders take the list of brick ids in that order and check ``slot_count`` against it, so a
client loaded with another structure gets a :class:`SiteProtocolError`
instead of wrong ids.

>>> chunks = encode_site_state([0, 2], slot_count=3)
>>> [c.hex() for c in chunks]
['0300000005']
>>> sorted(decode_site_state(chunks, [10, 11, 12]))
[10, 12]
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from skymason.planner.errors import SkymasonError


class SiteProtocolError(SkymasonError, ValueError):
    """A TUNNEL site-state payload is malformed or does not match the expected slot list."""

__all__ = [
    "SITE_STATE_PAYLOAD_TYPE",
    "SITE_REQUEST_PAYLOAD_TYPE",
    "TUNNEL_PAYLOAD_MAX",
    "SLOTS_PER_CHUNK",
    "SiteStateChunk",
    "encode_site_state",
    "encode_site_state_from_flags",
    "encode_site_request",
    "decode_site_state_payload",
    "decode_site_state",
    "SiteStateAssembler",
    "pad_payload",
    "tunnel_payload_bytes",
    "SITE_SYSTEM_ID",
    "site_grasp_name",
    "encode_site_grasp",
    "decode_site_grasp",
]

SITE_STATE_PAYLOAD_TYPE = 32801
"""TUNNEL payload_type of a site-state chunk (vehicle -> clients)."""
SITE_REQUEST_PAYLOAD_TYPE = 32800
"""TUNNEL payload_type of a site-state request (client -> vehicle)."""
TUNNEL_PAYLOAD_MAX = 128
"""Size of the TUNNEL payload array, bytes."""
_HEADER = struct.Struct("<HH")
SLOTS_PER_CHUNK = (TUNNEL_PAYLOAD_MAX - _HEADER.size) * 8
"""Slots one TUNNEL message can describe (992)."""


SITE_SYSTEM_ID = 251
"""The MAVLink system id a site process serves the site observation and the grasp sensors from."""
_GRASP_PREFIX = "GRASP"


def site_grasp_name(uav_id: int) -> str:
    """The NAMED_VALUE_INT name of UAV ``uav_id``'s grasp sensor at a site process.

    >>> site_grasp_name(3)
    'GRASP3'
    """
    if not 1 <= uav_id <= 999:
        raise SiteProtocolError(f"a site grasp sensor is for UAV 1..999, got {uav_id}")
    return f"{_GRASP_PREFIX}{uav_id}"


def encode_site_grasp(held: bool, closed: bool) -> int:
    """The ``value`` of a site grasp report: bit 0 held, bit 1 the gripper closed.

    >>> encode_site_grasp(True, True), encode_site_grasp(False, False)
    (3, 0)
    """
    return int(bool(held)) | int(bool(closed)) << 1


def decode_site_grasp(name: str, value: int) -> tuple[int, bool, bool] | None:
    """``(uav_id, held, closed)`` of a site grasp report, None if ``name`` is not one; a value
    outside 0..3 raises :class:`SiteProtocolError`.

    >>> decode_site_grasp("GRASP12", 1)
    (12, True, False)
    >>> decode_site_grasp("BATT", 1) is None
    True
    """
    if not name.startswith(_GRASP_PREFIX) or not name[len(_GRASP_PREFIX):].isdigit() or len(name) > 8:
        return None
    uav = int(name[len(_GRASP_PREFIX):])
    if not 1 <= uav <= 999:
        return None
    if not 0 <= value <= 3:
        raise SiteProtocolError(f"site grasp report {name} = {value}: the value is 0..3 (bit 0 held, bit 1 closed)")
    return uav, bool(value & 1), bool(value & 2)


@dataclass(frozen=True, slots=True)
class SiteStateChunk:
    """One decoded site-state payload: total slot count, index of its first slot, the filled indices in it."""

    slot_count: int
    first_slot_index: int
    slot_span: int
    placed_indices: frozenset[int]


def encode_site_state_from_flags(flags: bytes | bytearray | Sequence[int]) -> list[bytes]:
    """Payloads for a site whose slot ``i`` is filled iff ``flags[i]`` is non-zero."""
    count = len(flags)
    if count > 0xFFFF:
        raise SiteProtocolError(f"at most 65535 slots can be encoded, got {count}")
    out: list[bytes] = []
    first = 0
    while True:
        span = min(SLOTS_PER_CHUNK, count - first)
        bitmap = bytearray((span + 7) // 8)
        for j in range(span):
            if flags[first + j]:
                bitmap[j >> 3] |= 1 << (j & 7)
        out.append(_HEADER.pack(count, first) + bytes(bitmap))
        first += span
        if first >= count:
            return out


def encode_site_state(placed_indices: Iterable[int], slot_count: int) -> list[bytes]:
    """Payloads (one per 992 slots) describing a site of ``slot_count`` slots with ``placed_indices`` filled."""
    flags = bytearray(slot_count)
    for i in placed_indices:
        if not 0 <= i < slot_count:
            raise SiteProtocolError(f"slot index {i} is outside 0..{slot_count - 1}")
        flags[i] = 1
    return encode_site_state_from_flags(flags)


def encode_site_request() -> bytes:
    """Payload of a site-state request (empty; send it with ``SITE_REQUEST_PAYLOAD_TYPE``)."""
    return b""


def pad_payload(payload: bytes) -> bytes:
    """``payload`` zero-padded to the 128 bytes pymavlink's ``tunnel_send`` expects."""
    if len(payload) > TUNNEL_PAYLOAD_MAX:
        raise SiteProtocolError(f"TUNNEL payload is at most {TUNNEL_PAYLOAD_MAX} bytes, got {len(payload)}")
    return bytes(payload) + bytes(TUNNEL_PAYLOAD_MAX - len(payload))


def tunnel_payload_bytes(message: Any) -> bytes:
    """The meaningful payload bytes of a decoded pymavlink TUNNEL message (``payload[:payload_length]``)."""
    length = int(message.payload_length)
    return bytes(message.payload[:length])


def decode_site_state_payload(payload: bytes | bytearray) -> SiteStateChunk:
    """Decode one site-state payload (``payload_length`` bytes, padding removed or not)."""
    if len(payload) < _HEADER.size:
        raise SiteProtocolError(f"site-state payload needs a {_HEADER.size}-byte header, got {len(payload)} bytes")
    count, first = _HEADER.unpack_from(payload, 0)
    if first > count or (count and first == count):
        raise SiteProtocolError(f"site-state chunk starts at slot {first} but the site has {count} slots")
    span = min(SLOTS_PER_CHUNK, count - first)
    need = (span + 7) // 8
    bitmap = payload[_HEADER.size : _HEADER.size + need]
    if len(bitmap) < need:
        # trailing zero bytes may have been stripped (MAVLink 2 truncates payloads)
        bitmap = bytes(bitmap) + bytes(need - len(bitmap))
    placed = frozenset(first + j for j in range(span) if bitmap[j >> 3] & (1 << (j & 7)))
    return SiteStateChunk(count, first, span, placed)


def _as_payload(item: Any) -> bytes:
    if isinstance(item, (bytes, bytearray)):
        return bytes(item)
    if hasattr(item, "payload_type"):
        if int(item.payload_type) != SITE_STATE_PAYLOAD_TYPE:
            raise SiteProtocolError(f"TUNNEL payload_type {item.payload_type} is not site state ({SITE_STATE_PAYLOAD_TYPE})")
        return tunnel_payload_bytes(item)
    raise SiteProtocolError(f"expected payload bytes or a TUNNEL message, got {type(item).__name__}")


def decode_site_state(messages: Iterable[Any], slot_brick_ids: Sequence[int]) -> set[int]:
    """Brick ids placed according to site-state ``messages`` (payload bytes or pymavlink TUNNEL messages).

    ``slot_brick_ids[i]`` is the brick id of slot ``i``. Raises :class:`SiteProtocolError` if a
    chunk's slot count differs from ``len(slot_brick_ids)``.
    """
    ids: set[int] = set()
    for item in messages:
        chunk = decode_site_state_payload(_as_payload(item))
        if chunk.slot_count != len(slot_brick_ids):
            raise SiteProtocolError(
                f"site state describes {chunk.slot_count} slots but the structure has {len(slot_brick_ids)} bricks"
            )
        ids.update(slot_brick_ids[i] for i in chunk.placed_indices)
    return ids


class SiteStateAssembler:
    """Keeps the latest chunk of each slot range; tells when the whole site has been seen.

    Feed it every site-state TUNNEL message (or payload) from any vehicle; ``placed_ids`` is the
    union of the latest chunks. Sans-IO, for client adapters.
    """

    def __init__(self, slot_brick_ids: Sequence[int]):
        self.slot_brick_ids = tuple(slot_brick_ids)
        self._chunks: dict[int, SiteStateChunk] = {}

    def feed(self, item: Any) -> SiteStateChunk:
        """Add one message/payload; returns the decoded chunk."""
        chunk = decode_site_state_payload(_as_payload(item))
        if chunk.slot_count != len(self.slot_brick_ids):
            raise SiteProtocolError(
                f"site state describes {chunk.slot_count} slots but the structure has {len(self.slot_brick_ids)} bricks"
            )
        self._chunks[chunk.first_slot_index] = chunk
        return chunk

    @property
    def complete(self) -> bool:
        """True once chunks covering every slot were received."""
        covered = sum(c.slot_span for c in self._chunks.values())
        return covered >= len(self.slot_brick_ids) and bool(self._chunks)

    @property
    def placed_ids(self) -> frozenset[int]:
        ids = self.slot_brick_ids
        return frozenset(ids[i] for c in self._chunks.values() for i in c.placed_indices)
