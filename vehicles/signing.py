"""MAVLink 2 message signing, one implementation for the adapters and the mock autopilot.

Keys. :func:`parse_signing_key` turns what a user types into the 32-byte secret key:
exactly 64 hexadecimal digits are the key itself; anything else is a *passphrase*, and the
key is its SHA-256 digest (UTF-8), as MAVProxy's ``signing setup PASSPHRASE`` makes it, so
a vehicle set up with MAVProxy and skymason share a key from the same words. Surrounding
whitespace is ignored. 32 raw bytes are taken as they are (the Python API).

Outgoing packets (:class:`MavlinkSigner`): pymavlink's encoder appends the signature
(link id, 48-bit timestamp, the first 6 bytes of SHA-256(key + packet)); the timestamp, in
10 µs units since 2015-01-01 UTC, is moved up to the wall clock before each packet, and only
ever grows (MAVLink: at least +1 per packet).

Incoming packets (:class:`SignatureVerifier`), as the MAVLink signing guide prescribes:
an unsigned packet (MAVLink 1 included) is refused (``unsigned``) unless unsigned packets
are explicitly allowed; a packet whose signature does not match is ``bad_signature``; a
packet whose timestamp is not newer than the last accepted one of its stream (link id,
system id, component id) is ``replayed``; the first packet of a stream older than one
minute before the local timestamp is ``stale``. Unlike pymavlink's own check, the stream
timestamps are updated only *after* the signature matched, so a forged packet cannot push a
stream's timestamp into the future and lock its real sender out. Each verdict is counted in
:attr:`SignatureVerifier.stats`.

A key never appears in a ``repr``, a log line or an exception message of this module.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from collections.abc import Callable
from typing import Any

__all__ = ["parse_signing_key", "SigningKeyError", "MavlinkSigner", "SignatureVerifier", "signing_timestamp",
           "SIGNING_EPOCH", "VERDICTS", "REPLAY_WINDOW_S"]

SIGNING_EPOCH = 1420070400
"""2015-01-01 00:00:00 UTC, the origin of MAVLink 2 signing timestamps (10 µs units)."""
REPLAY_WINDOW_S = 60.0
"""A new stream's first timestamp may be at most this much older than the local timestamp."""
VERDICTS = ("ok", "unsigned", "bad_signature", "replayed", "stale")
"""What :meth:`SignatureVerifier.check` says of a packet."""
_IFLAG_SIGNED = 0x01
_SIGNATURE_LEN = 13
_MAX_STREAMS = 4096


class SigningKeyError(ValueError):
    """A signing key that cannot be used (the message never contains the key)."""


def parse_signing_key(key: str | bytes | bytearray) -> bytes:
    """The 32-byte MAVLink 2 secret key of ``key``: 64 hex digits, else a passphrase
    (SHA-256 of its UTF-8 bytes, as MAVProxy's ``signing setup``); 32 raw bytes as they are.

    >>> parse_signing_key("00" * 32) == bytes(32)
    True
    >>> parse_signing_key("correct horse") == hashlib.sha256(b"correct horse").digest()
    True
    >>> parse_signing_key("  correct horse\\n") == parse_signing_key("correct horse")
    True
    """
    if isinstance(key, (bytes, bytearray)):
        if len(key) != 32:
            raise SigningKeyError(f"a MAVLink 2 signing key is 32 bytes, got {len(key)}")
        return bytes(key)
    if not isinstance(key, str):
        raise SigningKeyError("a MAVLink 2 signing key is 64 hex digits or a passphrase")
    text = key.strip()
    if not text:
        raise SigningKeyError("the MAVLink 2 signing key is empty: give 64 hex digits or a passphrase")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass  # 64 characters that are not all hex digits: a passphrase
    return hashlib.sha256(text.encode("utf-8")).digest()


def signing_timestamp(wall_s: float) -> int:
    """The MAVLink 2 signing timestamp (10 µs units since 2015-01-01 UTC) of Unix time ``wall_s``."""
    return max(0, int((wall_s - SIGNING_EPOCH) * 1e5))


