"""The wire format between the twin and a remote controller: fixed-size UDP datagrams.

All fields little-endian, no padding (``docs/sil.md`` draws the byte layout and the timing):

    twin → controller, 40 bytes:  uint64 seq, float64 t_s, float64 ref_m, float64 gap_meas_m, float64 current_A
    controller → twin, 16 bytes:  uint64 seq, float64 current_cmd_A

``seq`` is the tick index k (t_s = t_0 + k·T); a reply carries the seq of the observation it
answers.  The twin may send tick k's observation more than once (lock-step retransmission): a
controller answers a repeat with the reply it already sent, without stepping its law again.
The top of the seq range is reserved for control messages, 40-byte twin → controller
datagrams that are not ticks (a controller ignores one it does not know, never replies to one):

    START_SEQ   = 2⁶⁴ − 2   before tick 0: t_s, ref_m the first tick's time and reference,
                            gap_meas_m the gap the ball starts at (at rest), current_A the coil's
                            current then: what an in-process controller's ``reset`` is given.
                            To a version-2 client, 64 bytes: the same 40, then float64 period_s,
                            float64 reply_budget_s, uint32 version, uint32 pace (0 lock-step, 1 real time)
    END_SEQ     = 2⁶⁴ − 1   the run is over (sent three times: UDP may drop one)
    REFUSED_SEQ = 2⁶⁴ − 3   to a second client: the twin already serves another controller

A controller announces itself with any datagram (protocol 1).  An announcement that opens with
``maglev-sil/2`` (then, optionally, a space and up to 200 bytes of UTF-8 naming the controller)
asks for protocol 2: the long START.  The twin answers every announcement of the controller it
has accepted with START, so a client re-announces until it hears from the twin.
"""

from __future__ import annotations

import enum
import math
import struct
from typing import NamedTuple

OBSERVATION = struct.Struct("<Qdddd")
COMMAND = struct.Struct("<Qd")
#: START for a protocol-2 client: the observation's fields, period_s, reply_budget_s, version, pace
START_V2 = struct.Struct("<QddddddII")
OBSERVATION_BYTES = OBSERVATION.size  # 40
COMMAND_BYTES = COMMAND.size  # 16
START_V2_BYTES = START_V2.size  # 64

PROTOCOL_VERSION = 2
ANNOUNCE_PREFIX = b"maglev-sil/"
#: the longest controller description an announcement carries (more is cut)
DESCRIPTION_BYTES = 200

END_SEQ = 2**64 - 1
START_SEQ = 2**64 - 2
REFUSED_SEQ = 2**64 - 3
#: seq values from here up are control messages, never ticks
FIRST_CONTROL_SEQ = 2**64 - 2**16


class Observation(NamedTuple):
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
    """What a controller's announcement says: the protocol it speaks, and what it is (protocol 2)."""

    version: int
    description: str | None


class Verdict(enum.Enum):
    """What the twin makes of a datagram from its controller while it waits for tick k's reply."""

    ACCEPTED = "accepted"  # 16 bytes, seq = k, a finite command, in time
    LATE = "late"  # a reply to an earlier tick that never got one in time, or to tick k after its deadline
    DUPLICATE = "duplicate"  # a reply to a tick already answered (a repeat: lock-step retransmission)
    WRONG_SEQ = "wrong_seq"  # a seq the twin has not sent yet (seq > k)
    MALFORMED = "malformed"  # not 16 bytes (garbage, short, long) and not an announcement
    NON_FINITE = "non_finite"  # seq = k, but the command is NaN or ±inf: a failed controller
    FOREIGN = "foreign"  # from an address other than the controller's
    ANNOUNCEMENT = "announcement"  # the controller announcing itself again: answered with START


def encode_observation(seq: int, t_s: float, ref_m: float, gap_meas_m: float, current_A: float) -> bytes:
    """The 40-byte twin → controller datagram."""
    return OBSERVATION.pack(seq, t_s, ref_m, gap_meas_m, current_A)


def decode_observation(datagram: bytes) -> Observation:
    """A 40-byte datagram as an :class:`Observation`; ValueError for any other size."""
    if len(datagram) != OBSERVATION_BYTES:
        raise ValueError(f"an observation is {OBSERVATION_BYTES} bytes, not {len(datagram)}")
    return Observation(*OBSERVATION.unpack(datagram))


def encode_start(start: Observation, version: int, period_s: float, reply_budget_s: float, realtime: bool) -> bytes:
    """START as a client of ``version`` reads it: 40 bytes (protocol 1) or 64 (protocol 2)."""
    if version < 2:
        return OBSERVATION.pack(*start)
    return START_V2.pack(*start, period_s, reply_budget_s, PROTOCOL_VERSION, int(realtime))


def encode_control(seq: int) -> bytes:
    """A 40-byte control message without data (END, REFUSED): its fields NaN."""
    return OBSERVATION.pack(seq, math.nan, math.nan, math.nan, math.nan)


def encode_command(seq: int, current_cmd_A: float) -> bytes:
    """The 16-byte controller → twin datagram."""
    return COMMAND.pack(seq, current_cmd_A)


def encode_announcement(description: str = "") -> bytes:
    """A protocol-2 announcement naming the controller (cut to ``DESCRIPTION_BYTES``)."""
    text = description.encode()[:DESCRIPTION_BYTES].decode(errors="ignore")
    return ANNOUNCE_PREFIX + str(PROTOCOL_VERSION).encode() + (b" " + text.encode() if text else b"")


def parse_announcement(datagram: bytes | memoryview) -> Announcement:
    """The protocol an announcement asks for: 2 (with its description) if it opens with
    ``maglev-sil/2``, else 1 (any datagram announces a protocol-1 controller)."""
    data = bytes(datagram[: len(ANNOUNCE_PREFIX) + 12 + DESCRIPTION_BYTES])
    if not data.startswith(ANNOUNCE_PREFIX):
        return Announcement(1, None)
    head, _, description = data[len(ANNOUNCE_PREFIX) :].partition(b" ")
    if not head.isdigit() or int(head) < 2:
        return Announcement(1, None)
    text = description[:DESCRIPTION_BYTES].decode(errors="replace")
    return Announcement(min(int(head), PROTOCOL_VERSION), "".join(c for c in text if c.isprintable()) or None)


def is_announcement(datagram: bytes | memoryview) -> bool:
    """Whether a datagram is recognisably an announcement (protocol 2's prefix)."""
    return bytes(datagram[: len(ANNOUNCE_PREFIX)]) == ANNOUNCE_PREFIX


def judge_reply(datagram: bytes | memoryview, expected_seq: int, answered=None) -> tuple[Verdict, float]:
    """(verdict, command [A]) for a datagram from the controller while tick ``expected_seq``
    waits; the command is NaN unless the verdict is ACCEPTED or NON_FINITE.  ``answered[j]``,
    when given, says whether tick j < ``expected_seq`` got its reply (a repeat of it is a
    DUPLICATE, not LATE).  (The deadline and the sender are the caller's to judge: a datagram
    carries neither.)"""
    if len(datagram) != COMMAND_BYTES:
        return (Verdict.ANNOUNCEMENT if is_announcement(datagram) else Verdict.MALFORMED), math.nan
    seq, command = COMMAND.unpack(datagram)
    if seq < expected_seq:
        return (Verdict.DUPLICATE if answered is not None and answered[seq] else Verdict.LATE), math.nan
    if seq > expected_seq:
        return Verdict.WRONG_SEQ, math.nan
    if not math.isfinite(command):
        return Verdict.NON_FINITE, command
    return Verdict.ACCEPTED, command
