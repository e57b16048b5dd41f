"""MAVLink 2 encoding and decoding, kept apart from any transport.

This is the MAVLink codec the companion and the simulator share (and the only
pymavlink import they share). It uses the ``ardupilotmega`` MAVLink 2 dialect
module directly rather than :mod:`pymavlink.mavutil`, so no process-wide
dialect switch and no wall-clock reads happen here.

Bytes in, messages out; messages in, bytes out::

    codec = Codec(system_id=1, component_id=191)
    data = codec.encode(codec.mav.heartbeat_encode(...))
    for msg in other.decode(data):
        ...
"""

from __future__ import annotations

import os

# pymavlink reads these when mavutil is first imported (by MAVProxy or by
# tools); set them so that any such import in this process agrees with us.
os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")

import struct  # noqa: E402
from typing import TYPE_CHECKING  # noqa: E402

from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

if TYPE_CHECKING:
    from companion.link.signing import Signing

__all__ = ["mavlink", "Codec", "MAVLinkMessage", "decode_param_id", "frame_length"]

_HEADER_V1 = 6  # magic, len, seq, sysid, compid, msgid
_HEADER_V2 = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid[3]
_MAX_PENDING = 4096  # a partial frame never needs more than 280 bytes

MAVLinkMessage = mavlink.MAVLink_message


def decode_param_id(raw) -> str:
    """A ``PARAM_*`` message's ``param_id`` (bytes or str, NUL padded) as a str."""
    if isinstance(raw, bytes | bytearray):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0]


def frame_length(buf: bytes | bytearray, pos: int) -> int:
    """Length in bytes of the frame starting at ``buf[pos]``, from its header.

    Header, payload, CRC and (MAVLink 2, signed) the signature block. 0 when
    ``buf[pos]`` is not a frame marker or too little of the header is there to
    tell (a v2 frame needs its incompatibility flags, a v1 frame its length).
    """
    magic = buf[pos]
    if magic == 0xFD:
        if len(buf) - pos < 3:
            return 0
        n = buf[pos + 1] + _HEADER_V2 + 2
        if buf[pos + 2] & mavlink.MAVLINK_IFLAG_SIGNED:
            n += mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
        return n
    if magic == 0xFE:
        if len(buf) - pos < 2:
            return 0
        return buf[pos + 1] + _HEADER_V1 + 2
    return 0


def _add_extension_fields(base: type, names: list[str], fmt: str) -> type:
    """A message class with MAVLink 2 extension fields appended to ``base``.

    pymavlink 2.4.50 predates some extension fields of the current MAVLink
    ``common.xml``. Extension fields travel after the base payload in
    declaration order and take no part in CRC_EXTRA, so appending them keeps
    the wire format compatible both ways: an older peer drops the extra bytes,
    and a frame without them decodes with zeros.
    """
    n = len(names)
    types = {"I": "uint32_t", "H": "uint16_t", "B": "uint8_t"}

    class Extended(base):  # type: ignore[misc, valid-type]
        fieldnames = base.fieldnames + names
        ordered_fieldnames = base.ordered_fieldnames + names
        fieldtypes = base.fieldtypes + [types[c] for c in fmt]
        native_format = bytearray(base.native_format) + bytearray(fmt, "ascii")
        orders = base.orders + list(range(len(base.orders), len(base.orders) + n))
        lengths = base.lengths + [1] * n
        array_lengths = base.array_lengths + [0] * n
        unpacker = struct.Struct(base.unpacker.format + fmt)

        def __init__(self, *args, **kwargs):
            extra = {k: kwargs.pop(k, 0) for k in names}
            nbase = len(base.fieldnames)
            for k, v in zip(names, args[nbase:], strict=False):
                extra[k] = v
            base.__init__(self, *args[:nbase], **kwargs)
            self._fieldnames = type(self).fieldnames
            for k, v in extra.items():
                setattr(self, k, v)

        def pack(self, mav, force_mavlink1: bool = False) -> bytes:
            values = [getattr(self, f) for f in self.ordered_fieldnames]
            return self._pack(
                mav, self.crc_extra, self.unpacker.pack(*values), force_mavlink1=force_mavlink1
            )

    Extended.__name__ = Extended.__qualname__ = base.__name__
    Extended.__doc__ = base.__doc__
    return Extended


