"""The wire format between the twin and a remote controller: two fixed-size UDP datagrams.

All fields little-endian, no padding (``docs/sil.md`` draws the byte layout):

    twin → controller, 40 bytes:  uint64 seq, float64 t_s, float64 ref_m, float64 gap_meas_m, float64 current_A
    controller → twin, 16 bytes:  uint64 seq, float64 current_cmd_A

``seq`` is the tick index k (t_s = t_0 + k·T); a reply carries the seq of the observation it
answers.  The top of the seq range is reserved for control messages, 40-byte datagrams that
are not ticks (a controller ignores one it does not know, and never replies to it):

    START_SEQ = 2⁶⁴ − 2   before tick 0: t_s, ref_m the first tick's time and reference,
                          gap_meas_m the gap the ball starts at (at rest), current_A the coil's
                          current then: what an in-process controller's ``reset`` is given
    END_SEQ   = 2⁶⁴ − 1   the run is over (sent three times: UDP may drop one)

A controller announces itself with any datagram; the twin answers the first one with START.
"""

from __future__ import annotations

import enum
import math
import struct
from typing import NamedTuple

OBSERVATION = struct.Struct("<Qdddd")
COMMAND = struct.Struct("<Qd")
OBSERVATION_BYTES = OBSERVATION.size  # 40
COMMAND_BYTES = COMMAND.size  # 16

END_SEQ = 2**64 - 1
START_SEQ = 2**64 - 2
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


class Verdict(enum.Enum):
    """What the twin makes of a datagram while it waits for tick k's reply."""

    ACCEPTED = "accepted"  # 16 bytes, seq = k, a finite command
    LATE = "late"  # a reply to an earlier tick (seq < k), or to tick k after its deadline
    WRONG_SEQ = "wrong_seq"  # a seq the twin has not sent yet (seq > k)
    MALFORMED = "malformed"  # not 16 bytes: garbage, short, long
    NON_FINITE = "non_finite"  # seq = k, but the command is NaN or ±inf: tick k's reply, rejected
    FOREIGN = "foreign"  # from an address other than the controller's


def encode_observation(seq: int, t_s: float, ref_m: float, gap_meas_m: float, current_A: float) -> bytes:
    """The 40-byte twin → controller datagram."""
    return OBSERVATION.pack(seq, t_s, ref_m, gap_meas_m, current_A)


def decode_observation(datagram: bytes) -> Observation:
    """A 40-byte datagram as an :class:`Observation`; ValueError for any other size."""
    if len(datagram) != OBSERVATION_BYTES:
        raise ValueError(f"an observation is {OBSERVATION_BYTES} bytes, not {len(datagram)}")
    return Observation(*OBSERVATION.unpack(datagram))


def encode_command(seq: int, current_cmd_A: float) -> bytes:
    """The 16-byte controller → twin datagram."""
    return COMMAND.pack(seq, current_cmd_A)


def judge_reply(datagram: bytes | memoryview, expected_seq: int) -> tuple[Verdict, float]:
    """(verdict, command [A]) for a datagram from the controller while tick ``expected_seq``
    waits; the command is NaN unless the verdict is ACCEPTED.  (The deadline and the sender
    are the caller's to judge: a datagram carries neither.)"""
    if len(datagram) != COMMAND_BYTES:
        return Verdict.MALFORMED, math.nan
    seq, command = COMMAND.unpack(datagram)
    if seq < expected_seq:
        return Verdict.LATE, math.nan
    if seq > expected_seq:
        return Verdict.WRONG_SEQ, math.nan
    if not math.isfinite(command):
        return Verdict.NON_FINITE, math.nan
    return Verdict.ACCEPTED, command
