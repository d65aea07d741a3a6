"""The twin's end of the link: one UDP socket, the controller's address, what arrived and when.

The first datagram the socket receives, whatever it holds, announces the controller
(``protocol.parse_announcement``: its protocol version, its description), unless it is a
protocol-3 announcement whose checksum fails (corrupt: counted, not taken): from then on the twin
sends to that address and takes replies only from it.  Its later announcements are answered
with START again; until the controller's first reply, one that asks for a newer protocol also
sets it (a protocol-3 announcement corrupted into a protocol-1 or -2 one is put right by the
next; a corruption can make an announcement look older, never newer: its checksum).  Any other
sender gets one REFUSED datagram per second at most, is counted as ``foreign``, and is reported
once (``on_foreign``, ``foreign_senders``).

Each datagram is judged against the tick it arrives in (``protocol.judge_reply``) and against
that tick's deadline, using the time it reached this machine as the kernel stamped it
(``SO_TIMESTAMPNS``, Linux): a reply that arrived in time counts as in time even if the twin's
own process was not running when it arrived.  Every time is on the monotonic clock
(``time.monotonic_ns``): the kernel's stamp is on the wall clock, and is moved onto the
monotonic one by the offset between the two read at the same moment (elsewhere, the time the
twin read the datagram).  Datagrams the kernel dropped because the socket's receive buffer was
full are counted from ``SO_RXQ_OVFL`` and ``/proc/net/udp`` (:meth:`TwinEndpoint.kernel_drops`).

Waiting (``select``) watches the stop request's wake-up socket too, which holds a byte for every
signal the process caught (the stop's own, and any other: a timer's SIGALRM, SIGCHLD): it is
drained on every wake and the stop flag read again, so only a stop ends a wait early.
"""

from __future__ import annotations

import contextlib
import errno
import math
import os
import select
import socket
import struct
import sys
import time
from collections import Counter
from collections.abc import Callable
from typing import Literal

from maglev.sil.options import resolve
from maglev.sil.protocol import (
    END_SEQ,
    PROTOCOL_VERSION,
    REFUSED_SEQ,
    DatagramVerdict,
    TickMessage,
    encode_control,
    encode_start,
    judge_reply,
    parse_announcement,
)
from maglev.sim.errors import ConfigError

#: Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS) and SO_RXQ_OVFL on every architecture the twin runs on
_SO_TIMESTAMPNS = 35
_SO_RXQ_OVFL = 40
_TIMESPEC = struct.Struct("@ll")  # struct timespec: tv_sec, tv_nsec
_DROPS = struct.Struct("@I")  # SO_RXQ_OVFL: datagrams dropped since the socket was opened
_SEQ = struct.Struct("<Q")
#: larger than any UDP payload, so an oversized datagram is seen whole (and rejected by size)
_BUFFER_BYTES = 65536
#: END is repeated: a lost END would leave the client waiting for its silence timeout
END_REPEATS = 3
#: a foreign sender gets at most one REFUSED per this long [ns]; this many senders are remembered
REFUSE_EVERY_NS = 1_000_000_000
FOREIGN_SENDERS_KEPT = 16
_FOREIGN_TRACKED = 1024

Address = tuple[str, int]