def _install_extensions() -> None:
    # MISSION_CURRENT: mission_id / fence_id / rally_points_id identify the stored
    # plans (they change on every upload); MISSION_COUNT and MISSION_ACK carry the
    # same id as opaque_id.
    for attr, msg_id, names, fmt in (
        (
            "MAVLink_mission_current_message",
            mavlink.MAVLINK_MSG_ID_MISSION_CURRENT,
            ["mission_id", "fence_id", "rally_points_id"],
            "III",
        ),
        ("MAVLink_mission_count_message", mavlink.MAVLINK_MSG_ID_MISSION_COUNT, ["opaque_id"], "I"),
        ("MAVLink_mission_ack_message", mavlink.MAVLINK_MSG_ID_MISSION_ACK, ["opaque_id"], "I"),
    ):
        base = getattr(mavlink, attr)
        if names[0] in base.fieldnames:
            continue  # a newer pymavlink already has them
        ext = _add_extension_fields(base, names, fmt)
        setattr(mavlink, attr, ext)
        mavlink.mavlink_map[msg_id] = ext


_install_extensions()


class Codec:
    """One MAVLink endpoint's identity, sequence counter and parser.

    Parameters
    ----------
    system_id, component_id
        The ids this endpoint sends with (1/1 for the autopilot, the
        autopilot's system id and 191 for the companion).
    keep_unknown
        Return messages of ids this dialect does not know (``UNKNOWN_<id>``,
        raw bytes in ``get_msgbuf()``) instead of dropping them; a router
        forwards them.
    signing
        MAVLink 2 signing (:class:`companion.link.signing.Signing`, may be
        shared by several codecs): every frame sent is signed, and a frame
        received is returned only if :meth:`Signing.accept` accepts it
        (``msg.get_signed()`` is then True for a frame whose signature was
        good). None: nothing signed, nothing checked (signed frames from a
        peer are read all the same).
    link_id
        The link id written into this endpoint's signatures (0-255).

    Attributes
    ----------
    mav : mavlink.MAVLink
        The pymavlink object, for its ``*_encode`` factories.
    bad_frames : int
        Everything dropped as not a good frame: the sum of ``bad_crc``,
        ``truncated`` and ``garbage``.
    bad_crc : int
        Frames whose checksum (or, for a signed or known id, body) did not check.
    truncated : int
        Frames cut short: the end of a datagram came before the frame's end,
        or a stream held an incomplete frame too long.
    garbage : int
        Runs of bytes that are no frame (before a frame marker, or a marker
        followed by unknown incompatibility flags).
    unknown_frames : int
        Frames of message ids this dialect does not know.
    rejected_frames : int
        Well-formed frames refused by signing (unsigned, forged or replayed).
    """

    def __init__(
        self,
        system_id: int,
        component_id: int,
        keep_unknown: bool = False,
        *,
        signing: Signing | None = None,
        link_id: int = 0,
    ):
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.mav.robust_parsing = True
        # Frames are parsed by a second, key-less MAVLink object: the signature
        # and timestamp checks are Signing's, not pymavlink's.
        self._parser = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._parser.robust_parsing = True
        self.keep_unknown = keep_unknown
        self.bad_crc = 0
        self.truncated = 0
        self.garbage = 0
        self.unknown_frames = 0
        self.rejected_frames = 0
        self._buf = bytearray()
        self.signing: Signing | None = None
        if signing is not None:
            self.enable_signing(signing, link_id=link_id)

    def enable_signing(self, signing: Signing, *, link_id: int = 0) -> None:
        """Sign everything sent from now on and check everything received."""
        if not 0 <= int(link_id) <= 255:
            raise ValueError(f"link_id must be 0-255, got {link_id}")
        self.signing = signing
        s = self.mav.signing
        s.secret_key = signing.key.secret
        s.link_id = int(link_id)
        s.sign_outgoing = True
        s.timestamp = signing.timestamp

    @property
    def bad_frames(self) -> int:
        return self.bad_crc + self.truncated + self.garbage

    @property
    def system_id(self) -> int:
        return self.mav.srcSystem

    @property
    def component_id(self) -> int:
        return self.mav.srcComponent

    def encode(self, msg: MAVLinkMessage) -> bytes:
        """Pack ``msg`` with this endpoint's ids and next sequence number (signed if set up)."""
        sig = self.signing
        if sig is not None:
            self.mav.signing.timestamp = sig.timestamp
            buf = msg.pack(self.mav)
            sig.timestamp = self.mav.signing.timestamp  # pymavlink adds one per frame
        else:
            buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.mav.total_packets_sent += 1
        self.mav.total_bytes_sent += len(buf)
        return buf

    def decode(self, data: bytes, end_of_datagram: bool = False) -> list[MAVLinkMessage]:
        """Parse bytes into messages; bad or unknown frames are counted and dropped.

        A frame split across calls is completed by the next call (stream
        semantics). A frame that fails its CRC costs only its first byte: the
        parser re-scans from the next byte, so a corrupt or truncated frame
        never swallows the good frames behind it.

        Parameters
        ----------
        data
            Received bytes.
        end_of_datagram
            True when ``data`` ends a datagram (UDP): bytes left over that cannot
            complete a frame are then a truncated frame; any frame hidden inside
            them is still found, and the rest is dropped.
        """
        buf = self._buf
        buf.extend(data)
        out: list[MAVLinkMessage] = []
        pos = 0
        n = len(buf)
        while pos < n:
            v2 = buf.find(0xFD, pos)
            v1 = buf.find(0xFE, pos)
            cands = [c for c in (v1, v2) if c >= 0]
            if not cands:
                if n > pos:
                    self.garbage += 1
                pos = n
                break
            start = min(cands)
            if start > pos:
                self.garbage += 1  # bytes before a frame marker
            pos = start
            hdr = _HEADER_V2 if buf[pos] == 0xFD else _HEADER_V1
            if n - pos < hdr:
                break
            length = frame_length(buf, pos)
            if buf[pos] == 0xFD and buf[pos + 2] & ~mavlink.MAVLINK_IFLAG_SIGNED & 0xFF:
                self.garbage += 1  # unknown incompatibility flags: not a frame
                pos += 1
                continue
            if n - pos < length:
                break
            frame = buf[pos : pos + length]
            try:
                msg = self._parser.decode(bytearray(frame))
            except Exception:  # noqa: BLE001 - any malformed frame: resync on next byte
                self.bad_crc += 1
                pos += 1
                continue
            if msg.get_type().startswith("UNKNOWN"):
                # No CRC can be checked for an id we do not know: accept the frame
                # only where it plausibly ends (at the end of the data or at the
                # next frame marker); otherwise it is junk that happened to start
                # with a marker, and the scan goes on from the next byte.
                end = pos + length
                if end < n and buf[end] not in (0xFD, 0xFE):
                    self.bad_crc += 1  # (no CRC to check: junk after a marker)
                    pos += 1
                    continue
                pos = end
                self.unknown_frames += 1
                if self.keep_unknown and self._accept(frame, msg):
                    out.append(msg)
                continue
            pos += length
            if self._accept(frame, msg):
                out.append(msg)
        del buf[:pos]
        if end_of_datagram and buf:
            # A truncated frame: look for frames inside it, then drop what is left.
            rest = bytes(buf[1:])
            buf.clear()
            self.truncated += 1
            out.extend(self.decode(rest, end_of_datagram=True))
        elif len(buf) > _MAX_PENDING:
            self.truncated += 1
            buf.clear()
        return out

    def _accept(self, frame: bytes | bytearray, msg: MAVLinkMessage) -> bool:
        sig = self.signing
        if sig is None:
            return True
        verdict = sig.accept(frame, msg.get_msgId())
        if verdict is None:
            self.rejected_frames += 1
            return False
        msg._signed = verdict == "signed"  # a good signature, not merely allowed unsigned
        return True