class MavlinkSigner:
    """Signs what a pymavlink ``MAVLink`` encoder packs: call :meth:`stamp` before each ``pack``.

    ``wall_clock`` gives Unix seconds (default :func:`time.time`); ``link_id`` (0..255) is the
    signature's link id.
    """

    __slots__ = ("_mav", "_clock")

    def __init__(self, mav: Any, key: bytes, *, link_id: int = 0, wall_clock: Callable[[], float] = time.time):
        if not 0 <= int(link_id) <= 255:
            raise SigningKeyError(f"a signing link id is 0..255, got {link_id}")
        self._mav = mav
        self._clock = wall_clock
        s = mav.signing
        s.secret_key = parse_signing_key(key)
        s.link_id = int(link_id)
        s.timestamp = signing_timestamp(wall_clock())
        s.sign_outgoing = True
        s.allow_unsigned_callback = None

    def stamp(self, at_least: int = 0) -> None:
        """Bring the encoder's timestamp up to the wall clock (and to ``at_least``); never back."""
        s = self._mav.signing
        now = signing_timestamp(self._clock())
        if now > s.timestamp or at_least > s.timestamp:
            s.timestamp = max(now, at_least)

    @property
    def timestamp(self) -> int:
        t: int = self._mav.signing.timestamp
        return t

    def __repr__(self) -> str:
        return f"MavlinkSigner(link_id={self._mav.signing.link_id}, key=<hidden>)"


class SignatureVerifier:
    """Checks the signature of decoded pymavlink messages (see the module docstring).

    Parse with a pymavlink ``MAVLink`` object that has *no* secret key (it then decodes signed
    and unsigned packets alike and keeps each packet's bytes in ``msg._msgbuf``), and give
    every message to :meth:`check`. ``accept_unsigned`` lets unsigned packets through (still
    counted); badly signed, replayed and stale ones never pass.
    """

    __slots__ = ("_key", "_clock", "accept_unsigned", "window", "stats", "_streams", "_timestamp")

    def __init__(self, key: bytes, *, wall_clock: Callable[[], float] = time.time, accept_unsigned: bool = False,
                 window_s: float = REPLAY_WINDOW_S):
        self._key = parse_signing_key(key)
        self._clock = wall_clock
        self.accept_unsigned = accept_unsigned
        self.window = int(window_s * 1e5)
        self.stats: dict[str, int] = dict.fromkeys(VERDICTS, 0)
        self._streams: dict[tuple[int, int, int], int] = {}
        self._timestamp = 0

    @property
    def timestamp(self) -> int:
        """The local timestamp: the wall clock's, or the newest accepted one if that is later."""
        return max(self._timestamp, signing_timestamp(self._clock()))

    def check(self, msg: Any) -> str:
        """The verdict on ``msg`` (one of :data:`VERDICTS`), counted in :attr:`stats`."""
        verdict = self._verdict(msg)
        self.stats[verdict] += 1
        if verdict == "unsigned" and self.accept_unsigned:
            return "ok"
        return verdict

    def _verdict(self, msg: Any) -> str:
        buf = getattr(msg, "_msgbuf", None)
        header = getattr(msg, "_header", None)
        if buf is None or header is None or buf[0] != 0xFD or not (header.incompat_flags & _IFLAG_SIGNED) \
                or len(buf) < 12 + _SIGNATURE_LEN:
            return "unsigned"
        expected = hashlib.sha256(self._key + bytes(buf[:-6])).digest()[:6]
        if not hmac.compare_digest(expected, bytes(buf[-6:])):
            return "bad_signature"
        link_id = buf[-13]
        ts = int.from_bytes(buf[-12:-6], "little")
        stream = (link_id, header.srcSystem, header.srcComponent)
        last = self._streams.get(stream)
        if last is not None:
            if ts <= last:
                return "replayed"
        elif ts + self.window < self.timestamp:
            return "stale"
        if last is None and len(self._streams) >= _MAX_STREAMS:
            self._streams.pop(next(iter(self._streams)))
        self._streams[stream] = ts
        if ts > self._timestamp:
            self._timestamp = ts
        return "ok"

    def __repr__(self) -> str:
        return f"SignatureVerifier(accept_unsigned={self.accept_unsigned}, key=<hidden>, stats={self.stats})"
