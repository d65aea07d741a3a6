"""The twin's end of the link: one UDP socket, the controller's address, what arrived and when.

The first datagram the socket receives, whatever it holds, announces the controller: from
then on the twin sends to that address and takes replies only from it (any other sender's
datagrams are counted as ``foreign``).  Each datagram is judged against the tick it arrives
in (``protocol.judge_reply``) and against that tick's deadline, using the time it reached
this machine as the kernel stamped it (``SO_TIMESTAMPNS``, Linux): a reply that arrived in
time counts as in time even if the twin's own process was not running when it arrived.  On
other systems the time is the moment the twin read it.  Times are ``time.time_ns()``'s, the
clock the kernel stamps with.
"""

from __future__ import annotations

import contextlib
import math
import select
import socket
import struct
import sys
import time
from collections import Counter
from typing import Literal

from maglev.sil.options import resolve
from maglev.sil.protocol import END_SEQ, Verdict, encode_observation, judge_reply
from maglev.sim.errors import ConfigError

#: Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS) on every architecture the twin runs on
_SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("@ll")  # struct timespec: tv_sec, tv_nsec
#: larger than any UDP payload, so an oversized datagram is seen whole (and rejected by size)
_BUFFER_BYTES = 65536
#: END is repeated: a lost END would leave the client waiting for its silence timeout
END_REPEATS = 3


class TwinEndpoint:
    """The twin's UDP socket, bound to ``host:port`` (module docstring).

    ``counts`` holds how many datagrams got each rejecting :class:`Verdict` while ticks waited.
    """

    def __init__(self, host: str, port: int):
        family, address = resolve(host, port)
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._sock.bind(address)
        except OSError as error:
            self._sock.close()
            raise ConfigError(f"port = {port!r}: cannot listen on {host}:{port} ({error.strerror})") from None
        self._sock.setblocking(False)
        self.kernel_timestamps = _enable_kernel_timestamps(self._sock)
        self._buffer = bytearray(_BUFFER_BYTES)
        self._view = memoryview(self._buffer)
        self._ancillary_bytes = socket.CMSG_SPACE(_TIMESPEC.size)
        self.peer: tuple[str, int] | None = None
        self.counts: Counter[Verdict] = Counter()

    @property
    def address(self) -> tuple[str, int]:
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

    # ---- receiving ---------------------------------------------------------------------------
    def _wait_readable(self, timeout_s: float, stop) -> bool:
        """Whether a datagram is waiting, after at most ``timeout_s``; False at once on a stop request."""
        stop_fd = None if stop is None else stop.fileno()
        watched = [self._sock] if stop_fd is None else [self._sock, stop_fd]
        ready = [] if _stopped(stop) else select.select(watched, [], [], max(timeout_s, 0.0))[0]
        return not _stopped(stop) and self._sock in ready

    def _read(self) -> tuple[int, tuple[str, int], int] | None:
        """(size, sender, arrival time [ns]) of the next datagram, or None if none is waiting."""
        try:
            size, ancillary, _, sender = self._sock.recvmsg_into([self._buffer], self._ancillary_bytes)
        except (BlockingIOError, InterruptedError):
            return None
        for level, kind, data in ancillary:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
                seconds, nanoseconds = _TIMESPEC.unpack_from(data)
                return size, sender, seconds * 1_000_000_000 + nanoseconds
        return size, sender, time.time_ns()

    def await_controller(self, timeout_s: float, stop=None) -> tuple[str, int] | None:
        """The address of the first sender within ``timeout_s`` (None if nobody, or on a stop
        request).  Its further datagrams already queued (repeated announcements) are dropped."""
        end = time.monotonic() + timeout_s
        while self.peer is None:
            if not self._wait_readable(end - time.monotonic(), stop):
                if (stop is not None and stop.requested) or time.monotonic() >= end:
                    return None
                continue
            got = self._read()
            if got is not None:
                self.peer = got[1]
        while self._read() is not None:
            pass
        return self.peer

    def await_reply(self, seq: int, deadline_ns: int, stop=None) -> tuple[Verdict | None, float, int]:
        """Tick ``seq``'s reply if it arrives by ``deadline_ns``: (ACCEPTED, command [A], arrival
        [ns]), or (NON_FINITE, NaN, arrival) for a reply with a non-finite command; (None, NaN,
        0) if none came in time or a stop was requested.  Every other datagram read meanwhile
        is counted in ``counts`` and dropped."""
        while True:
            got = self._read()
            if got is None:
                if not self._wait_readable((deadline_ns - time.time_ns()) * 1e-9, stop):
                    return None, math.nan, 0
                continue
            size, sender, arrival_ns = got
            if sender != self.peer:
                self.counts[Verdict.FOREIGN] += 1
                continue
            verdict, command = judge_reply(self._view[:size], seq)
            if verdict in (Verdict.ACCEPTED, Verdict.NON_FINITE) and arrival_ns > deadline_ns:
                verdict = Verdict.LATE  # tick seq's reply, but after its deadline
            if verdict is Verdict.ACCEPTED:
                return verdict, command, arrival_ns
            self.counts[verdict] += 1
            if verdict is Verdict.NON_FINITE:
                return verdict, math.nan, arrival_ns

    # ---- sending -----------------------------------------------------------------------------
    def send(self, datagram: bytes) -> int:
        """Send to the controller; returns the time it was handed to the system [ns]."""
        if self.peer is None:
            raise RuntimeError("TwinEndpoint.send() before a controller announced itself")
        sent_ns = time.time_ns()
        # a full buffer or a gone peer is a lost datagram: the tick waits for a reply that will not come
        with contextlib.suppress(BlockingIOError, ConnectionRefusedError, InterruptedError):
            self._sock.sendto(datagram, self.peer)
        return sent_ns

    def send_end(self) -> None:
        """END, repeated (``END_REPEATS``)."""
        if self.peer is not None:
            for _ in range(END_REPEATS):
                self.send(encode_observation(END_SEQ, math.nan, math.nan, math.nan, math.nan))


def _stopped(stop) -> bool:
    if stop is None or not stop.requested:
        return False
    stop.drain()
    return True


def _enable_kernel_timestamps(sock: socket.socket) -> bool:
    """Ask the kernel to stamp each received datagram with its arrival time (Linux)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        return sock.getsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS) == 1
    except OSError:
        return False
