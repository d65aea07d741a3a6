"""The wire format between the twin and a remote controller: fixed-size UDP datagrams.

All fields little-endian, no padding (``docs/sil.md`` draws the byte layout and the timing):

    twin → controller:  uint64 seq, float64 t_s, float64 ref_m, float64 gap_meas_m, float64 current_A   40 bytes
    controller → twin:  uint64 seq, float64 current_cmd_A                                                16 bytes
    protocol 3, both ways: the same bytes, then uint32 CRC-32 of them (44 and 20 bytes)

``seq`` is the tick index k (t_s = t_0 + k·T); a reply carries the seq of the observation it
answers.  The twin may send tick k's observation more than once (lock-step retransmission): a
controller answers a repeat with the reply it already sent, without stepping its law again.
The top of the seq range is reserved for control messages, twin → controller datagrams that
are not ticks (a controller ignores one it does not know, never replies to one):

    START_SEQ   = 2⁶⁴ − 2   before tick 0: t_s, ref_m the first tick's time and reference,
                            gap_meas_m the gap the ball starts at (at rest), current_A the coil's
                            current then: what an in-process controller's ``reset`` is given.
                            From protocol 2 on, 64 bytes: the same 40, then float64 period_s,
                            float64 reply_budget_s, uint32 version, uint32 pace (0 lock-step, 1 real time)
    END_SEQ     = 2⁶⁴ − 1   the run is over (sent three times: UDP may drop one)
    REFUSED_SEQ = 2⁶⁴ − 3   to a second client: the twin already serves another controller

The checksum (protocol 3) is CRC-32 as zlib, Ethernet and PNG compute it (CRC-32/ISO-HDLC:
polynomial 0x04C11DB7 reflected, initial value and final XOR 0xFFFFFFFF; ``zlib.crc32``; the
check value of the nine bytes ``123456789`` is 0xCBF43926), of every byte before it, appended
as a little-endian uint32.  A datagram whose checksum does not match is *corrupt*: dropped and
counted, never read.

A controller announces itself with any datagram (protocol 1).  An announcement that opens with
``maglev-sil/2`` (then, optionally, a space and up to 200 bytes of UTF-8 naming the controller)
asks for protocol 2: the long START.  ``maglev-sil/3`` (the same, then its CRC-32) asks for
protocol 3.  The twin answers every announcement of the controller it has accepted with START,
so a client re-announces until it hears from the twin.
"""

from __future__ import annotations

import enum
import math
import struct
import zlib
from typing import NamedTuple

OBSERVATION = struct.Struct("<Qdddd")
COMMAND = struct.Struct("<Qd")
#: START from protocol 2 on: the observation's fields, period_s, reply_budget_s, version, pace
START_V2 = struct.Struct("<QddddddII")
CHECKSUM = struct.Struct("<I")
OBSERVATION_BYTES = OBSERVATION.size  # 40
COMMAND_BYTES = COMMAND.size  # 16
START_V2_BYTES = START_V2.size  # 64
CHECKSUM_BYTES = CHECKSUM.size  # 4

PROTOCOL_VERSION = 3
#: the first protocol whose datagrams end with a checksum, both ways
CHECKSUMMED_FROM = 3
ANNOUNCE_PREFIX = b"maglev-sil/"
#: the longest controller description an announcement carries (more is cut)
DESCRIPTION_BYTES = 200

END_SEQ = 2**64 - 1
START_SEQ = 2**64 - 2
REFUSED_SEQ = 2**64 - 3
#: seq values from here up are control messages, never ticks
FIRST_CONTROL_SEQ = 2**64 - 2**16


class TickMessage(NamedTuple):
    """One tick as the twin sends it (SI units)."""

    seq: int
    t_s: float
    ref_m: float
    gap_meas_m: float
    current_A: float

    @property
    def is_control(self) -> bool:
        """A control message (START, END, or a later one), not a tick."""
        return self.seq >= FIRST_CONTROL_SEQ


