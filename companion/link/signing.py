"""MAVLink 2 message signing: the secret key, where it comes from, and the checks.

A signed MAVLink 2 frame carries 13 more bytes: the sender's link id (1 byte),
a timestamp (6 bytes, units of 10 us since 2015-01-01 00:00 UTC) and the first
6 bytes of ``sha256(secret_key + frame_without_those_6_bytes)``. A receiver
that holds the same 32-byte key accepts a signed frame when the signature
matches and the timestamp is newer than the last one accepted from the same
stream ``(link_id, system id, component id)``; a stream it has not heard yet
is accepted unless its timestamp is more than one minute older than the
receiver's own. That rejects forged frames and replayed ones.

:class:`Signing` does these checks itself rather than through pymavlink's
``MAVLink.check_signature``, which records a frame's timestamp *before* it
verifies the signature: one forged frame with a far-future timestamp would
then make every genuine frame of that stream look like a replay. Here a
stream's timestamp moves only on a frame whose signature is good (as in the
MAVLink C library).

The key is a :class:`SigningKey`, whose ``repr`` shows a fingerprint only, so
the secret never reaches a log line, a report or a traceback by accident.
It is read from an environment variable or a file (:func:`load_key`), given
either as 64 hexadecimal digits (the raw key) or as a passphrase, hashed with
SHA-256 into the key exactly as MAVProxy's ``signing setup PASSPHRASE`` does.
"""

from __future__ import annotations

import collections
import hashlib
import hmac
import os
import re
import struct
from collections.abc import Callable, Mapping
from pathlib import Path

from companion.link.codec import mavlink
from companion.settings import SettingsError

__all__ = [
    "SigningKey",
    "Signing",
    "load_key",
    "timestamp_from_unix",
    "READ_ONLY_MESSAGES",
    "EPOCH_2015_UNIX_S",
    "TICKS_PER_S",
]

#: 2015-01-01 00:00:00 UTC as a Unix time, s (the signing timestamps' origin).
EPOCH_2015_UNIX_S = 1420070400
#: Signing timestamp units per second (one unit is 10 us).
TICKS_PER_S = 100_000
#: A stream not heard before is refused when it is this far behind our timestamp (1 min).
_NEW_STREAM_WINDOW = 60 * TICKS_PER_S
_SIG_LEN = 6
_BLOCK_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN  # link id + timestamp + signature = 13
_HEX_KEY = re.compile(r"[0-9a-fA-F]{64}")

#: Messages that only read (or tell) and never change the vehicle: what a
#: signing autopilot may still accept unsigned from a ground station without
#: the key (heartbeats, parameter and mission *downloads*, time sync, radio
#: status). Commands (including stream-rate changes), setpoints, mode changes,
#: mission uploads, clears and parameter writes are never among them.
READ_ONLY_MESSAGES: frozenset[int] = frozenset(
    getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
    for name in (
        "HEARTBEAT",
        "PARAM_REQUEST_LIST",
        "PARAM_REQUEST_READ",
        "MISSION_REQUEST_LIST",
        "MISSION_REQUEST_INT",
        "MISSION_REQUEST",
        "MISSION_ACK",
        "TIMESYNC",
        "RADIO_STATUS",
        "RADIO",
    )
)


def timestamp_from_unix(unix_s: float) -> int:
    """A signing timestamp (10 us units since 2015-01-01 UTC) for a Unix time in s."""
    return int(max(0.0, unix_s - EPOCH_2015_UNIX_S) * TICKS_PER_S)


class SigningKey:
    """A 32-byte MAVLink 2 signing secret that does not print itself.

    Parameters
    ----------
    secret
        The 32 raw key bytes.

    ``repr`` and ``str`` give only :attr:`fingerprint` (8 hex digits of
    SHA-256 of the key), enough to tell two keys apart in a log.
    """

    __slots__ = ("_secret",)

    def __init__(self, secret: bytes):
        secret = bytes(secret)
        if len(secret) != 32:
            raise ValueError(f"a MAVLink signing key has 32 bytes, got {len(secret)}")
        self._secret = secret

    @classmethod
    def from_passphrase(cls, passphrase: str) -> SigningKey:
        """SHA-256 of the UTF-8 passphrase, as MAVProxy's ``signing setup`` / ``signing key``."""
        return cls(hashlib.sha256(passphrase.encode("utf-8")).digest())

    @classmethod
    def from_text(cls, text: str) -> SigningKey:
        """64 hex digits: the raw key; anything else: a passphrase (surrounding blanks dropped)."""
        text = text.strip()
        if not text:
            raise ValueError("empty signing key")
        if _HEX_KEY.fullmatch(text):
            return cls(bytes.fromhex(text))
        return cls.from_passphrase(text)

    @property
    def secret(self) -> bytes:
        """The raw 32 bytes (for the signer only; never log them)."""
        return self._secret

    @property
    def fingerprint(self) -> str:
        return hashlib.sha256(self._secret).hexdigest()[:8]

    def __repr__(self) -> str:
        return f"SigningKey(fingerprint={self.fingerprint})"

    __str__ = __repr__

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SigningKey) and hmac.compare_digest(self._secret, other._secret)

    def __hash__(self) -> int:
        return hash(self.fingerprint)

    def __reduce__(self):  # picklable for process pools, the secret travels unprinted
        return (SigningKey, (self._secret,))


