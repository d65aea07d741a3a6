"""``maglev client``: any position controller of the registry, run as the twin's remote side.

    announce "maglev-sil/3 <label>" every 0.1 s until START comes (none within timeout_s: no twin;
        "connection refused" while the twin is not up yet is waited out; ticks before START are
        dropped: the twin re-sends tick 0 until it is answered)
    START (the period)            → controller.reset(x_b0)    the bumpless start an in-process run makes;
                                    a START after the first tick (an answer to a late announcement) is ignored
    tick (k, t, r, y, I_m)        → reply (k, controller.step(t, r, y)), or step(t, r, y, I_m, None) for a
                                    controller that measures the current (the voltage is not sent)
    tick k again (re-sent)        → the same reply again, the law not stepped (lock-step retransmission)
    a datagram whose checksum fails → dropped and counted (``corrupt``): lock-step re-sends the tick
    END, REFUSED (another client is served), no datagram for timeout_s, the twin's port closed → done

Protocol 3: every datagram both ways ends with its CRC-32 (``protocol``).  The controller is
built exactly as ``maglev run`` builds it (``sim.build.build_controller``) from the same
settings, so the same law can be compared in-process and over the wire.  The twin's period (in
START) is checked against the controller's: a controller designed for another rate is an
error, not a silently wrong loop.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import socket
import time
from collections.abc import Mapping
from dataclasses import dataclass

from maglev.controllers.base import measures_current
from maglev.sil.options import ClientOptions, resolve
from maglev.sil.protocol import (
    CHECKSUM_BYTES,
    COMMAND,
    END_SEQ,
    FIRST_CONTROL_SEQ,
    OBSERVATION,
    OBSERVATION_BYTES,
    REFUSED_SEQ,
    START_SEQ,
    START_V2,
    START_V2_BYTES,
    encode_announcement,
    seal,
    unseal,
)
from maglev.sil.scheduling import short_time_slice
from maglev.sim.errors import ConfigError

ANNOUNCE_EVERY_S = 0.1
#: a tick (or END, REFUSED) and START as this client receives them: with the checksum
TICK_BYTES = OBSERVATION_BYTES + CHECKSUM_BYTES  # 44
START_BYTES = START_V2_BYTES + CHECKSUM_BYTES  # 68


@dataclass(frozen=True)
class ClientSummary:
    """How a client session ended.

    ``ended``: ``end`` (the twin sent END), ``silence`` (no datagram for the timeout once the run
    had started), ``refused`` (the twin's port closed), ``busy`` (the twin refused us: it serves
    another controller), ``no_twin`` (no START within the timeout).  ``repeats``: observations
    the twin re-sent, answered with the same reply; ``corrupt``: datagrams whose checksum failed;
    ``malformed``: datagrams of another size.
    """

    ended: str
    ticks_answered: int
    malformed: int
    repeats: int = 0
    cpu_s: float = 0.0  # the client's processor time while it answered
    corrupt: int = 0


class _Counts:
    """What the session has dropped so far."""

    def __init__(self):
        self.malformed = self.corrupt = 0


def run_client(controller, options: ClientOptions, description: str = "") -> ClientSummary:
    """Serve ``controller`` (a ``PositionController``) to the twin at ``options.host:port``;
    ``description`` goes into the announcement (the twin records it)."""
    family, address = resolve(options.host, options.port)
    counts = _Counts()
    with socket.socket(family, socket.SOCK_DGRAM) as sock:
        sock.connect(address)  # replies go to the twin; datagrams from anyone else are dropped by the kernel
        start = _announce(sock, encode_announcement(description), options.timeout_s, counts)
        if isinstance(start, str):  # no twin, or a busy one
            return ClientSummary(start, 0, counts.malformed, corrupt=counts.corrupt)
        _check_period(START_V2.unpack_from(start)[5], controller.dt)
        controller.reset(OBSERVATION.unpack_from(start)[3])  # at rest at the gap the ball starts at
        sock.settimeout(options.timeout_s)
        cpu_from = time.process_time()
        with short_time_slice():
            summary = _answer(sock, controller, counts)
        return dataclasses.replace(summary, cpu_s=time.process_time() - cpu_from)


def _announce(sock: socket.socket, announcement: bytes, timeout_s: float, counts: _Counts) -> bytes | str:
    """Announce every ANNOUNCE_EVERY_S until START arrives: START's payload (checksum checked),
    ``"busy"`` if the twin refused us, ``"no_twin"`` if nothing came within ``timeout_s``."""
    buffer = bytearray(65536)
    end = time.monotonic() + timeout_s
    next_announcement = time.monotonic()
    while (remaining := end - time.monotonic()) > 0:
        if time.monotonic() >= next_announcement:
            with contextlib.suppress(ConnectionRefusedError):  # an ICMP error for an earlier send: not up yet
                sock.send(announcement)
            next_announcement = time.monotonic() + ANNOUNCE_EVERY_S
        sock.settimeout(max(min(next_announcement - time.monotonic(), remaining), 1e-3))
        try:
            size = sock.recv_into(buffer)
        except TimeoutError:
            continue
        except ConnectionRefusedError:  # the twin is not up yet: its port refuses
            continue
        payload = _opened(buffer, size, counts)
        if payload is None:
            continue
        seq = OBSERVATION.unpack_from(payload)[0]
        if seq == START_SEQ and len(payload) == START_V2_BYTES:
            return bytes(payload)
        if seq == REFUSED_SEQ:
            return "busy"
        # a tick before START (START lost): dropped, the twin re-sends tick 0 until it is answered
    return "no_twin"


def _opened(buffer: bytearray, size: int, counts: _Counts) -> bytes | memoryview | None:
    """The payload of a datagram of the protocol (checksum checked), or None (counted)."""
    if size not in (TICK_BYTES, START_BYTES):
        counts.malformed += 1
        return None
    payload = unseal(memoryview(buffer)[:size])
    if payload is None:
        counts.corrupt += 1
    return payload


def _answer(sock: socket.socket, controller, counts: _Counts) -> ClientSummary:
    """Answer every tick until the run ends (module docstring); how it ended."""
    buffer = bytearray(65536)
    step, pack, unpack = controller.step, COMMAND.pack, OBSERVATION.unpack_from
    measuring = measures_current(controller)  # controllers.base: it reads I_m too
    answered, repeats = 0, 0
    last_seq, last_reply = -1, b""

    def summary(ended: str) -> ClientSummary:
        return ClientSummary(ended, answered, counts.malformed, repeats, corrupt=counts.corrupt)

    while True:
        try:
            size = sock.recv_into(buffer)
        except TimeoutError:
            return summary("silence")
        except ConnectionRefusedError:
            return summary("refused")
        payload = _opened(buffer, size, counts)
        if payload is None:
            continue
        seq, t_s, ref_m, gap_m, current_A = unpack(payload)
        if seq == END_SEQ:
            return summary("end")
        if seq == REFUSED_SEQ:
            return summary("busy")
        if seq >= FIRST_CONTROL_SEQ or size != TICK_BYTES:
            continue  # START again (answering a late announcement: not a reset), or a message we do not know
        if seq <= last_seq:  # the twin re-sent a tick (our reply was lost or slow): the same reply again
            reply = last_reply if seq == last_seq else b""
            repeats += 1
        else:
            reply = seal(pack(seq, step(t_s, ref_m, gap_m, current_A, None) if measuring else step(t_s, ref_m, gap_m)))
            last_seq, last_reply = seq, reply
            answered += 1
        if reply:
            try:
                sock.send(reply)
            except ConnectionRefusedError:
                return summary("refused")


def _check_period(twin_period_s: float, controller_period_s: float) -> None:
    if not math.isclose(twin_period_s, controller_period_s, rel_tol=1e-6):
        raise ConfigError(
            f"the twin ticks every {twin_period_s * 1e3:g} ms, the controller every "
            f"{controller_period_s * 1e3:g} ms: pass the twin's --rate "
            f"({1 / twin_period_s:g}) to maglev client"
        )


def client_command(
    overrides: Mapping, *, scenario: str | None, host: str, port: int | str, timeout_s: float | str
) -> int:
    """``maglev client``: build the controller the settings name, serve it, print how it ended; the exit code
    (0 when the run ended, 3 when no twin answered or it refused us)."""
    from maglev.scenarios import registry
    from maglev.sim.build import build_controller
    from maglev.sim.config import RunConfig

    options = ClientOptions(host=host, port=port, timeout_s=timeout_s)
    if scenario is not None:
        config = registry.get(scenario).configs(overrides)[0][1]
    else:
        config = RunConfig().with_overrides(overrides)
    controller = build_controller(config)
    print(
        f"maglev client: {config.controller_label} at {config.rate_hz:g} Hz, designed for a set-point of "
        f"{config.setpoint_mm:g} mm and {config.delay_ms:g} ms of added delay, for the twin at "
        f"udp://{options.host}:{options.port}",
        flush=True,
    )
    summary = run_client(controller, options, config.controller_label)
    why = {
        "end": "the twin ended the run",
        "silence": f"the twin was silent for {options.timeout_s:g} s",
        "refused": "the twin's port closed",
        "no_twin": f"no twin answered within {options.timeout_s:g} s (exit 3)",
        "busy": "the twin refused us: it is serving another controller",
    }
    extra = f"; {summary.malformed} malformed datagrams ignored" if summary.malformed else ""
    extra += f"; {summary.corrupt} corrupt datagrams dropped" if summary.corrupt else ""
    extra += f"; {summary.repeats} re-sent ticks answered again" if summary.repeats else ""
    print(
        f"maglev client: {summary.ticks_answered} ticks answered ({summary.cpu_s:.2f} s of CPU); "
        f"{why[summary.ended]}{extra}"
    )
    return 3 if summary.ended in ("no_twin", "busy") else 0