class Announcement(NamedTuple):
    """What a controller's announcement says: the protocol it speaks, and what it is (protocol ≥ 2)."""

    version: int
    description: str | None


class DatagramVerdict(enum.Enum):
    """What the twin makes of a datagram from its controller while it waits for tick k's reply."""

    ACCEPTED = "accepted"  # a reply of the right size (and checksum), seq = k, a finite command, in time
    LATE = "late"  # a reply to an earlier tick that never got one in time, or to tick k after its deadline
    DUPLICATE = "duplicate"  # a reply to a tick already answered (a repeat: lock-step retransmission)
    WRONG_SEQ = "wrong_seq"  # a seq the twin has not sent yet (seq > k)
    MALFORMED = "malformed"  # not the size of a reply (garbage, short, long) and not an announcement
    CORRUPT = "corrupt"  # protocol 3: the size of a reply or an announcement, but its checksum does not match
    NON_FINITE = "non_finite"  # seq = k, but the command is NaN or ±inf: a failed controller
    FOREIGN = "foreign"  # from an address other than the controller's
    ANNOUNCEMENT = "announcement"  # the controller announcing itself again: answered with START


def checksum(data: bytes | memoryview) -> int:
    """CRC-32/ISO-HDLC of ``data`` (``zlib.crc32``: 0xCBF43926 for ``b"123456789"``)."""
    return zlib.crc32(data)


def seal(payload: bytes) -> bytes:
    """``payload`` followed by its CRC-32, little-endian (protocol 3)."""
    return payload + CHECKSUM.pack(checksum(payload))


def unseal(datagram: bytes | memoryview) -> bytes | memoryview | None:
    """The payload of a sealed datagram, or None if its checksum does not match (or it has none)."""
    if len(datagram) < CHECKSUM_BYTES:
        return None
    payload = datagram[:-CHECKSUM_BYTES]
    return payload if checksum(payload) == CHECKSUM.unpack_from(datagram, len(payload))[0] else None


def framed(payload: bytes, version: int) -> bytes:
    """A datagram as a client of ``version`` reads it: sealed from protocol 3 on."""
    return seal(payload) if version >= CHECKSUMMED_FROM else payload


def reply_bytes(version: int) -> int:
    """The size of a reply in ``version`` (16 bytes; 20 with the checksum)."""
    return COMMAND_BYTES + (CHECKSUM_BYTES if version >= CHECKSUMMED_FROM else 0)


def encode_observation(
    seq: int, t_s: float, ref_m: float, gap_meas_m: float, current_A: float, version: int = 2
) -> bytes:
    """The twin → controller datagram: 40 bytes (44 sealed, protocol 3)."""
    return framed(OBSERVATION.pack(seq, t_s, ref_m, gap_meas_m, current_A), version)


def decode_observation(datagram: bytes) -> TickMessage:
    """A 40-byte datagram as an :class:`TickMessage`; ValueError for any other size."""
    if len(datagram) != OBSERVATION_BYTES:
        raise ValueError(f"an observation is {OBSERVATION_BYTES} bytes, not {len(datagram)}")
    return TickMessage(*OBSERVATION.unpack(datagram))


def encode_start(start: TickMessage, version: int, period_s: float, reply_budget_s: float, realtime: bool) -> bytes:
    """START as a client of ``version`` reads it: 40 bytes (protocol 1), 64 (protocol 2) or 68 (3)."""
    if version < 2:
        return OBSERVATION.pack(*start)
    speaks = min(version, PROTOCOL_VERSION)
    return framed(START_V2.pack(*start, period_s, reply_budget_s, speaks, int(realtime)), version)


def encode_control(seq: int, version: int = 2) -> bytes:
    """A control message without data (END, REFUSED): its fields NaN; 40 bytes (44 sealed)."""
    return framed(OBSERVATION.pack(seq, math.nan, math.nan, math.nan, math.nan), version)