def load_key(
    *,
    env: str = "",
    file: str = "",
    field: str = "link",
    environ: Mapping[str, str] | None = None,
) -> SigningKey | None:
    """The signing key named by an environment variable or a file; None if neither is given.

    Parameters
    ----------
    env
        Name of an environment variable holding the key (hex or passphrase).
    file
        Path of a file holding the key (hex or passphrase; surrounding blanks
        and the final newline are dropped).
    field
        Prefix of the field names in error messages (``link`` gives
        ``link.signing_key_env``; empty: none).
    environ
        The environment (default ``os.environ``).

    Raises
    ------
    SettingsError
        Both given, the variable unset or empty, the file missing or empty.
        The message names the variable or file, never the key.
    """
    pre = f"{field}." if field else ""
    if env and file:
        raise SettingsError(f"{pre}signing_key_env", "give signing_key_env or signing_key_file")
    if env:
        value = (os.environ if environ is None else environ).get(env, "")
        try:
            return SigningKey.from_text(value)
        except ValueError:
            raise SettingsError(
                f"{pre}signing_key_env", f"environment variable {env} is not set or empty"
            ) from None
    if file:
        try:
            value = Path(file).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
            raise SettingsError(f"{pre}signing_key_file", f"{file}: {reason}") from None
        try:
            return SigningKey.from_text(value)
        except ValueError:
            raise SettingsError(f"{pre}signing_key_file", f"{file} is empty") from None
    return None


class Signing:
    """Signing state shared by the links of one MAVLink system.

    Holds the key, our own timestamp (raised with time by :meth:`advance`, by
    one per signed frame, and to the newest accepted incoming timestamp) and
    the last timestamp accepted from every stream heard. An autopilot with
    several links shares one :class:`Signing` among them, so a frame captured
    on one link cannot be replayed on another.

    Parameters
    ----------
    key
        The shared secret.
    timestamp
        Our timestamp to start from, 10 us units since 2015-01-01 UTC
        (:func:`timestamp_from_unix` of the wall clock, as pymavlink does).
    allow_unsigned
        ``allow_unsigned(msg_id)`` -> accept this unsigned (or badly signed)
        frame anyway; default: accept none.

    Attributes
    ----------
    stats : collections.Counter
        ``signed_ok``, ``unsigned_allowed``, ``rejected_unsigned``,
        ``rejected_bad_signature``, ``rejected_replay`` (a timestamp not newer
        than the stream's last), ``rejected_stale`` (a new stream more than a
        minute behind us).
    """

    def __init__(
        self,
        key: SigningKey,
        *,
        timestamp: int = 0,
        allow_unsigned: Callable[[int], bool] | None = None,
    ):
        if not isinstance(key, SigningKey):
            raise TypeError("key must be a SigningKey")
        self.key = key
        self.timestamp = int(timestamp)
        self.allow_unsigned = allow_unsigned
        self.streams: dict[tuple[int, int, int], int] = {}
        self.stats: collections.Counter[str] = collections.Counter()

    def __repr__(self) -> str:
        return f"Signing({self.key!r}, timestamp={self.timestamp}, streams={len(self.streams)})"

    def advance(self, timestamp: int) -> None:
        """Raise our timestamp to at least ``timestamp`` (it never goes back)."""
        if timestamp > self.timestamp:
            self.timestamp = int(timestamp)

    def accept(self, frame: bytes | bytearray, msg_id: int) -> str | None:
        """Check one complete MAVLink frame (CRC already checked).

        Returns ``"signed"`` for a frame whose signature matches and whose
        timestamp passes the stream check; ``"allowed"`` for an unsigned frame
        (MAVLink 1 or 2), or a signed one that failed, that
        ``allow_unsigned(msg_id)`` lets in; None to drop the frame.
        """
        signed = frame[0] == mavlink.PROTOCOL_MARKER_V2 and bool(
            frame[2] & mavlink.MAVLINK_IFLAG_SIGNED
        )
        if signed:
            verdict = self._check(frame)
            if verdict == "ok":
                self.stats["signed_ok"] += 1
                return "signed"
            self.stats["rejected_" + verdict] += 1
        if self.allow_unsigned is not None and self.allow_unsigned(msg_id):
            self.stats["unsigned_allowed"] += 1
            return "allowed"
        if not signed:
            self.stats["rejected_unsigned"] += 1
        return None

    def _check(self, frame: bytes | bytearray) -> str:
        if len(frame) < _BLOCK_LEN + 12:
            return "bad_signature"
        link_id = frame[-_BLOCK_LEN]
        tlow, thigh = struct.unpack("<IH", bytes(frame[-12:-6]))
        ts = tlow | (thigh << 32)
        digest = hashlib.sha256(self.key.secret + bytes(frame[:-_SIG_LEN])).digest()[:_SIG_LEN]
        if not hmac.compare_digest(digest, bytes(frame[-_SIG_LEN:])):
            return "bad_signature"
        stream = (link_id, frame[5], frame[6])  # link id, sysid, compid (MAVLink 2 header)
        last = self.streams.get(stream)
        if last is not None:
            if ts <= last:
                return "replay"
        elif ts + _NEW_STREAM_WINDOW < self.timestamp:
            return "stale"
        self.streams[stream] = ts
        self.advance(ts)
        return "ok"