class TwinEndpoint:
    """The twin's UDP socket, bound to ``host:port`` (module docstring).

    ``counts`` holds how many datagrams got each :class:`DatagramVerdict` other than ACCEPTED;
    ``late_replies`` the (seq, arrival [ns, monotonic]) of each LATE one; ``start`` what START
    says (set by whoever sends it: ``set_start``), with which an announcement of the controller
    is answered.  ``receive_buffer_bytes`` sets ``SO_RCVBUF`` (None: the system's).
    """

    def __init__(self, host: str, port: int, receive_buffer_bytes: int | None = None):
        family, address = resolve(host, port)
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            if receive_buffer_bytes is not None:
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer_bytes)
            self._sock.bind(address)
        except OSError as error:
            self._sock.close()
            if error.errno == errno.EADDRNOTAVAIL:
                raise ConfigError(
                    f"host = {host!r}: not an address of this machine, cannot listen on it ({error.strerror})"
                ) from None
            raise ConfigError(f"port = {port!r}: cannot listen on {host}:{port} ({error.strerror})") from None
        self._sock.setblocking(False)
        self.kernel_timestamps = _enable(self._sock, _SO_TIMESTAMPNS)
        self._drops_from_ancillary = _enable(self._sock, _SO_RXQ_OVFL)
        self._ancillary_drops = 0
        self._buffer = bytearray(_BUFFER_BYTES)
        self._view = memoryview(self._buffer)
        self._ancillary_bytes = socket.CMSG_SPACE(_TIMESPEC.size) + socket.CMSG_SPACE(_DROPS.size)
        self.peer: Address | None = None
        self.peer_version = 1
        self.peer_description: str | None = None
        self._start: tuple[TickMessage, float, float, bool] | None = None
        self.counts: Counter[DatagramVerdict] = Counter()
        self.late_replies: list[tuple[int, int]] = []
        self.on_foreign: Callable[[Address], None] | None = None
        self.foreign_senders: list[str] = []
        self._refused_ns: dict[Address, int] = {}

    @property
    def address(self) -> Address:
        """(host, port) the socket is bound to (the port the system chose, for port 0)."""
        host, port = self._sock.getsockname()[:2]
        return host, port

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> TwinEndpoint:
        return self

    def __exit__(self, *exc: object) -> Literal[False]:
        self.close()
        return False

    @property
    def peer_text(self) -> str | None:
        """The controller's address as ``host:port`` (None before one announced itself)."""
        return None if self.peer is None else f"{self.peer[0]}:{self.peer[1]}"

    def kernel_drops(self) -> tuple[int | None, str | None]:
        """(datagrams the kernel dropped for a full receive buffer, where that was read): the
        socket's line in ``/proc/net/udp`` (or ``udp6``), else the last ``SO_RXQ_OVFL`` seen;
        (None, None) where neither can be read."""
        proc = _proc_drops(self._sock)
        if proc is not None:
            return max(proc, self._ancillary_drops), "/proc/net/udp"
        if self._drops_from_ancillary:
            return self._ancillary_drops, "SO_RXQ_OVFL"
        return None, None

    def set_start(self, start: TickMessage, period_s: float, reply_budget_s: float, realtime: bool) -> None:
        """What START says: the fields of the reset, the period, the reply budget, the pace."""
        self._start = (start, period_s, reply_budget_s, realtime)

    def start_datagram(self) -> bytes:
        """START as the controller's protocol reads it (``set_start`` first)."""
        if self._start is None:
            raise RuntimeError("TwinEndpoint.start_datagram() before set_start()")
        start, period_s, budget_s, realtime = self._start
        return encode_start(start, self.peer_version, period_s, budget_s, realtime)

    # ---- receiving ---------------------------------------------------------------------------
    def _wait_readable(self, deadline_ns: int, stop) -> bool:
        """Whether a datagram is waiting, by ``deadline_ns`` (monotonic) at the latest; False at once
        on a stop request.  A wake by any other signal's byte is drained and the wait goes on."""
        stop_fd = None if stop is None else stop.fileno()
        watched = [self._sock] if stop_fd is None else [self._sock, stop_fd]
        while not _stopped(stop):
            timeout_s = max((deadline_ns - time.monotonic_ns()) * 1e-9, 0.0)
            ready = select.select(watched, [], [], timeout_s)[0]
            if stop_fd is not None and stop_fd in ready:
                stop.drain()  # one byte per signal caught, whichever: the flag says whether it was a stop
                if _stopped(stop):
                    return False
            if self._sock in ready:
                return True
            if timeout_s == 0.0 or time.monotonic_ns() >= deadline_ns:
                return False
        return False

    def _read(self) -> tuple[int, Address, int] | None:
        """(size, sender, arrival time [ns, monotonic]) of the next datagram, or None if none is waiting."""
        try:
            size, ancillary, _, sender = self._sock.recvmsg_into([self._buffer], self._ancillary_bytes)
        except (BlockingIOError, InterruptedError):
            return None
        except ConnectionRefusedError:  # an ICMP error for an earlier send (a gone peer): not a datagram
            return None
        arrival_ns = None
        for level, kind, data in ancillary:
            if level != socket.SOL_SOCKET:
                continue
            if kind == _SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
                seconds, nanoseconds = _TIMESPEC.unpack_from(data)
                offset_ns = time.time_ns() - time.monotonic_ns()  # wall clock − monotonic clock, now
                arrival_ns = seconds * 1_000_000_000 + nanoseconds - offset_ns
            elif kind == _SO_RXQ_OVFL and len(data) >= _DROPS.size:
                self._ancillary_drops = _DROPS.unpack_from(data)[0]
        sender = sender[:2]
        return size, sender, time.monotonic_ns() if arrival_ns is None else arrival_ns

    def _refuse(self, sender: Address, datagram: memoryview) -> None:
        """Count a foreign datagram; REFUSED to its sender (at most once a second, in the protocol
        it announced); report it once."""
        self.counts[DatagramVerdict.FOREIGN] += 1
        now = time.monotonic_ns()
        last = self._refused_ns.get(sender)
        if last is None:
            if len(self._refused_ns) >= _FOREIGN_TRACKED:
                return  # a flood from many addresses: counted, not answered
            if len(self.foreign_senders) < FOREIGN_SENDERS_KEPT:
                self.foreign_senders.append(f"{sender[0]}:{sender[1]}")
            if self.on_foreign is not None:
                self.on_foreign(sender)
        elif now - last < REFUSE_EVERY_NS:
            return
        self._refused_ns[sender] = now
        announced = parse_announcement(datagram)
        self._send_to(encode_control(REFUSED_SEQ, PROTOCOL_VERSION if announced is None else announced.version), sender)

    def await_controller(self, timeout_s: float, stop=None) -> Address | None:
        """The address of the first sender within ``timeout_s`` (None if nobody, or on a stop
        request); a corrupt protocol-3 announcement is counted and not taken.  Its further datagrams
        already queued (repeated announcements) are counted."""
        end_ns = time.monotonic_ns() + round(timeout_s * 1e9)
        while self.peer is None:
            if not self._wait_readable(end_ns, stop):
                return None
            got = self._read()
            if got is None:
                continue
            announced = parse_announcement(self._view[: got[0]])
            if announced is None:
                self.counts[DatagramVerdict.CORRUPT] += 1
                continue
            self.peer = got[1]
            self.peer_version, self.peer_description = announced
        while (got := self._read()) is not None:
            if got[1] != self.peer:
                self._refuse(got[1], self._view[: got[0]])
                continue
            announced = parse_announcement(self._view[: got[0]])
            self.counts[DatagramVerdict.CORRUPT if announced is None else DatagramVerdict.ANNOUNCEMENT] += 1
            self._raise_protocol(announced)
        return self.peer

    def _raise_protocol(self, announced) -> None:
        """A later announcement asking for a newer protocol than the controller's first one
        sets it (a corrupted byte can only make one look older, or corrupt)."""
        if announced is not None and announced.version > self.peer_version:
            self.peer_version, self.peer_description = announced

    def await_reply(
        self, seq: int, deadline_ns: int, answered, in_time_ns: int | None = None, stop=None
    ) -> tuple[DatagramVerdict | None, float, int]:
        """Tick ``seq``'s reply, waiting until ``deadline_ns`` (monotonic): (ACCEPTED, command
        [A], arrival [ns]), or (NON_FINITE, the command, arrival) for a non-finite one; (None,
        NaN, 0) if none came, or on a stop request.  A reply that arrives after ``in_time_ns``
        (default: the deadline) is LATE.  ``answered[j]`` says whether tick j got its reply.
        Every other datagram read meanwhile is counted in ``counts`` and dropped (an
        announcement of the controller is answered with START; before the first reply it also
        sets the controller's protocol)."""
        in_time_ns = deadline_ns if in_time_ns is None else in_time_ns
        first_reply = seq == 0 and not answered[0]
        expired = False
        while True:
            got = self._read()
            if got is None:
                if expired:
                    return None, math.nan, 0
                if not self._wait_readable(deadline_ns, stop):
                    if stop is not None and stop.requested:
                        return None, math.nan, 0
                    expired = True  # one more look: a reply the kernel stamped by the deadline is in time
                continue
            size, sender, arrival_ns = got
            datagram = self._view[:size]
            if sender != self.peer:
                self._refuse(sender, datagram)
                continue
            verdict, command = judge_reply(datagram, seq, answered, self.peer_version)
            if verdict is DatagramVerdict.MALFORMED and first_reply and self.peer_version == 1:
                verdict = DatagramVerdict.ANNOUNCEMENT  # protocol 1: before any reply, whatever it sends announces it
            if verdict in (DatagramVerdict.ACCEPTED, DatagramVerdict.NON_FINITE) and arrival_ns > in_time_ns:
                verdict = DatagramVerdict.LATE  # tick seq's reply, but after its deadline
            if verdict is DatagramVerdict.ACCEPTED:
                return verdict, command, arrival_ns
            self.counts[verdict] += 1
            if verdict is DatagramVerdict.LATE:
                self.late_replies.append((_SEQ.unpack_from(datagram)[0], arrival_ns))
            elif verdict is DatagramVerdict.ANNOUNCEMENT and self._start is not None:
                if first_reply:
                    self._raise_protocol(parse_announcement(datagram))
                self.send(self.start_datagram())
            elif verdict is DatagramVerdict.NON_FINITE:
                return verdict, command, arrival_ns

    # ---- sending -----------------------------------------------------------------------------
    def _send_to(self, datagram: bytes, address: Address) -> None:
        # a full buffer or a gone peer is a lost datagram: the tick waits for a reply that will not come
        with contextlib.suppress(BlockingIOError, ConnectionRefusedError, InterruptedError):
            self._sock.sendto(datagram, address)

    def send(self, datagram: bytes) -> int:
        """Send to the controller; returns the time it was handed to the system [ns, monotonic]."""
        if self.peer is None:
            raise RuntimeError("TwinEndpoint.send() before a controller announced itself")
        sent_ns = time.monotonic_ns()
        self._send_to(datagram, self.peer)
        return sent_ns

    def send_end(self) -> None:
        """END, repeated (``END_REPEATS``)."""
        if self.peer is not None:
            for _ in range(END_REPEATS):
                self.send(encode_control(END_SEQ, self.peer_version))


def _stopped(stop) -> bool:
    if stop is None or not stop.requested:
        return False
    stop.drain()
    return True


def _enable(sock: socket.socket, option: int) -> bool:
    """Turn on a Linux SOL_SOCKET flag (arrival stamps, drop counts); whether it took."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, option, 1)
        return sock.getsockopt(socket.SOL_SOCKET, option) == 1
    except OSError:
        return False


def _proc_drops(sock: socket.socket) -> int | None:
    """The ``drops`` column of this socket's line in /proc/net/udp or udp6 (found by its inode)."""
    try:
        inode = str(os.fstat(sock.fileno()).st_ino)
    except OSError:
        return None
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(table) as lines:
                for line in lines:
                    fields = line.split()
                    if len(fields) >= 13 and fields[9] == inode:
                        return int(fields[12])
        except (OSError, ValueError):
            continue
    return None