def encode_command(seq: int, current_cmd_A: float, version: int = 2) -> bytes:
    """The controller → twin datagram: 16 bytes (20 sealed, protocol 3)."""
    return framed(COMMAND.pack(seq, current_cmd_A), version)


def encode_announcement(description: str = "", version: int = PROTOCOL_VERSION) -> bytes:
    """An announcement naming the controller (cut to ``DESCRIPTION_BYTES``), sealed from protocol 3 on."""
    text = description.encode()[:DESCRIPTION_BYTES].decode(errors="ignore")
    payload = ANNOUNCE_PREFIX + str(version).encode() + (b" " + text.encode() if text else b"")
    return framed(payload, version)


def parse_announcement(datagram: bytes | memoryview) -> Announcement | None:
    """The protocol an announcement asks for: 3 for a sealed ``maglev-sil/3``, 2 (with its
    description) for ``maglev-sil/2``, else 1 (any datagram announces a protocol-1 controller);
    None for a ``maglev-sil/3`` (or later) whose checksum does not match: corrupt."""
    data = bytes(datagram[: len(ANNOUNCE_PREFIX) + 12 + DESCRIPTION_BYTES + CHECKSUM_BYTES])
    if not data.startswith(ANNOUNCE_PREFIX):
        return Announcement(1, None)
    payload = unseal(data)
    if payload is not None and _version(payload) >= CHECKSUMMED_FROM:
        data = bytes(payload)
    elif _version(data) >= CHECKSUMMED_FROM:
        return None
    version = _version(data)
    if version < 2:
        return Announcement(1, None)
    _, _, description = data[len(ANNOUNCE_PREFIX) :].partition(b" ")
    text = description[:DESCRIPTION_BYTES].decode(errors="replace")
    return Announcement(min(version, PROTOCOL_VERSION), "".join(c for c in text if c.isprintable()) or None)


def _version(data: bytes | memoryview) -> int:
    """The version number after the announcement's prefix (0 if none)."""
    rest = bytes(data[len(ANNOUNCE_PREFIX) :])
    digits = len(rest) - len(rest.lstrip(b"0123456789"))
    return int(rest[:digits]) if 0 < digits <= 9 else 0


def is_announcement(datagram: bytes | memoryview) -> bool:
    """Whether a datagram is recognisably an announcement (protocol 2's prefix)."""
    return bytes(datagram[: len(ANNOUNCE_PREFIX)]) == ANNOUNCE_PREFIX


def judge_reply(
    datagram: bytes | memoryview, expected_seq: int, answered=None, version: int = 2
) -> tuple[DatagramVerdict, float]:
    """(verdict, command [A]) for a datagram from a controller of protocol ``version`` while tick
    ``expected_seq`` waits; the command is NaN unless the verdict is ACCEPTED or NON_FINITE.
    ``answered[j]``, when given, says whether tick j < ``expected_seq`` got its reply (a repeat
    of it is a DUPLICATE, not LATE).  (The deadline and the sender are the caller's to judge: a
    datagram carries neither.)"""
    if is_announcement(datagram):
        return (
            DatagramVerdict.CORRUPT if parse_announcement(datagram) is None else DatagramVerdict.ANNOUNCEMENT
        ), math.nan
    if len(datagram) != reply_bytes(version):
        return DatagramVerdict.MALFORMED, math.nan
    if version >= CHECKSUMMED_FROM:
        payload = unseal(datagram)
        if payload is None:
            return DatagramVerdict.CORRUPT, math.nan
        datagram = payload
    seq, command = COMMAND.unpack(datagram)
    if seq < expected_seq:
        return (DatagramVerdict.DUPLICATE if answered is not None and answered[seq] else DatagramVerdict.LATE), math.nan
    if seq > expected_seq:
        return DatagramVerdict.WRONG_SEQ, math.nan
    if not math.isfinite(command):
        return DatagramVerdict.NON_FINITE, command
    return DatagramVerdict.ACCEPTED, command
